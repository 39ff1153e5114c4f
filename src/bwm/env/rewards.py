"""Every reward row of paper Table 2 as a pure function over batched tensors.

Tracking terms are r = exp(-|e|^2 / sigma^2) (paper Eq. 5), where |e|^2 is a mean over the
bodies a term covers (mjlab's convention). Anchor terms act on the root in the world; the
relative-body terms on all tracked links in the root frame (robot links in the robot root
frame, reference links in the reference root frame); the local terms on the head proxy, the
wrists and the feet in the root frame (paper 3.5). Each term is returned separately so it can
be logged; `combine` weighs them, applies the recovery gate and sums.
"""

from __future__ import annotations

import functools

import torch

from bwm.env.config import PENALTY_TERMS, TRACKING_TERMS, RewardCfg, reward_sigmas
from bwm.state import BodyIndex, TrackState
from bwm.tmath import mat_angle, mat_apply_inv, mat_relative


def in_root_frame(s: TrackState) -> tuple[torch.Tensor, torch.Tensor]:
    """Tracked body positions (N, B, 3) and rotation matrices (N, B, 3, 3) in the root frame."""
    m_root = s.root_mat_w[:, None]
    pos = mat_apply_inv(m_root, s.body_pos_w - s.root_pos_w[:, None])
    return pos, mat_relative(m_root, s.body_mat_w)


def _local_points(pos_b: torch.Tensor, mat_b: torch.Tensor, idx: BodyIndex) -> torch.Tensor:
    """Head proxy and wrists in the root frame from root-frame bodies, (N, 3, 3)."""
    head = pos_b[:, idx.torso] + mat_b[:, idx.torso] @ idx.head_offset_in_torso_m
    return torch.cat([head[:, None], pos_b[:, idx.wrists]], dim=1)


def _mean_sq(e: torch.Tensor) -> torch.Tensor:
    """Mean over bodies of the squared norm: (N, B, 3) -> (N,)."""
    return e.square().sum(-1).mean(-1)


