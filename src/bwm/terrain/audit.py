"""Score annotated boxes against ground truth by the paper's verdict (Table 4, section 4.3).

A ground-truth support is found when some predicted box has its top-face centre inside the
support's top face (in the support's plane), its top within the height tolerance, and its
normal within the orientation tolerance. A predicted box that matches no support is spurious.
A clip is correct only if every support is found and nothing is spurious.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bwm.motion.kinematics import forward_kinematics
from bwm.motion.motion import Motion
from bwm.robots.model import RobotModel
from bwm.terrain import Box, Terrain
from bwm.terrain.annotate.geometry import geom_segments, robot_box_clearance


@dataclass(frozen=True, kw_only=True)
class AuditTolerances:
    """What counts as the right position and orientation."""

    height_m: float = 0.02
    """Largest distance of a box top from the support's top plane."""
    orientation_deg: float = 5.0
    """Largest angle between box and support normals."""
    footprint_margin_m: float = 0.0
    """How far outside the support's top face a box centre may lie."""

    def __post_init__(self) -> None:
        if self.height_m <= 0 or self.orientation_deg <= 0 or self.footprint_margin_m < 0:
            raise ValueError("audit tolerances must be positive")


@dataclass(frozen=True)
class SupportScore:
    """How one ground-truth support was reconstructed."""

    index: int
    found: bool
    height_error_m: float
    """Of the best matching box (inf when no box is near)."""
    orientation_error_deg: float
    position_error_m: float
    """In-plane distance between the box's and the support's top centres."""


@dataclass(frozen=True)
class AuditResult:
    """Per support scores, spurious boxes and the verdict."""

    supports: tuple[SupportScore, ...]
    spurious: tuple[int, ...]
    """Indices of predicted boxes that match no support."""

    @property
    def correct(self) -> bool:
        """The paper's verdict: every support found, nothing spurious."""
        return all(s.found for s in self.supports) and not self.spurious


def _errors(box: Box, gt: Box, margin_m: float) -> tuple[float, float, float, bool]:
    """Height, orientation (deg) and in-plane position errors, and footprint containment."""
    rot, top = gt.rotation, gt.top_center
    local = rot.T @ (box.top_center - top)
    angle = np.degrees(np.arccos(np.clip(box.normal @ gt.normal, -1.0, 1.0)))
    inside = bool(np.all(np.abs(local[:2]) <= gt.half_extents[:2] + margin_m))
    return abs(local[2]), float(angle), float(np.linalg.norm(local[:2])), inside


def audit(predicted: Terrain, truth: Terrain, tol: AuditTolerances | None = None) -> AuditResult:
    """Score `predicted` against `truth` (both world frame, floor excluded)."""
    tol = tol or AuditTolerances()
    matched = np.zeros(len(predicted.boxes), bool)
    scores = []
    for i, gt in enumerate(truth.boxes):
        best = (np.inf, np.inf, np.inf)
        found = False
        for j, box in enumerate(predicted.boxes):
            h, ang, pos, inside = _errors(box, gt, tol.footprint_margin_m)
            ok = inside and h <= tol.height_m and ang <= tol.orientation_deg
            matched[j] |= ok
            found |= ok
            if inside and h < best[0]:
                best = (h, ang, pos)
        scores.append(SupportScore(i, found, *best))
    return AuditResult(tuple(scores), tuple(np.flatnonzero(~matched).tolist()))


def min_robot_clearance(rm: RobotModel, motion: Motion, terrain: Terrain) -> float:
    """Smallest signed distance of any robot primitive to any box over the clip, metres.

    Negative values are penetration depths; inf when there are no boxes.
    """
    kin = forward_kinematics(rm, motion)
    a, b, r = geom_segments(rm, kin.geom_xpos, kin.geom_xmat)
    return min(
        (
            float(robot_box_clearance(a, b, r, x.center, x.rotation, x.half_extents).min())
            for x in terrain.boxes
        ),
        default=float("inf"),
    )
