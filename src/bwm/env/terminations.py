"""Terminations by deviation from the reference (mjlab / BeyondMimic) and time limits.

Deviation terms never fire while a fallen start is still recovering (paper 3.5): the robot
starts far from the reference by construction.
"""

from __future__ import annotations

import torch

from bwm.env.config import TerminationCfg
from bwm.state import BodyIndex, TrackState
from bwm.tmath import mat_down


def anchor_height(robot: TrackState, ref: TrackState, limit_m: float) -> torch.Tensor:
    """|z_ref - z_robot| of the anchor above `limit_m`, (N,) bool."""
    return (ref.root_pos_w[:, 2] - robot.root_pos_w[:, 2]).abs() > limit_m


def anchor_tilt(robot: TrackState, ref: TrackState, limit: float) -> torch.Tensor:
    """Difference of the z component of projected gravity above `limit`, (N,) bool."""
    g_robot = mat_down(robot.root_mat_w)[:, 2]
    g_ref = mat_down(ref.root_mat_w)[:, 2]
    return (g_ref - g_robot).abs() > limit


def end_effector_height(
    robot: TrackState, ref: TrackState, ee: torch.Tensor, limit_m: float
) -> torch.Tensor:
    """Any end effector's height error above `limit_m`, (N,) bool."""
    err = (ref.body_pos_w[:, ee, 2] - robot.body_pos_w[:, ee, 2]).abs()
    return (err > limit_m).any(-1)


def deviation_terms(
    robot: TrackState,
    ref: TrackState,
    idx: BodyIndex,
    cfg: TerminationCfg,
    recovering: torch.Tensor,
) -> dict[str, torch.Tensor]:
    """Each deviation termination (N,) bool, suppressed where `recovering` (N,) is True."""
    active = ~recovering
    return {
        "anchor_height": anchor_height(robot, ref, cfg.anchor_height_m) & active,
        "anchor_tilt": anchor_tilt(robot, ref, cfg.anchor_tilt) & active,
        "end_effector_height": end_effector_height(
            robot, ref, idx.end_effectors, cfg.end_effector_height_m
        )
        & active,
    }


def time_out(
    frame: torch.Tensor,
    last_frame: torch.Tensor,
    episode_steps: torch.Tensor,
    max_steps: int | None,
) -> torch.Tensor:
    """The clip has reached its last frame, or the episode its step limit, (N,) bool."""
    out = frame >= last_frame
    if max_steps is not None:
        out = out | (episode_steps >= max_steps)
    return out
