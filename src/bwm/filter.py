"""The out-of-distribution command filter of paper 3.4, Eq. (3) and (4).

Stateless and closed form. Given the mixture G_{t-1} = {pi_k, mu_k, log sigma_k} emitted one step
earlier and the raw latent command z, pick the component k* by the responsibility rule of Eq. (3)
(log(pi_k + 1e-10) at native scale minus the Gaussian negative log-density averaged over the D
dimensions), test M^2_{k*}(z) > R_safe^2, and if it fires retract z radially toward mu_{k*} onto
the ellipsoid M^2 = R_safe^2 by Eq. (4). Log sigma is clamped to [-3, 10] before any use.

Nothing non-finite comes out whatever comes in: inputs are sanitized (NaN -> 0, +-inf -> the
largest finite value), latents and means are clipped to +-1e15 for the arithmetic (keeps M^2
finite in float32 and bfloat16; no real latent is within orders of magnitude of it), and every
branch is a torch.where, with no Python branch on tensor values and no host synchronisation.
float16 is not supported (its range is too small for these guarantees).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

LOG_SIGMA_MIN = -3.0  # paper 3.4
"""Lower clamp of log sigma before use."""
LOG_SIGMA_MAX = 10.0  # paper 3.4
"""Upper clamp of log sigma before use."""
WEIGHT_EPS = 1e-10  # paper Eq. 3
"""Added to pi_k inside the logarithm of the responsibility rule."""
R_SAFE = 3.0  # paper 4.1
"""The deployed safety radius."""
LATENT_ABS_MAX = 1e15
"""Magnitude latents and means are clipped to for the arithmetic (64 * (2e15 e^3)^2 < 3.4e38)."""


@dataclass(frozen=True, kw_only=True)
class FilterCfg:
    """Settings of the OOD filter."""

    r_safe: float = R_SAFE
    """Safety radius R_safe in Mahalanobis units; inf disables the filter, 0 retracts to mu."""
    log_sigma_min: float = LOG_SIGMA_MIN
    """Lower clamp of the mixture's log sigma."""
    log_sigma_max: float = LOG_SIGMA_MAX
    """Upper clamp of the mixture's log sigma."""

    def __post_init__(self) -> None:
        if math.isnan(self.r_safe) or self.r_safe < 0:
            raise ValueError(f"FilterCfg.r_safe must be >= 0 (inf allowed), got {self.r_safe}")
        lo, hi = self.log_sigma_min, self.log_sigma_max
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(
                f"FilterCfg log sigma bounds must be finite with min < max: {lo}, {hi}"
            )


class FilterResult(NamedTuple):
    """Outcome of `retract` for a batch; leading shape (...,) as the command's."""

    z: Tensor
    """The committed command z*: retracted where fired, the input otherwise, (..., D)."""
    k: Tensor
    """Selected component k* of Eq. (3), int64 (...,)."""
    m2: Tensor
    """Squared Mahalanobis radius of the raw command under k*, (...,)."""
    fired: Tensor
    """Whether M^2 > R_safe^2, bool (...,)."""


def responsibility_scores(
    z: Tensor, weights: Tensor, mu: Tensor, log_sigma: Tensor
) -> tuple[Tensor, Tensor]:
    """The bracket of Eq. (3) for every component, and the M^2 it contains.

    Args:
        z: Command, (..., D), finite.
        weights: Mixture weights pi_k, (..., K).
        mu: Means, (..., K, D), finite.
        log_sigma: Log standard deviations, already clamped, (..., K, D).

    Returns:
        (scores, m2): each (..., K); k* is the argmax of scores.
    """
    dim = z.shape[-1]
    m2 = ((z.unsqueeze(-2) - mu) / torch.exp(log_sigma)).square().sum(-1)
    neg_log_n = torch.add(m2, log_sigma.sum(-1), alpha=2.0) + dim * math.log(2.0 * math.pi)
    return torch.sub(torch.log(weights + WEIGHT_EPS), neg_log_n, alpha=1.0 / (2 * dim)), m2


def retract(
    z: Tensor,
    weights: Tensor,
    mu: Tensor,
    log_sigma: Tensor,
    r_safe: float | Tensor,
    *,
    log_sigma_min: float = LOG_SIGMA_MIN,
    log_sigma_max: float = LOG_SIGMA_MAX,
) -> FilterResult:
    """Check a command against a mixture and retract it if out of distribution (Eq. 3, 4).

    Args:
        z: Raw latent command z_raw, (..., D).
        weights: Mixture weights pi_k (probabilities), (..., K).
        mu: Component means, (..., K, D).
        log_sigma: Component log sigmas, (..., K, D); clamped to the bounds before use.
        r_safe: Safety radius, a float or a tensor broadcastable to (...,); inf is a no-op.
        log_sigma_min: Lower clamp of log sigma.
        log_sigma_max: Upper clamp of log sigma.

    Returns:
        The committed command, k*, M^2_{k*}(z_raw) and whether the filter fired.
    """
    z_in = torch.nan_to_num(z)
    z_c = z_in.clamp(-LATENT_ABS_MAX, LATENT_ABS_MAX)
    mu = torch.nan_to_num(mu).clamp(-LATENT_ABS_MAX, LATENT_ABS_MAX)
    log_sigma = torch.nan_to_num(log_sigma.clamp(log_sigma_min, log_sigma_max), nan=0.0)
    # Weights need no cleaning for finiteness: a NaN or negative pi only changes which k wins.
    scores, m2_all = responsibility_scores(z_c, weights, mu, log_sigma)
    k = scores.argmax(dim=-1, keepdim=True)
    m2 = m2_all.gather(-1, k)
    mu_k = mu.gather(-2, k.unsqueeze(-1).expand(*k.shape, z.shape[-1])).squeeze(-2)
    if isinstance(r_safe, Tensor):
        r = r_safe.to(dtype=z_c.dtype, device=z_c.device).unsqueeze(-1)
        fired = m2 > r * r
    else:  # a Python float: no tensor to build on the hot path
        r = float(r_safe)
        fired = m2 > r * r  # r * r, not r ** 2: huge radii give inf, not OverflowError
    # Where it fires M^2 > R^2 >= 0, so the ratio is finite; elsewhere z_star is discarded.
    ratio = retraction_ratio(m2, r)
    z_star = torch.addcmul(mu_k, ratio, z_c - mu_k)
    z_out = torch.where(fired, z_star, z_in)
    return FilterResult(z_out, k.squeeze(-1), m2.squeeze(-1), fired.squeeze(-1))


def retraction_ratio(m2: Tensor, r_safe: float | Tensor) -> Tensor:
    """R / M of Eq. (4), the factor the retraction scales z_raw - mu by; finite for any M^2.

    Args:
        m2: Squared Mahalanobis radii, (...,).
        r_safe: Safety radius, a float or a tensor broadcastable to m2.
    """
    return torch.rsqrt(m2.clamp_min(torch.finfo(m2.dtype).tiny)) * r_safe


def mahalanobis_sq(z: Tensor, mu: Tensor, log_sigma: Tensor) -> Tensor:
    """M^2(z) = sum_i ((z_i - mu_i) / sigma_i)^2 for one component per sample.

    Args:
        z: Points, (..., D).
        mu: Means, (..., D).
        log_sigma: Log sigmas (the caller clamps them), (..., D).

    Returns:
        Squared radii, (...,).
    """
    return ((z - mu) / torch.exp(log_sigma)).square().sum(-1)
