"""The three linear heads of Eq. (1) and the mixture log-likelihood of Eq. (2)."""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor, nn

from bwm.model.config import ModelCfg


class BWMOutput(NamedTuple):
    """What the network emits for each token; leading shape (B,) from a step, (B, T) otherwise."""

    action_mean: Tensor
    """Mean of the Gaussian policy over PD targets a_t, (..., action_dim)."""
    action_log_std: Tensor
    """Learned state-independent log-std, broadcast to (..., action_dim)."""
    next_state: Tensor
    """Predicted next proprioception s_hat_{t+1}, (..., state_dim)."""
    logits: Tensor
    """Unnormalised mixture log-weights, (..., K)."""
    weights: Tensor
    """Mixture weights pi_k = softmax(logits), (..., K)."""
    mu: Tensor
    """Component means over the next latent z_{t+1}, (..., K, latent_dim)."""
    log_sigma: Tensor
    """Component log standard deviations, unclamped, (..., K, latent_dim)."""


class Heads(nn.Module):
    """Action mean + log-std, next state, and the K-component diagonal GMM G_t (Eq. 1)."""

    def __init__(self, cfg: ModelCfg) -> None:
        super().__init__()
        self.num_mixtures, self.latent_dim = cfg.num_mixtures, cfg.latent_dim
        self.action = nn.Linear(cfg.d_model, cfg.action_dim)
        self.action_log_std = nn.Parameter(torch.full((cfg.action_dim,), cfg.init_action_log_std))
        self.next_state = nn.Linear(cfg.d_model, cfg.state_dim)
        self.gmm = nn.Linear(cfg.d_model, cfg.gmm_dim)
        # A near-zero initial action mean keeps the first PPO iterations close to the default pose.
        with torch.no_grad():
            self.action.weight.mul_(0.01)
            self.action.bias.zero_()

    def forward(self, h: Tensor) -> BWMOutput:
        """Read the heads off final hidden states h, shape (..., d_model)."""
        k, d = self.num_mixtures, self.latent_dim
        mean = self.action(h)
        g = self.gmm(h)
        logits = g[..., :k]
        mu = g[..., k : k + k * d].unflatten(-1, (k, d))
        log_sigma = g[..., k + k * d :].unflatten(-1, (k, d))
        return BWMOutput(
            action_mean=mean,
            action_log_std=self.action_log_std.expand_as(mean),
            next_state=self.next_state(h),
            logits=logits,
            weights=torch.softmax(logits, dim=-1),
            mu=mu,
            log_sigma=log_sigma,
        )


def gmm_log_prob(z: Tensor, logits: Tensor, mu: Tensor, log_sigma: Tensor) -> Tensor:
    """Log-density of z under a diagonal Gaussian mixture, log G(z), by log-sum-exp.

    Args:
        z: Points, shape (..., D).
        logits: Unnormalised log-weights (logits, or log of weights that sum to one), (..., K).
        mu: Component means, (..., K, D).
        log_sigma: Component log standard deviations, (..., K, D).

    Returns:
        log sum_k pi_k N(z; mu_k, diag(sigma_k^2)), shape (...,).
    """
    log_w = torch.log_softmax(logits, dim=-1)
    u = (z.unsqueeze(-2) - mu) * torch.exp(-log_sigma)
    dim = z.shape[-1]
    log_n = -0.5 * u.square().sum(-1) - log_sigma.sum(-1) - 0.5 * dim * math.log(2.0 * math.pi)
    return torch.logsumexp(log_w + log_n, dim=-1)


def action_log_prob(action: Tensor, mean: Tensor, log_std: Tensor) -> Tensor:
    """Log-density of actions under the diagonal Gaussian policy, summed over joints.

    Args:
        action: Actions, (..., A).
        mean: Policy means, (..., A).
        log_std: Log standard deviations, broadcastable to (..., A).

    Returns:
        Log-probabilities, shape (...,).
    """
    u = (action - mean) * torch.exp(-log_std)
    return (-0.5 * u.square() - log_std - 0.5 * math.log(2.0 * math.pi)).sum(-1)
