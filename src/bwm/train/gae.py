"""Generalised advantage estimation (Schulman et al. 2016) over a rollout segment."""

from __future__ import annotations

import torch
from torch import Tensor


def compute_gae(
    rewards: Tensor,
    values: Tensor,
    dones: Tensor,
    last_values: Tensor,
    gamma: float,
    lam: float,
) -> tuple[Tensor, Tensor]:
    """Advantages and returns of a segment.

    Args:
        rewards: r_t, shape (N, T).
        values: V(s_t) under the behaviour policy, shape (N, T).
        dones: The episode ended after step t (termination or time-out), bool (N, T).
        last_values: V(s_T), the state after the segment, shape (N,).
        gamma: Discount.
        lam: GAE lambda.

    Returns:
        (advantages, returns), each shape (N, T); returns = advantages + values.
    """
    not_done = (~dones).to(values.dtype)
    next_values = torch.cat([values[:, 1:], last_values[:, None]], dim=1)
    deltas = rewards + gamma * next_values * not_done - values
    advantages = torch.empty_like(values)
    running = torch.zeros_like(last_values)
    # A reverse scan over T (24 by default); each step is batched over environments.
    for t in range(values.shape[1] - 1, -1, -1):
        running = deltas[:, t] + gamma * lam * not_done[:, t] * running
        advantages[:, t] = running
    return advantages, advantages + values
