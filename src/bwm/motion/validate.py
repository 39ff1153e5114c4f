"""Per-clip findings that do not make a clip unreadable.

Joint-limit violations, and ground penetration per link measured on the robot's own collision
primitives.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from bwm.motion.kinematics import MotionKinematics
from bwm.motion.motion import Motion
from bwm.robots.model import RobotModel


@dataclass(frozen=True)
class MotionFindings:
    """What a clip does that a robot on flat ground cannot."""

    joint_limit_frames: dict[str, int]
    """Joint name -> number of frames outside its limits (only joints that violate)."""
    joint_limit_max_rad: dict[str, float]
    """Joint name -> largest excursion beyond its limit."""
    penetration_max_m: dict[str, float]
    """Body name -> deepest point of its collision geoms below z = 0 (only bodies that do)."""
    penetration_frames: int
    """Frames in which any collision geom is more than 5 mm below the floor."""

    def lines(self) -> list[str]:
        """Human-readable summary lines."""
        out = []
        for joint, frames in self.joint_limit_frames.items():
            out.append(
                f"joint limit: {joint} outside its range in {frames} frames "
                f"(up to {self.joint_limit_max_rad[joint]:.3f} rad)"
            )
        for body, depth in sorted(self.penetration_max_m.items(), key=lambda kv: -kv[1]):
            out.append(f"ground penetration: {body} down to {1000 * depth:.1f} mm below z=0")
        return out


def geom_lowest_z(rm: RobotModel, geom_xpos: np.ndarray, geom_xmat: np.ndarray) -> np.ndarray:
    """Lowest world z of each collision primitive (sphere, capsule, box), shape (T, G)."""
    m = rm.model
    ids = rm.collision_geom_ids
    size = m.geom_size[ids]
    gtype = m.geom_type[ids]
    z_axis_z = geom_xmat[..., 2, 2]  # world z component of each geom's local z axis
    lowest = geom_xpos[..., 2] - size[:, 0]
    capsule = gtype == mujoco.mjtGeom.mjGEOM_CAPSULE
    lowest = np.where(capsule, lowest - size[:, 1] * np.abs(z_axis_z), lowest)
    box = gtype == mujoco.mjtGeom.mjGEOM_BOX
    box_extent = np.abs(geom_xmat[..., 2, :])  # |z component| of each local axis
    box_low = geom_xpos[..., 2] - np.einsum("tgk,gk->tg", box_extent, size)
    return np.where(box, box_low, lowest)


def findings(rm: RobotModel, motion: Motion, kin: MotionKinematics) -> MotionFindings:
    """Joint-limit and floor-penetration findings of one clip."""
    lo, hi = rm.joint_range_rad[:, 0], rm.joint_range_rad[:, 1]
    excess = np.maximum(lo - motion.joint_pos, motion.joint_pos - hi)
    limit_frames, limit_max = {}, {}
    for j, name in enumerate(rm.robot.joint_names):
        bad = excess[:, j] > 1e-6
        if bad.any():
            limit_frames[name] = int(bad.sum())
            limit_max[name] = float(excess[:, j].max())
    low = geom_lowest_z(rm, kin.geom_xpos, kin.geom_xmat)
    bodies = rm.model.geom_bodyid[rm.collision_geom_ids]
    penetration = {}
    for b in np.unique(bodies):
        depth = float(-low[:, bodies == b].min())
        if depth > 0.0:
            penetration[rm.model.body(int(b)).name] = depth
    return MotionFindings(limit_frames, limit_max, penetration, int((low < -0.005).any(1).sum()))
