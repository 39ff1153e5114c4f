"""Build the actor-critic a `TrainCfg` names."""

from __future__ import annotations

from bwm.train.config import TrainCfg
from bwm.train.policies import BWMActorCritic, MLPActorCritic

REFERENCE_FRAME_DIM = 44
"""Entries of one reference frame in the window (29 + 6 + 3 + 3 + 3, paper 3.2)."""


def build_policy(cfg: TrainCfg, critic_dim: int) -> BWMActorCritic | MLPActorCritic:
    """The BWM or the MLP baseline, on `cfg.device`."""
    m = cfg.model
    if cfg.policy == "bwm":
        policy = BWMActorCritic(m, critic_dim, cfg.aux, cfg.num_envs)
    else:
        policy = MLPActorCritic(
            REFERENCE_FRAME_DIM, m.state_dim, m.action_dim, critic_dim, cfg.mlp_hidden, m
        )
    return policy.to(cfg.device)
