"""The metrics of paper 4.1 as pure functions over batched trajectories.

Every function takes a batch of clips padded to a common length T with a `valid` mask
(B, T) (True on the clip's own frames) and returns one value per clip, (B,). Positions are in
metres and results in the paper's units: MPKPE, RootPos in mm, RootVel in mm/s, Jerk in rad/s^3.

Which frames fail is decided by bwm's deviation criterion of paper 4.1 (`frame_failures`): the
robot is down (absolute, `bwm.eval.criteria.fell_frames`), the fall terms the training
terminations use (relative to the reference), and terms that fail a body not doing what the
reference does (its pose about its root, its heading, its displacement over the last seconds,
and on terrain its absolute position). The thresholds are `bwm.eval.config.EvalCfg` fields; the
published criteria computed beside it are in `bwm.eval.criteria`.
"""

from __future__ import annotations

import torch
from torch import Tensor

from bwm.eval.config import EvalCfg
from bwm.eval.criteria import fell_frames, wrap_rad, yaw_rad
from bwm.state import BodyIndex

FAILURE_TERMS = (
    "down",
    "fall_height",
    "fall_tilt",
    "fall_end_effector",
    "pose",
    "heading",
    "displacement",
    "terrain_root",
)
"""Every term of bwm's criterion, in the order a per-clip row names the first one that failed."""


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


def jerk_rad_s3(joint_pos: Tensor, valid: Tensor, dt_s: float) -> Tensor:
    """Mean magnitude of the third finite difference of joint positions, (B, T, J) -> (B,).

    A third difference needs four consecutive valid frames; windows touching padding are left
    out.
    """
    d3 = joint_pos[:, 3:] - 3 * joint_pos[:, 2:-1] + 3 * joint_pos[:, 1:-2] - joint_pos[:, :-3]
    ok = valid[:, 3:] & valid[:, 2:-1] & valid[:, 1:-2] & valid[:, :-3]
    return masked_time_mean(d3.abs().mean(-1) / dt_s**3, ok)


def heading_frame(pos_w: Tensor, root_mat_w: Tensor, root: int = 0) -> Tensor:
    """Keypoints about the root in the root's heading frame (yaw removed), (B, T, K, 3).

    Args:
        pos_w: Keypoints (B, T, K, 3).
        root_mat_w: Root orientation (B, T, 3, 3), columns the root's axes.
        root: Index of the root keypoint.
    """
    rel = pos_w - pos_w[:, :, root : root + 1]
    yaw = yaw_rad(root_mat_w)[..., None]
    c, s = torch.cos(yaw), torch.sin(yaw)
    x, y = rel[..., 0], rel[..., 1]
    return torch.stack([c * x + s * y, -s * x + c * y, rel[..., 2]], dim=-1)


def pose_error_m(
    robot_pos_w: Tensor,
    robot_root_mat_w: Tensor,
    ref_pos_w: Tensor,
    ref_root_mat_w: Tensor,
    root: int = 0,
) -> Tensor:
    """Mean over keypoints of the root-relative, heading-aligned position error, (B, T) m."""
    diff = heading_frame(robot_pos_w, robot_root_mat_w, root) - heading_frame(
        ref_pos_w, ref_root_mat_w, root
    )
    return diff.norm(dim=-1).mean(-1)


def displacement_error_m(
    robot_root_w: Tensor, ref_root_w: Tensor, window: int, since: Tensor | None = None
) -> Tensor:
    """|robot's - reference's horizontal root displacement| over the last `window` frames.

    At frame t the displacement is taken from frame max(t - window, since, 0) (never after t),
    so the first frames compare a shorter stretch. Shapes (B, T, 3) twice, since (B,) -> (B, T).
    """
    b, t = robot_root_w.shape[:2]
    now = torch.arange(t, device=robot_root_w.device).expand(b, t)
    start = (now - window).clamp_min(0)
    if since is not None:
        start = torch.minimum(torch.maximum(start, since[:, None]), now)
    idx = start[..., None].expand(b, t, 2)
    robot_xy, ref_xy = robot_root_w[..., :2], ref_root_w[..., :2]
    d_robot = robot_xy - robot_xy.gather(1, idx)
    d_ref = ref_xy - ref_xy.gather(1, idx)
    return (d_robot - d_ref).norm(dim=-1)


