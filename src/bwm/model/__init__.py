"""The Behavior World Model network: encoder + FSQ branch, causal Transformer, heads, critic."""

from bwm.model.bwm import BehaviorWorldModel
from bwm.model.config import ModelCfg, bwm_paper
from bwm.model.critic import Critic
from bwm.model.encoder import ReferenceEncoder, reference_losses, reference_losses_per_sample
from bwm.model.fsq import fsq
from bwm.model.heads import BWMOutput, action_log_prob, gmm_log_prob
from bwm.model.transformer import KVCache

__all__ = [
    "BWMOutput",
    "BehaviorWorldModel",
    "Critic",
    "KVCache",
    "ModelCfg",
    "ReferenceEncoder",
    "action_log_prob",
    "bwm_paper",
    "fsq",
    "gmm_log_prob",
    "reference_losses",
    "reference_losses_per_sample",
]