def tracking_errors(
    robot: TrackState,
    ref: TrackState,
    idx: BodyIndex,
    robot_in_root: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> dict[str, torch.Tensor]:
    """Squared errors |e|^2 of every tracking term, each (N,).

    Orientation errors are rotation angles in radians.

    Args:
        robot: Robot state.
        ref: Reference state at the same time.
        idx: Links of the single terms.
        robot_in_root: `in_root_frame(robot)` if the caller already has it.
    """
    r_pos, r_mat = robot_in_root if robot_in_root is not None else in_root_frame(robot)
    f_pos, f_mat = ref.in_root if ref.in_root is not None else in_root_frame(ref)
    body_angle_sq = mat_angle(mat_relative(r_mat, f_mat)).square()
    anchor_angle = mat_angle(mat_relative(robot.root_mat_w, ref.root_mat_w))
    return {
        "anchor_pos": (ref.root_pos_w - robot.root_pos_w).square().sum(-1),
        "anchor_ori": anchor_angle.square(),
        "body_pos": _mean_sq(f_pos - r_pos),
        "body_ori": body_angle_sq.mean(-1),
        "body_lin_vel": _mean_sq(ref.body_lin_vel_w - robot.body_lin_vel_w),
        "body_ang_vel": _mean_sq(ref.body_ang_vel_w - robot.body_ang_vel_w),
        "local_points": _mean_sq(
            _local_points(f_pos, f_mat, idx) - _local_points(r_pos, r_mat, idx)
        ),
        "local_wrist_ori": body_angle_sq[:, idx.wrists].mean(-1),
        "local_feet": _mean_sq(f_pos[:, idx.feet] - r_pos[:, idx.feet]),
    }


def sigmas(cfg: RewardCfg) -> dict[str, float]:
    """Kernel width of every tracking term (paper Table 2)."""
    return dict(_sigmas(cfg))


@functools.lru_cache(maxsize=16)
def _sigmas(cfg: RewardCfg) -> tuple[tuple[str, float], ...]:
    # Read once per config: the field scan costs more than the kernels at 64 envs.
    return tuple(reward_sigmas(cfg).items())


@functools.lru_cache(maxsize=64)
def _constant(values: tuple, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """A small constant tensor, made once per device and never modified in place.

    A per-step copy from the host would make a GPU step wait (a blocking host-to-device copy).
    """
    return torch.tensor(values, dtype=dtype, device=device)


def weights(cfg: RewardCfg) -> dict[str, float]:
    """Weight of every term (paper Table 2)."""
    return dict(_weights(cfg))


@functools.lru_cache(maxsize=16)
def _weights(cfg: RewardCfg) -> tuple[tuple[str, float], ...]:
    names = (*TRACKING_TERMS, *PENALTY_TERMS)
    return tuple((name, getattr(cfg, f"{name}_weight")) for name in names)


def tracking_rewards(errors: dict[str, torch.Tensor], cfg: RewardCfg) -> dict[str, torch.Tensor]:
    """Gaussian kernel exp(-|e|^2 / sigma^2) of every term (paper Eq. 5), each (N,) in (0, 1]."""
    sig = sigmas(cfg)
    e = torch.stack([errors[k] for k in sig])
    inv_var = _constant(tuple(1.0 / s**2 for s in sig.values()), e.dtype, e.device)
    return dict(zip(sig, torch.exp(-e * inv_var[:, None]).unbind(0), strict=True))


def action_rate(action: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
    """|a_t - a_{t-1}|^2, (N, J) -> (N,)."""
    return (action - prev_action).square().sum(-1)


def joint_limit(joint_pos: torch.Tensor, limits: torch.Tensor) -> torch.Tensor:
    """Summed violation of soft limits (J, 2) by joint angles (N, J) -> (N,)."""
    below = (limits[:, 0] - joint_pos).clamp_min(0.0)
    above = (joint_pos - limits[:, 1]).clamp_min(0.0)
    return (below + above).sum(-1)


def soft_limits(limits: torch.Tensor, factor: float) -> torch.Tensor:
    """Joint ranges (J, 2) shrunk about their middle to `factor` of their width."""
    mid = limits.mean(-1, keepdim=True)
    return mid + factor * (limits - mid)


def undesired_contacts(self_contact_count: torch.Tensor) -> torch.Tensor:
    """Number of robot-robot contacts (mjlab's self-collision term), (N,) -> (N,)."""
    return self_contact_count


def anti_shake(root_ang_vel_b: torch.Tensor) -> torch.Tensor:
    """|omega_root|^2 of the base angular velocity (N, 3) -> (N,)."""
    return root_ang_vel_b.square().sum(-1)


def ankle_acc(joint_vel: torch.Tensor, prev_joint_vel: torch.Tensor, dt: float) -> torch.Tensor:
    """Summed squared ankle joint accelerations from velocities (N, A) one step apart -> (N,)."""
    return ((joint_vel - prev_joint_vel) / dt).square().sum(-1)


def penalty_terms(
    action: torch.Tensor,
    prev_action: torch.Tensor,
    robot: TrackState,
    prev_joint_vel: torch.Tensor,
    soft_joint_limits: torch.Tensor,
    self_contact_count: torch.Tensor,
    ankle_ids: torch.Tensor,
    dt: float,
) -> dict[str, torch.Tensor]:
    """The plain penalties of Table 2, unweighted, each (N,).

    Args:
        action: a_t, (N, J).
        prev_action: a_{t-1}, (N, J).
        robot: Robot state after the step.
        prev_joint_vel: Joint velocities one control step earlier, (N, J).
        soft_joint_limits: (J, 2).
        self_contact_count: Robot-robot contacts, (N,).
        ankle_ids: Ankle joints in control order, (A,).
        dt: Control period.
    """
    root_ang_vel_b = mat_apply_inv(robot.root_mat_w, robot.body_ang_vel_w[:, robot.root_index])
    return {
        "action_rate": action_rate(action, prev_action),
        "joint_limit": joint_limit(robot.joint_pos, soft_joint_limits),
        "undesired_contacts": undesired_contacts(self_contact_count),
        "anti_shake": anti_shake(root_ang_vel_b),
        "ankle_acc": ankle_acc(robot.joint_vel[:, ankle_ids], prev_joint_vel[:, ankle_ids], dt),
    }


def recovery_gate(robot_root_z: torch.Tensor, ref_root_z: torch.Tensor, low: float, high: float):
    """Smooth target-relative gate in [0, 1] from the robot/reference anchor height ratio (N,).

    A smoothstep of the ratio between `low` (gate 0) and `high` (gate 1): the precise tracking
    terms fade in as a fallen robot rises towards the reference's height, so it is not
    penalized for tracking badly while it is still standing up (paper 3.5).
    """
    ratio = robot_root_z / ref_root_z.clamp_min(1e-3)
    x = ((ratio - low) / (high - low)).clamp(0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def combine(
    terms: dict[str, torch.Tensor], cfg: RewardCfg, gate: torch.Tensor, scale: float
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Weighted sum of all terms with the gate on `cfg.gated_terms`.

    Args:
        terms: Unweighted value of every term, (N,) each.
        cfg: Weights.
        gate: Recovery gate (N,); 1 where no fallen start is recovering.
        scale: Overall factor (the control period, mjlab's convention).

    Returns:
        Total reward (N,) and every weighted, gated, scaled term (N,).
    """
    w = weights(cfg)
    values = torch.stack(list(terms.values()))
    coef = _constant(tuple(w[k] * scale for k in terms), values.dtype, values.device)
    gated = _constant(tuple(k in cfg.gated_terms for k in terms), torch.bool, values.device)
    weighted = values * coef[:, None] * torch.where(gated[:, None], gate[None], 1.0)
    return weighted.sum(0), dict(zip(terms, weighted.unbind(0), strict=True))
