"""Summaries of clips and corpora for the CLI."""

from __future__ import annotations

from bwm.motion.corpus import Corpus
from bwm.motion.io import read_motion
from bwm.motion.kinematics import forward_kinematics
from bwm.motion.motion import Motion
from bwm.motion.validate import findings
from bwm.report import markdown_table
from bwm.robots import get_robot
from bwm.robots.model import RobotModel

CLIP_COLUMNS = (
    "clip",
    "frames",
    "fps",
    "seconds",
    "root z (m)",
    "label",
    "joint-limit frames",
    "worst floor penetration",
)


def clip_row(rm: RobotModel, motion: Motion, label: str | None = None) -> list[object]:
    """One summary row: size, root height range and the validation findings."""
    found = findings(rm, motion, forward_kinematics(rm, motion))
    z = motion.root_pos_w[:, 2]
    worst = max(found.penetration_max_m.items(), key=lambda kv: kv[1], default=None)
    return [
        motion.name,
        motion.num_frames,
        motion.fps,
        round(motion.duration_s, 2),
        f"{z.min():.2f}..{z.max():.2f}",
        label or "",
        sum(found.joint_limit_frames.values()),
        f"{worst[0]} {1000 * worst[1]:.0f} mm" if worst else "none",
    ]


def corpus_table(corpus: Corpus) -> str:
    """A markdown table of every clip of `corpus` plus a total line."""
    rm = RobotModel.build(get_robot(corpus.robot))
    rows = []
    for clip in corpus.clips:
        motion = read_motion(corpus.path(clip.motion), rm.robot.joint_names)
        rows.append(clip_row(rm, motion, clip.label))
    total = f"{len(corpus.clips)} clips, {corpus.duration_s:.1f} s"
    return markdown_table(CLIP_COLUMNS, rows) + f"\n{total}"
