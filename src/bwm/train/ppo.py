"""The PPO objective and the KL-adaptive learning rate, as pure functions."""

from __future__ import annotations

import torch
from torch import Tensor


def surrogate_loss(
    log_prob: Tensor, old_log_prob: Tensor, advantages: Tensor, clip: float
) -> tuple[Tensor, Tensor]:
    """Clipped surrogate (to minimise) and the ratio, any matching shapes."""
    ratio = torch.exp(log_prob - old_log_prob)
    unclipped = -advantages * ratio
    clipped = -advantages * ratio.clamp(1.0 - clip, 1.0 + clip)
    return torch.maximum(unclipped, clipped).mean(), ratio


def value_loss(value: Tensor, old_value: Tensor, returns: Tensor, clip: float) -> Tensor:
    """Clipped value loss (rsl_rl's), any matching shapes."""
    clipped = old_value + (value - old_value).clamp(-clip, clip)
    return torch.maximum((value - returns).square(), (clipped - returns).square()).mean()


def gaussian_kl(mean_old: Tensor, log_std_old: Tensor, mean: Tensor, log_std: Tensor) -> Tensor:
    """Mean KL(old || new) of diagonal Gaussians, summed over the action axis."""
    var_old, var = (2 * log_std_old).exp(), (2 * log_std).exp()
    kl = log_std - log_std_old + (var_old + (mean_old - mean).square()) / (2 * var) - 0.5
    return kl.sum(-1).mean()


def adapt_learning_rate(
    lr: float, kl: float, desired_kl: float | None, bounds: tuple[float, float]
) -> float:
    """rsl_rl's rule: divide by 1.5 above twice the target KL, multiply below half of it."""
    if desired_kl is None:
        return lr
    if kl > 2.0 * desired_kl:
        lr /= 1.5
    elif 0.0 < kl < 0.5 * desired_kl:
        lr *= 1.5
    return min(max(lr, bounds[0]), bounds[1])