def heading_error_rad(robot_root_mat_w: Tensor, ref_root_mat_w: Tensor) -> Tensor:
    """|wrap(yaw_robot - yaw_ref)| of the root, (B, T, 3, 3) twice -> (B, T) rad.

    Zero where the reference's heading is undefined: its root's x axis within 30 degrees of
    the vertical (lying on the back or the front), where a yaw is noise, not a direction.
    """
    defined = ref_root_mat_w[..., :2, 0].norm(dim=-1) > 0.5
    err = wrap_rad(yaw_rad(robot_root_mat_w) - yaw_rad(ref_root_mat_w)).abs()
    return torch.where(defined, err, torch.zeros_like(err))


def frame_failures(
    data: dict[str, Tensor],
    cfg: EvalCfg,
    bodies: BodyIndex,
    terrain: bool,
    dt_s: float,
    since: Tensor | None = None,
) -> dict[str, Tensor]:
    """Each term of bwm's criterion, (B, T) bool, in `FAILURE_TERMS` order.

    Args:
        data: Trajectories: `robot_body_pos_w`, `ref_body_pos_w` (B, T, K, 3);
            `{robot,ref}_root_mat_w`, `{robot,ref}_torso_mat_w` (B, T, 3, 3).
        cfg: The thresholds.
        bodies: Where the root, torso, feet and end effectors are among the tracked bodies.
        terrain: Score the world-frame root position too (Terrain split).
        dt_s: Frame period.
        since: First frame (B,) the displacement term may look back to (recovery windows).
    """
    rp, fp = data["robot_body_pos_w"], data["ref_body_pos_w"]
    rm, fm = data["robot_root_mat_w"], data["ref_root_mat_w"]
    root, ee = bodies.root, bodies.end_effectors
    ee_err = (rp[:, :, ee, 2] - fp[:, :, ee, 2]).abs()
    window = round(cfg.displacement_window_s / dt_s)
    root_err = (rp[:, :, root] - fp[:, :, root]).norm(dim=-1)
    return {
        "down": fell_frames(data, bodies, cfg, dt_s),
        "fall_height": (rp[:, :, root, 2] - fp[:, :, root, 2]).abs() > cfg.fall_height_m,
        # The z component of gravity in the root frame is -R[2, 2].
        "fall_tilt": (rm[..., 2, 2] - fm[..., 2, 2]).abs() > cfg.fall_tilt,
        "fall_end_effector": (ee_err > cfg.fall_end_effector_height_m).any(-1),
        "pose": pose_error_m(rp, rm, fp, fm, root) > cfg.pose_error_m,
        "heading": heading_error_rad(rm, fm) > cfg.heading_error_rad,
        "displacement": displacement_error_m(rp[:, :, root], fp[:, :, root], window, since)
        > cfg.displacement_error_m,
        "terrain_root": (root_err > cfg.terrain_root_error_m) & terrain,
    }


def any_failure(terms: dict[str, Tensor]) -> Tensor:
    """Frames (B, T) where any of the terms fails."""
    return torch.stack(list(terms.values())).any(0)


def first_failure(terms: dict[str, Tensor], valid: Tensor) -> tuple[Tensor, Tensor]:
    """Index into `terms` (B,) and frame (B,) of each clip's first failure, -1 if none.

    When several terms fail on that frame the first in the dict's order is named.
    """
    stacked = torch.stack(list(terms.values()), -1) & valid[..., None]
    bad = stacked.any(-1)
    none = torch.full((bad.shape[0],), -1, dtype=torch.long, device=bad.device)
    first = torch.where(bad.any(1), bad.float().argmax(1), none)
    row = stacked[torch.arange(len(first)), first.clamp_min(0)]
    term = torch.where(first >= 0, row.float().argmax(-1), none)
    return term, first


def success(failed: Tensor, valid: Tensor) -> Tensor:
    """A clip succeeds iff no valid frame failed (a fall fails; the clip is still scored)."""
    return ~(failed & valid).any(1)


def recovered(failed: Tensor, valid: Tensor, hold_frames: int) -> Tensor:
    """Fall SR: the last `hold_frames` valid frames of each clip all pass, (B,) bool.

    Being down at the start is allowed. `failed` must come from `frame_failures` with
    `since = recovery_start(valid, hold_frames)`, so the displacement term inside the window
    compares only what happened after the robot was up. A clip shorter than the window fails.
    """
    t = torch.arange(failed.shape[1], device=failed.device).expand_as(failed)
    start = recovery_start(valid, hold_frames)
    window = valid & (t >= start[:, None])
    return ~(failed & window).any(1) & (valid.sum(1) >= hold_frames)


def recovery_start(valid: Tensor, hold_frames: int) -> Tensor:
    """First frame (B,) of the final `hold_frames` valid frames of each clip."""
    return (valid.sum(1) - hold_frames).clamp_min(0)
