"""Audit the annotation pipeline on procedural clips, clean and noisy: one table per run.

Every clip is annotated with its kind's contact links and scored by `bwm.terrain.audit`
(tolerances `AUDIT_TOLERANCES`); a clip is correct when every support is found, nothing is
spurious, no box cuts the robot by more than the penetration tolerance and the boxes fit
the box budget. The table has one row per kind and noise level.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bwm.report import markdown_table
from bwm.robots.model import RobotModel
from bwm.synth.clip import make_clip
from bwm.terrain.annotate import AnnotateCfg, annotate
from bwm.terrain.audit import AuditTolerances, audit, min_robot_clearance

AUDIT_TOLERANCES = AuditTolerances(height_m=0.025, orientation_deg=5.0)
"""A support is found within 2.5 cm and 5 degrees."""


@dataclass(frozen=True)
class ClipAudit:
    """The verdict on one clip."""

    kind: str
    seed: int
    noisy: bool
    supports: int
    found: int
    spurious: int
    boxes: int
    overflow: int
    clearance_m: float
    height_errors_m: tuple[float, ...]
    """Of the found supports."""
    angle_errors_deg: tuple[float, ...]
    cut_tolerance_m: float

    @property
    def correct(self) -> bool:
        """Every support found, none spurious, no box in the robot, within the budget."""
        return (
            self.found == self.supports
            and self.spurious == 0
            and self.clearance_m >= -self.cut_tolerance_m
            and self.overflow == 0
        )


def audit_clip(rm: RobotModel, kind: str, seed: int, noisy: bool) -> ClipAudit:
    """Generate (or load), annotate and score one procedural clip."""
    clip = make_clip(kind, seed, noisy=noisy)
    cfg = AnnotateCfg(contact_links=clip.contact_links)
    result = annotate(rm, clip.motion, cfg)
    verdict = audit(result.terrain, clip.terrain, AUDIT_TOLERANCES)
    found = [s for s in verdict.supports if s.found]
    return ClipAudit(
        kind,
        seed,
        noisy,
        len(verdict.supports),
        len(found),
        len(verdict.spurious),
        len(result.terrain.boxes),
        result.overflow,
        min_robot_clearance(rm, clip.motion, result.terrain),
        tuple(s.height_error_m for s in found),
        tuple(s.orientation_error_deg for s in found),
        cfg.penetration_tolerance_m,
    )


def audit_table(rows: list[ClipAudit]) -> str:
    """Markdown table per kind and noise level: correct, found, missed, spurious, errors."""
    out = []
    keys = sorted({(r.kind, r.noisy) for r in rows}, key=lambda k: (k[1], k[0]))
    for kind, noisy in keys:
        sel = [r for r in rows if r.kind == kind and r.noisy == noisy]
        h = np.concatenate([r.height_errors_m for r in sel] + [np.zeros(0)]) * 100
        a = np.concatenate([r.angle_errors_deg for r in sel] + [np.zeros(0)])
        supports = sum(r.supports for r in sel)
        found = sum(r.found for r in sel)
        out.append(
            [
                kind,
                "noisy" if noisy else "clean",
                f"{sum(r.correct for r in sel)}/{len(sel)}",
                f"{found}/{supports}",
                supports - found,
                sum(r.spurious for r in sel),
                f"{np.median(h):.1f} / {h.max():.1f}" if len(h) else "-",
                f"{np.median(a):.1f} / {a.max():.1f}" if len(a) else "-",
                f"{1000 * min(r.clearance_m for r in sel):.1f}",
                max(r.boxes for r in sel),
                sum(r.overflow > 0 for r in sel),
            ]
        )
    head = [
        "kind",
        "truth",
        "correct",
        "found",
        "missed",
        "spurious",
        "height err cm (median / max)",
        "angle err deg (median / max)",
        "worst clearance mm",
        "most boxes",
        "over budget",
    ]
    return markdown_table(head, out)
