"""A motion replayed kinematically, recorded the way `bwm.eval.rollout` records a rollout.

Forward kinematics of a clip on the robot's own model gives the tracked bodies' trajectory
without physics: the reference replayed (what a perfect tracker would score), or a hand-made
motion whose verdict is known by construction (standing still, lying down) in tests.
"""

from __future__ import annotations

import numpy as np
import torch

from bwm.motion.kinematics import forward_kinematics
from bwm.motion.motion import Motion
from bwm.motion.quat import rotation
from bwm.robots.model import RobotModel
from bwm.state import BodyIndex


def track(rm: RobotModel, motion: Motion) -> dict[str, torch.Tensor]:
    """One side of a rollout record (T, ...) for `motion`, by forward kinematics.

    Returns `body_pos_w` (T, K, 3) of the tracked bodies, `root_mat_w` and `torso_mat_w`
    (T, 3, 3), `root_lin_vel_w` (T, 3) and `joint_pos` (T, J); prefix the keys with `robot_`
    or `ref_` to make a record.
    """
    robot = rm.robot
    kin = forward_kinematics(rm, motion)
    ids = [kin.body_names.index(b) for b in robot.tracked_bodies]
    body = BodyIndex.of(robot)

    def mat(i: int) -> np.ndarray:
        return rotation(kin.body_quat_w[:, ids[i]]).as_matrix()

    def f32(x) -> torch.Tensor:
        return torch.tensor(np.array(x), dtype=torch.float32)

    return {
        "body_pos_w": f32(kin.body_pos_w[:, ids]),
        "root_mat_w": f32(mat(body.root)),
        "torso_mat_w": f32(mat(body.torso)),
        "root_lin_vel_w": f32(kin.body_lin_vel_w[:, ids[body.root]]),
        "joint_pos": f32(motion.joint_pos),
    }
