"""Forward kinematics of a clip on the robot's own model: body poses and velocities.

Velocities are central finite differences of the FK poses at the clip's frame rate (one-sided
at the ends), so they are consistent with the positions by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from bwm.motion.motion import Motion
from bwm.motion.quat import angular_velocity_w, continuous
from bwm.robots.model import RobotModel


@dataclass(frozen=True)
class MotionKinematics:
    """Derived quantities of one clip; bodies in model order (body 0 is the root)."""

    body_names: tuple[str, ...]
    """Body names, model order, world body excluded."""
    body_pos_w: np.ndarray
    """Body frame origins, shape (T, num_bodies, 3)."""
    body_quat_w: np.ndarray
    """Body orientations w, x, y, z, sign-continuous in time, shape (T, num_bodies, 4)."""
    body_lin_vel_w: np.ndarray
    """Body origin velocities, m/s, shape (T, num_bodies, 3)."""
    body_ang_vel_w: np.ndarray
    """Body angular velocities in the world frame, rad/s, shape (T, num_bodies, 3)."""
    joint_vel: np.ndarray
    """Joint velocities in control order, rad/s, shape (T, num_joints)."""
    geom_xpos: np.ndarray
    """World positions of the collision geoms (`RobotModel.collision_geom_ids`), (T, G, 3)."""
    geom_xmat: np.ndarray
    """World rotation matrices of the collision geoms, shape (T, G, 3, 3)."""


def _gradient(x: np.ndarray, fps: float) -> np.ndarray:
    if x.shape[0] < 2:
        return np.zeros_like(x)
    return np.gradient(x, 1.0 / fps, axis=0)


def forward_kinematics(rm: RobotModel, motion: Motion) -> MotionKinematics:
    """Replay `motion` kinematically on `rm` and derive every body pose and velocity."""
    model, data = rm.model, mujoco.MjData(rm.model)
    qpos = rm.qpos(motion.root_pos_w, motion.root_quat_w, motion.joint_pos)
    geoms = rm.collision_geom_ids
    t = motion.num_frames
    body_pos = np.empty((t, model.nbody - 1, 3))
    body_quat = np.empty((t, model.nbody - 1, 4))
    geom_xpos = np.empty((t, len(geoms), 3))
    geom_xmat = np.empty((t, len(geoms), 3, 3))
    for i in range(t):
        data.qpos[:] = qpos[i]
        mujoco.mj_kinematics(model, data)
        body_pos[i] = data.xpos[1:]
        body_quat[i] = data.xquat[1:]
        geom_xpos[i] = data.geom_xpos[geoms]
        geom_xmat[i] = data.geom_xmat[geoms].reshape(-1, 3, 3)
    for b in range(body_quat.shape[1]):
        body_quat[:, b] = continuous(body_quat[:, b])
    return MotionKinematics(
        body_names=rm.body_names,
        body_pos_w=body_pos,
        body_quat_w=body_quat,
        body_lin_vel_w=_gradient(body_pos, motion.fps),
        body_ang_vel_w=angular_velocity_w(body_quat, motion.fps),
        joint_vel=_gradient(motion.joint_pos, motion.fps),
        geom_xpos=geom_xpos,
        geom_xmat=geom_xmat,
    )
