"""Retarget a whole capture: the causal retargeter run over its frames, in order.

Rejected frames hold the previous pose (as live); frames before the first accepted one are
dropped, so a clip never starts on a pose nobody asked for. The result is a `Motion` at the
capture's frame rate plus what was rejected and why.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np

from bwm.errors import BwmInputError
from bwm.motion.motion import Motion
from bwm.retarget.config import RetargetConfig
from bwm.retarget.ik import Retargeter
from bwm.retarget.readers import HumanMotion
from bwm.robots.base import Robot


@dataclass(frozen=True)
class ClipReport:
    """What happened to one capture's frames."""

    num_frames: int
    """Frames in the capture."""
    dropped_leading: int
    """Rejected frames before the first accepted one (not in the clip)."""
    rejected: dict[str, int]
    """Rejected frames by reason (the previous pose was held)."""
    locked_fraction: float
    """Share of foot-frames spent locked in contact."""
    ik_fallbacks: int = 0
    """IK iterations solved without self-collision avoidance (it made the QP infeasible)."""

    def lines(self) -> list[str]:
        """Readable findings (empty when nothing was rejected)."""
        out = [f"rejected {n} frames: {reason}" for reason, n in sorted(self.rejected.items())]
        if self.dropped_leading:
            out.append(f"dropped {self.dropped_leading} leading frames")
        if self.ik_fallbacks:
            out.append(f"{self.ik_fallbacks} IK iterations without self-collision avoidance")
        return out


def retarget_human(
    robot: Robot, human: HumanMotion, config: RetargetConfig, *, height_m: float
) -> tuple[Motion, ClipReport]:
    """Retarget `human` frame by frame; the clip keeps the capture's frame rate."""
    rt = Retargeter(robot, config, human_height_m=height_m, fps=human.fps)
    rows, locked, reasons = [], [], collections.Counter()
    leading = 0
    for t, kp in enumerate(human.keypoints_w):
        step = rt.step(kp, t / human.fps)
        if step.rejected is not None:
            reasons[step.rejected] += 1
            if not rows:
                leading += 1
                continue
        rows.append(step.qpos)
        locked.append(step.locked)
    if len(rows) < 2:
        raise BwmInputError(
            human.name,
            f"only {len(rows)} usable frames",
            f"fix the capture (rejected: {dict(reasons)})",
        )
    qpos = np.array(rows)
    rm = rt.rm
    motion = Motion(
        name=human.name,
        fps=human.fps,
        root_pos_w=qpos[:, rm.root_qpos_adr : rm.root_qpos_adr + 3],
        root_quat_w=qpos[:, rm.root_qpos_adr + 3 : rm.root_qpos_adr + 7],
        joint_pos=qpos[:, rm.joint_qpos_adr],
        joint_names=robot.joint_names,
        source=human.name,
        meta={"format": f"retarget-{human.skeleton}"},
    )
    report = ClipReport(
        len(human.keypoints_w), leading, dict(reasons), float(np.mean(locked)), rt.num_fallbacks
    )
    return motion, report
