"""Helpers of the retargeting tests: G1 clips seen as human captures."""

from __future__ import annotations

import numpy as np

from bwm.retarget.ik import robot_keypoints
from bwm.retarget.readers import HumanMotion
from bwm.robots.model import RobotModel


def as_human(rm: RobotModel, motion, name: str = "g1") -> HumanMotion:
    """A G1 clip seen as a capture: its own keypoint points, by forward kinematics."""
    qpos = rm.qpos(motion.root_pos_w, motion.root_quat_w, motion.joint_pos)
    return HumanMotion(name, robot_keypoints(rm, qpos), motion.fps, 1.32, "g1")


def keypoint_error_m(rm: RobotModel, motion, human: HumanMotion) -> np.ndarray:
    """Distance of every keypoint of `motion` to the capture's, (T, K)."""
    qpos = rm.qpos(motion.root_pos_w, motion.root_quat_w, motion.joint_pos)
    return np.linalg.norm(robot_keypoints(rm, qpos) - human.keypoints_w, axis=-1)
