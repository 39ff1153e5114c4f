"""Track per-frame targets with mink's differential IK on the robot's own MuJoCo model.

Feet are hard-weighted frame tasks (their poses are the ground truth contacts); pelvis and
torso are softer, and a low-cost posture task keeps the arms and waist near the default pose.
Each frame is warm-started from the previous one and iterated until the feet converge.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import numpy as np

from bwm.motion.motion import Motion
from bwm.robots.model import RobotModel


@dataclass(frozen=True, kw_only=True)
class IkCfg:
    """Weights and iteration limits of the tracker."""

    foot_cost: float = 10.0
    """Position and orientation cost of a swinging foot."""
    stance_cost: float = 100.0
    """Position and orientation cost of a foot whose target is still (it must not slip)."""
    pelvis_position_cost: float = 1.0
    """Position cost of the pelvis (soft: unreachable heights are met halfway)."""
    pelvis_orientation_cost: float = 1.0
    """Orientation cost of the pelvis."""
    torso_orientation_cost: float = 0.5
    """Orientation cost of the torso."""
    posture_cost: float = 1e-2
    """Cost pulling every joint toward the default pose."""
    damping: float = 1e-3
    """Levenberg-Marquardt damping of the QP."""
    max_iters: int = 40
    """Most IK iterations per frame."""
    foot_tol_m: float = 2e-5
    """Stop iterating a frame once both feet are this close to their targets."""

    def __post_init__(self) -> None:
        if self.max_iters < 1 or self.foot_tol_m <= 0:
            raise ValueError("IkCfg needs max_iters >= 1 and foot_tol_m > 0")


@dataclass(frozen=True)
class Targets:
    """Per-frame targets, shapes (T, ...); positions in metres, quaternions w, x, y, z."""

    foot_pos: np.ndarray
    """Ankle-roll frame origins of (left, right), shape (2, T, 3)."""
    foot_quat: np.ndarray
    """Foot orientations, shape (2, T, 4)."""
    pelvis_pos: np.ndarray
    """Pelvis position, shape (T, 3)."""
    pelvis_quat: np.ndarray
    """Pelvis orientation, shape (T, 4)."""
    torso_quat: np.ndarray
    """Torso orientation, shape (T, 4)."""


def _se3(pos: np.ndarray, quat: np.ndarray) -> mink.SE3:
    return mink.SE3.from_rotation_and_translation(mink.SO3(np.asarray(quat, float)), pos)


def solve(
    rm: RobotModel, targets: Targets, fps: float, name: str, cfg: IkCfg | None = None
) -> Motion:
    """Joint trajectory that tracks `targets`, as a `Motion` at `fps`."""
    cfg = cfg or IkCfg()
    robot, model = rm.robot, rm.model
    conf = mink.Configuration(model)
    q0 = rm.qpos(targets.pelvis_pos[:1], targets.pelvis_quat[:1], robot.default_joint_pos_rad[None])
    conf.update(q0[0])
    feet = [
        mink.FrameTask(b, "body", position_cost=cfg.foot_cost, orientation_cost=cfg.foot_cost)
        for b in robot.foot_bodies
    ]
    pelvis = mink.FrameTask(
        robot.root_body,
        "body",
        position_cost=cfg.pelvis_position_cost,
        orientation_cost=cfg.pelvis_orientation_cost,
    )
    torso = mink.FrameTask(
        robot.torso_body, "body", position_cost=0.0, orientation_cost=cfg.torso_orientation_cost
    )
    posture = mink.PostureTask(model, cost=cfg.posture_cost)
    posture.set_target(q0[0])
    tasks, limits = [*feet, pelvis, torso, posture], [mink.ConfigurationLimit(model)]
    qpos = np.empty((len(targets.pelvis_pos), model.nq))
    moving = np.linalg.norm(np.diff(targets.foot_pos, axis=1, prepend=np.nan), axis=-1) > 1e-9
    for i in range(len(qpos)):
        for k, task in enumerate(feet):
            task.set_target(_se3(targets.foot_pos[k, i], targets.foot_quat[k, i]))
            cost = cfg.foot_cost if moving[k, i] else cfg.stance_cost
            task.set_position_cost(cost)
            task.set_orientation_cost(cost)
        pelvis.set_target(_se3(targets.pelvis_pos[i], targets.pelvis_quat[i]))
        torso.set_target(_se3(np.zeros(3), targets.torso_quat[i]))
        for _ in range(cfg.max_iters):
            vel = mink.solve_ik(conf, tasks, 1.0, "daqp", damping=cfg.damping, limits=limits)
            conf.integrate_inplace(vel, 1.0)
            if max(np.linalg.norm(t.compute_error(conf)[:3]) for t in feet) < cfg.foot_tol_m:
                break
        qpos[i] = conf.q
    return motion_from_qpos(name, fps, qpos, rm)


def motion_from_qpos(name: str, fps: float, qpos: np.ndarray, rm: RobotModel) -> Motion:
    """A synthetic clip from solved MuJoCo configurations (T, nq) of `rm`'s model."""
    a = rm.root_qpos_adr
    return Motion(
        name=name,
        fps=fps,
        root_pos_w=qpos[:, a : a + 3],
        root_quat_w=qpos[:, a + 3 : a + 7],
        joint_pos=qpos[:, rm.joint_qpos_adr],
        joint_names=rm.robot.joint_names,
        source="bwm.synth",
    )
