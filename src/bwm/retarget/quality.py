"""Quality measures of a retargeted clip, and its distance to another retarget of the same take.

- keypoint distance: mean over frames and the robot's tracked links of the distance between
  two clips' link origins, after shifting the second clip horizontally so both start at the
  same root position (two retargeters may place the same human differently on the floor);
- foot sliding: mean horizontal speed of a foot while it is in contact (its ankle-roll origin
  within `CONTACT_HEIGHT_M` of the floor), both feet pooled;
- floor penetration: deepest point of any collision primitive below z = 0;
- self-penetration: deepest overlap between collision primitives of two bodies that are not
  parent and child and do not already overlap in the zero pose (such neighbours overlap by
  design at their joints: pelvis and hips, elbow and wrist).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from bwm.motion.kinematics import forward_kinematics
from bwm.motion.motion import Motion
from bwm.motion.validate import geom_lowest_z
from bwm.robots.model import RobotModel

CONTACT_HEIGHT_M = 0.055
"""A flat G1 foot's ankle-roll origin is 3.5 cm above its sole; 2 cm more counts as contact."""


@dataclass(frozen=True)
class ClipQuality:
    """Measures of one clip (see the module docstring)."""

    foot_sliding_m_s: float
    """Mean horizontal foot speed during contact."""
    contact_fraction: float
    """Share of foot-frames in contact."""
    floor_penetration_m: float
    """Deepest point below the floor (0 if none)."""
    self_penetration_m: float
    """Deepest overlap of non-adjacent bodies (0 if none)."""


def keypoint_distance_m(rm: RobotModel, a: Motion, b: Motion, *, align: bool = True) -> float:
    """Mean distance between the tracked links of clips a and b (same rate, overlap used).

    With `align`, b is shifted horizontally so its first root position is a's (headings are
    left alone: rotating a whole clip about its start turns a few degrees of disagreement on
    the first frame into decimetres at the end).
    """
    return float(per_link_distance_m(rm, a, b, align=align).mean())


def per_link_distance_m(rm: RobotModel, a: Motion, b: Motion, *, align: bool = True):
    """Mean distance per tracked link, (num_tracked,), as in `keypoint_distance_m`."""
    n = min(a.num_frames, b.num_frames)
    ids = rm.tracked_body_ids - 1  # motion bodies exclude the world
    pa = forward_kinematics(rm, a.slice(0, n)).body_pos_w[:, ids]
    pb = forward_kinematics(rm, b.slice(0, n)).body_pos_w[:, ids]
    if align:
        pb = pb + np.array([*(a.root_pos_w[0, :2] - b.root_pos_w[0, :2]), 0.0])
    return np.linalg.norm(pa - pb, axis=-1).mean(axis=0)


def _adjacent(model: mujoco.MjModel, b1: int, b2: int) -> bool:
    return b1 == b2 or model.body_parentid[b1] == b2 or model.body_parentid[b2] == b1


def self_penetration_m(rm: RobotModel, qpos: np.ndarray) -> float:
    """Deepest overlap of collision primitives of non-adjacent bodies over frames (T, nq)."""
    m = rm.model
    geoms = rm.collision_geom_ids
    body = m.geom_bodyid
    data = mujoco.MjData(m)
    worst, fromto = 0.0, np.zeros(6)
    mujoco.mj_kinematics(m, data)  # qpos0: the zero pose, where designed overlaps show
    pairs = [
        (g1, g2)
        for i, g1 in enumerate(geoms)
        for g2 in geoms[i + 1 :]
        if not _adjacent(m, body[g1], body[g2])
        and mujoco.mj_geomDistance(m, data, int(g1), int(g2), 0.05, fromto) > 0
    ]
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(m, data)
        for g1, g2 in pairs:
            dist = mujoco.mj_geomDistance(m, data, int(g1), int(g2), 0.05, fromto)
            worst = max(worst, -dist)
    return worst


def clip_quality(rm: RobotModel, motion: Motion) -> ClipQuality:
    """Foot sliding, floor and self-penetration of one clip."""
    kin = forward_kinematics(rm, motion)
    feet = rm.body_ids(rm.robot.foot_bodies) - 1
    foot = kin.body_pos_w[:, feet]
    contact = foot[:, :, 2] < CONTACT_HEIGHT_M
    speed = np.linalg.norm(kin.body_lin_vel_w[:, feet, :2], axis=-1)
    sliding = float(speed[contact].mean()) if contact.any() else 0.0
    low = geom_lowest_z(rm, kin.geom_xpos, kin.geom_xmat)
    qpos = rm.qpos(motion.root_pos_w, motion.root_quat_w, motion.joint_pos)
    return ClipQuality(
        foot_sliding_m_s=sliding,
        contact_fraction=float(contact.mean()),
        floor_penetration_m=float(max(0.0, -low.min())),
        self_penetration_m=self_penetration_m(rm, qpos),
    )
