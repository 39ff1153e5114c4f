"""A bwm checkpoint behind the peer interface (the evaluation policy, deterministic)."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor

from bwm.filter import R_SAFE
from bwm.state import Observation, TrackState


class CheckpointPeer:
    """A `bwm train` checkpoint: the BWM through its deployed controller, or the MLP's mean.

    It reads only bwm's own observation; `fired` and `m2` keep the filter's last decision and
    Mahalanobis distance per environment (zeros for the MLP) for the fire-rate column.
    """

    def __init__(self, path: str | Path, num_envs: int, r_safe: float = R_SAFE) -> None:
        """Load `path` for `num_envs` environments with the filter at `r_safe`."""
        from bwm.eval.policy import load_eval_policy

        self.policy = load_eval_policy(path, num_envs, r_safe)
        self.name = self.policy.name
        self.fired = torch.zeros(num_envs, dtype=torch.bool)
        self.m2 = torch.zeros(num_envs)

    def reset(self, mask: Tensor) -> None:
        """Clear the KV cache and filter state of the environments in `mask` (B,)."""
        self.policy.reset(mask)

    def act(self, obs: Observation, robot: TrackState, ref: TrackState) -> Tensor:
        """The policy's action (B, 29) for `obs` (robot and reference are not used)."""
        action, self.fired, self.m2 = self.policy.act(obs)
        return action
