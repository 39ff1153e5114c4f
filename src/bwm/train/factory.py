"""Build the actor-critic a `TrainCfg` names."""

from __future__ import annotations

from bwm.observations import FRAME_DIM
from bwm.train.config import TrainCfg
from bwm.train.policies import BWMActorCritic, MLPActorCritic


def build_policy(cfg: TrainCfg, critic_dim: int) -> BWMActorCritic | MLPActorCritic:
    """The BWM or the MLP baseline, on `cfg.device`."""
    m = cfg.model
    if cfg.policy == "bwm":
        policy = BWMActorCritic(m, critic_dim, cfg.aux, cfg.num_envs)
    else:
        policy = MLPActorCritic(FRAME_DIM, m.state_dim, m.action_dim, critic_dim, cfg.mlp_hidden, m)
    return policy.to(cfg.device)
