"""How well a recorded robot tracked a clip: MPKPE of the tracked bodies, in millimetres.

Used to compare a run through DDS (the bridge's record) with `bwm play` on the same clip and
physics: both are qpos rows at the ends of consecutive control periods, row k after step k,
scored against the clip's frame k + 1.
"""

from __future__ import annotations

import mujoco
import numpy as np

from bwm.motion.motion import Motion
from bwm.sim.scene import SceneModel


def body_positions(scene: SceneModel, qpos: np.ndarray) -> np.ndarray:
    """World positions (T, K, 3) of the robot's tracked bodies for qpos rows (T, nq)."""
    m = scene.model
    d = mujoco.MjData(m)
    ids = scene.body_ids(scene.robot.tracked_bodies)
    out = np.empty((len(qpos), len(ids), 3))
    for t, row in enumerate(qpos):
        d.qpos[:] = row
        mujoco.mj_kinematics(m, d)
        out[t] = d.xpos[ids]
    return out


def tracked_mpkpe_mm(
    scene: SceneModel, robot_qpos: np.ndarray, motion: Motion, root_relative: bool = False
) -> float:
    """Mean keypoint error (mm) of rows `robot_qpos` (T, nq) against frames 1 .. T of `motion`.

    The first tracked body is the pelvis (`root_relative` measures about it).
    """
    n = min(len(robot_qpos), motion.num_frames - 1)
    ref = scene.qpos(
        motion.root_pos_w[1 : n + 1], motion.root_quat_w[1 : n + 1], motion.joint_pos[1 : n + 1]
    )
    robot_w, ref_w = body_positions(scene, robot_qpos[:n]), body_positions(scene, ref)
    if root_relative:  # each side's keypoints about its own pelvis (no drift of the whole body)
        robot_w, ref_w = robot_w - robot_w[:, :1], ref_w - ref_w[:, :1]
    return float(1e3 * np.linalg.norm(robot_w - ref_w, axis=-1).mean())
