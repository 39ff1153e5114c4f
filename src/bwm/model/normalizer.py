"""Running observation normalization, carried inside the networks.

Export and deployment then apply exactly the statistics training used.

Written here rather than taken from rsl_rl: it must live in the deployed module (no training
stack at deployment), be frozen while a segment is recomputed (the first-epoch PPO ratio stays
1), and merge per-rank moments under torch.distributed.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn

Reduce = Callable[[Tensor], Tensor]
"""Sums a tensor over processes (identity without torch.distributed)."""


class RunningNormalizer(nn.Module):
    """y = (x - mean) / sqrt(var + eps), with mean and var merged over every update.

    Starts as the identity (mean 0, var 1, count 0); the first update replaces it.
    """

    mean: Tensor
    var: Tensor
    count: Tensor

    def __init__(self, dim: int, eps: float = 1e-2) -> None:
        """Statistics for `dim` features; `eps` floors the variance (rsl_rl uses 1e-2)."""
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    def forward(self, x: Tensor) -> Tensor:
        """Normalize (..., dim)."""
        return (x - self.mean) * torch.rsqrt(self.var + self.eps)

    @torch.no_grad()
    def update(self, x: Tensor, reduce: Reduce | None = None) -> None:
        """Merge the moments of the samples x (..., dim) (Chan et al.'s parallel update).

        Args:
            x: Samples; every leading axis counts as a sample.
            reduce: Sums over processes, so every rank ends with the same statistics.
        """
        x = x.reshape(-1, x.shape[-1]).to(torch.float64)
        moments = torch.cat((x.new_full((1,), x.shape[0]), x.sum(0), x.square().sum(0)))
        if reduce is not None:
            moments = reduce(moments)
        n_b, s1, s2 = moments[0], moments[1 : 1 + x.shape[1]], moments[1 + x.shape[1] :]
        mean_b = s1 / n_b
        var_b = (s2 / n_b - mean_b.square()).clamp_min(0.0)
        n_a, mean_a, var_a = self.count, self.mean.double(), self.var.double()
        n = n_a + n_b
        delta = mean_b - mean_a
        mean = mean_a + delta * (n_b / n)
        var = (var_a * n_a + var_b * n_b + delta.square() * (n_a * n_b / n)) / n
        self.mean.copy_(mean)
        self.var.copy_(var)
        self.count.copy_(n)
