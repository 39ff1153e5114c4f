"""The critic: an MLP over the privileged observation (asymmetric actor-critic, paper 3.5)."""

from __future__ import annotations

from torch import Tensor, nn

from bwm.model.config import ModelCfg
from bwm.model.encoder import mlp
from bwm.model.normalizer import RunningNormalizer


class Critic(nn.Module):
    """Value function V(o_priv); separate from the Transformer, so it needs no cache."""

    def __init__(self, obs_dim: int, cfg: ModelCfg) -> None:
        """Build the critic.

        Args:
            obs_dim: Size of the privileged observation; the environment defines it.
            cfg: Model configuration; only `critic_hidden` is read.
        """
        super().__init__()
        if obs_dim < 1:
            raise ValueError(f"Critic obs_dim must be >= 1, got {obs_dim}")
        self.obs_dim = obs_dim
        self.normalizer = RunningNormalizer(obs_dim)
        self.net = mlp(obs_dim, cfg.critic_hidden, 1)

    def forward(self, obs: Tensor) -> Tensor:
        """Values of privileged observations, (..., obs_dim) -> (...,)."""
        return self.net(self.normalizer(obs)).squeeze(-1)
