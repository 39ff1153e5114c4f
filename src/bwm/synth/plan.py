"""Local plans of the procedural clips: foot tracks, pelvis and torso targets, true supports.

A plan is in a local frame (start at the origin, facing +x, floor at z = 0); `world` applies
one yaw and offset to plan and boxes together. Distances come from the robot's own model:
the drop from the ankle frame to the sole and the sole's extent, so feet land exactly on top.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import mujoco
import numpy as np

from bwm.robots.model import RobotModel
from bwm.synth.ik import Targets
from bwm.synth.traj import Foothold, Step, foot_tracks, min_jerk, smooth, yaw_quat
from bwm.terrain import Box

FPS = 50.0
STANCE_Y_M = 0.12
"""Half distance between the ankles when standing (the default pose has 0.119)."""
LEAN_FULL_M = 0.30
"""Height difference between the planted feet at which the pelvis is fully over the lower."""
SOLE_GAP_M = 0.001
"""Air between a standing sole and its support, so feet never sit inside it."""


@dataclass(frozen=True)
class FootShape:
    """Sole geometry in the ankle-roll frame of a flat foot (metres)."""

    sole_drop_m: float
    """Height of the ankle frame above the lowest sole point."""
    x_min_m: float
    """Heel end of the sole."""
    x_max_m: float
    """Toe end of the sole."""

    @property
    def center_x_m(self) -> float:
        """Middle of the sole along x."""
        return 0.5 * (self.x_min_m + self.x_max_m)


def sole_capsules(rm: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """Axis ends (K, 3) in the ankle frame and radii (K,) of the first foot's capsules."""
    m = rm.model
    body = int(rm.body_ids(rm.robot.foot_bodies[:1])[0])
    ends, radii = [], []
    for g in np.flatnonzero(m.geom_bodyid == body):
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, m.geom_quat[g])
        axis = mat.reshape(3, 3)[:, 2] * m.geom_size[g][1]
        ends += [m.geom_pos[g] + axis, m.geom_pos[g] - axis]
        radii += [m.geom_size[g][0]] * 2
    return np.array(ends), np.array(radii)


def foot_shape(rm: RobotModel) -> FootShape:
    """Measure the sole from the collision capsules of the first foot body."""
    ends, radii = sole_capsules(rm)
    pts = np.concatenate(
        [ends + radii[:, None] * np.array(d) for d in ((1, 0, 0), (-1, 0, 0), (0, 0, -1))]
    )
    return FootShape(-pts[:, 2].min(), pts[:, 0].min(), pts[:, 0].max())


@dataclass(frozen=True)
class Plan:
    """Targets in the local frame plus the supports they rest on."""

    targets: Targets
    boxes: tuple[Box, ...]
    label: str
    meta: dict


def stand_z(shape: FootShape, surface_m: float) -> float:
    """Ankle height of a flat foot resting on a surface at `surface_m`."""
    return surface_m + shape.sole_drop_m + SOLE_GAP_M


def block(x0: float, x1: float, half_width: float, top: float) -> Box:
    """An axis-aligned block from the floor to `top`, spanning x0..x1 and +-half_width."""
    return Box(
        np.array([(x0 + x1) / 2, 0.0, top / 2]),
        np.array([1.0, 0, 0, 0]),
        np.array([(x1 - x0) / 2, half_width, top / 2]),
    )


def walk_targets(
    start: tuple[Foothold, Foothold],
    steps: list[Step],
    duration_s: float,
    pelvis_height_m: float,
    torso_pitch: np.ndarray | float = 0.0,
) -> Targets:
    """Targets for a gait: pelvis over the ankles' midpoint, at a height above the lower foot."""
    t = np.arange(round(duration_s * FPS) + 1) / FPS
    pos, yaw, planted = foot_tracks(start, steps, t)
    # The pelvis moves over the planted feet only once a swing foot has landed, so the
    # stance leg carries the body through the swing without over-reaching its ankle.
    # With the feet at different heights the pelvis leans over the lower one: a flat foot
    # cannot bend its ankle far enough for a shin leaning toward a raised foothold.
    rise = planted[0, :, 2] - planted[1, :, 2]
    w_left = 0.5 - 0.5 * np.clip(rise / LEAN_FULL_M, -1.0, 1.0)
    pelvis = smooth(w_left[:, None] * planted[0] + (1 - w_left[:, None]) * planted[1], FPS, 0.5)
    # Feet at different heights need a lower pelvis so neither leg reaches full extension
    # (a singular, locking pose for differential IK).
    spread = np.abs(pos[0, :, 2] - pos[1, :, 2])
    low = pos[:, :, 2].min(axis=0) + pelvis_height_m - 0.4 * spread
    pelvis[:, 2] = smooth(low, FPS, 0.4)
    heading = smooth(yaw.mean(axis=0), FPS, 0.3)
    return Targets(
        foot_pos=pos,
        foot_quat=yaw_quat(yaw),
        pelvis_pos=pelvis,
        pelvis_quat=yaw_quat(heading),
        torso_quat=yaw_quat(heading, torso_pitch),
    )


def two_feet(x: float, z: float) -> tuple[Foothold, Foothold]:
    """Left and right footholds side by side at ankle x and height z."""
    return (Foothold(np.array([x, STANCE_Y_M, z])), Foothold(np.array([x, -STANCE_Y_M, z])))


def sequence(
    holds: Sequence[float | tuple[float, float]],
    shape: FootShape,
    first: int,
    t0: float,
    swing_s: float,
    pause_s: float,
    alternate: bool = True,
) -> tuple[list[Step], float]:
    """Steps that bring both feet, lead foot first, onto each (ankle x, surface z) in turn.

    Returns the steps and the time the last one ends.
    """
    steps, t, lead = [], t0, first
    for hold in holds:
        x, surface = hold if isinstance(hold, tuple) else (hold, 0.0)
        z = stand_z(shape, surface)
        for foot in (lead, 1 - lead):
            y = STANCE_Y_M if foot == 0 else -STANCE_Y_M
            steps.append(Step(foot, Foothold(np.array([x, y, z])), t, swing_s))
            t += swing_s + pause_s
        lead = 1 - lead if alternate else lead
    return steps, t


def pelvis_blend(t: np.ndarray, keys: list[tuple[float, np.ndarray]]) -> np.ndarray:
    """Piecewise minimum-jerk path through (time, value) keys, shape (T, D)."""
    out = np.tile(keys[0][1], (len(t), 1)).astype(float)
    for (ta, va), (tb, vb) in pairwise(keys):
        s = min_jerk((t - ta) / (tb - ta))[:, None]
        live = t >= ta
        out[live] = (va + s * (vb - va))[live]
    return out
