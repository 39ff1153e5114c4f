"""The metrics of paper 4.1 as pure functions over batched trajectories.

Every function takes a batch of clips padded to a common length T with a `valid` mask
(B, T) (True on the clip's own frames) and returns one value per clip, (B,). Positions are in
metres and results in the paper's units: MPKPE, RootPos in mm, RootVel in mm/s, Jerk in rad/s^3.
Which frames fail is decided by the environment's own deviation criterion
(`bwm.env.terminations.deviation_terms`), so evaluation and training can never disagree on it.
"""

from __future__ import annotations

import torch
from torch import Tensor


def masked_time_mean(x: Tensor, valid: Tensor) -> Tensor:
    """Mean over the frame axis 1 of x (B, T) where valid (B, T)."""
    w = valid.to(x.dtype)
    return (x * w).sum(1) / w.sum(1).clamp_min(1.0)


def mpkpe_mm(robot_pos_w: Tensor, ref_pos_w: Tensor, valid: Tensor) -> Tensor:
    """Mean per-keypoint world position error, (B, T, K, 3) twice -> (B,) in mm."""
    err = (robot_pos_w - ref_pos_w).norm(dim=-1).mean(-1)
    return 1000.0 * masked_time_mean(err, valid)


def root_relative_mpkpe_mm(
    robot_pos_w: Tensor, ref_pos_w: Tensor, valid: Tensor, root: int = 0
) -> Tensor:
    """MPKPE after subtracting each side's own root position (keypoint `root`), (B,) mm."""
    rel = (robot_pos_w - robot_pos_w[:, :, root : root + 1]) - (
        ref_pos_w - ref_pos_w[:, :, root : root + 1]
    )
    return 1000.0 * masked_time_mean(rel.norm(dim=-1).mean(-1), valid)


def root_pos_mm(robot_root_w: Tensor, ref_root_w: Tensor, valid: Tensor) -> Tensor:
    """Mean root position error, (B, T, 3) twice -> (B,) in mm."""
    return 1000.0 * masked_time_mean((robot_root_w - ref_root_w).norm(dim=-1), valid)


def root_vel_mm_s(robot_vel_w: Tensor, ref_vel_w: Tensor, valid: Tensor) -> Tensor:
    """Mean root linear-velocity error, (B, T, 3) twice -> (B,) in mm/s."""
    return 1000.0 * masked_time_mean((robot_vel_w - ref_vel_w).norm(dim=-1), valid)


def jerk_rad_s3(joint_pos: Tensor, valid: Tensor, dt_s: float = 0.02) -> Tensor:
    """Mean magnitude of the third finite difference of joint positions, (B, T, J) -> (B,).

    A third difference needs four consecutive valid frames; windows touching padding are left
    out.
    """
    d3 = joint_pos[:, 3:] - 3 * joint_pos[:, 2:-1] + 3 * joint_pos[:, 1:-2] - joint_pos[:, :-3]
    ok = valid[:, 3:] & valid[:, 2:-1] & valid[:, 1:-2] & valid[:, :-3]
    return masked_time_mean(d3.abs().mean(-1) / dt_s**3, ok)


def success(failed: Tensor, valid: Tensor) -> Tensor:
    """A clip succeeds iff no valid frame failed (a fall fails; the clip is still scored)."""
    return ~(failed & valid).any(1)


def recovered(failed: Tensor, valid: Tensor, hold_frames: int) -> Tensor:
    """Fall SR: the clip ends with at least `hold_frames` consecutive frames of tracking.

    Being down at the start is allowed; success needs the robot up and tracking from some frame
    to the clip's end, for `hold_frames` frames or more.
    """
    bad = failed & valid
    t = torch.arange(failed.shape[1], device=failed.device).expand_as(failed)
    last_bad = torch.where(bad, t, torch.full_like(t, -1)).amax(1)
    length = valid.sum(1)
    return (length - 1 - last_bad) >= hold_frames
