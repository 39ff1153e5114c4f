"""The MLP baseline network (paper 4.1's comparison): a BeyondMimic-style tracker.

It sees only the current reference frame of the window, the proprioception and the last action;
evaluation and deployment load it without the training stack.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from bwm.model.config import ModelCfg
from bwm.model.critic import Critic
from bwm.model.encoder import mlp
from bwm.model.normalizer import Reduce, RunningNormalizer


class MLPTracker(nn.Module):
    """BeyondMimic-style MLP tracker: current reference frame + proprioception + last action.

    The network and its input statistics only; training wraps it (`bwm.train.policies`).
    """

    def __init__(
        self,
        frame_dim: int,
        state_dim: int,
        action_dim: int,
        critic_dim: int,
        hidden: tuple[int, ...],
        model_cfg: ModelCfg,
    ) -> None:
        super().__init__()
        self.frame_dim = frame_dim
        self.normalizer = RunningNormalizer(frame_dim + state_dim)
        self.actor: nn.Sequential = mlp(frame_dim + state_dim + action_dim, hidden, action_dim)
        self.log_std = nn.Parameter(torch.full((action_dim,), model_cfg.init_action_log_std))
        self.critic = Critic(critic_dim, model_cfg)
        last = self.actor[-1]
        assert isinstance(last, nn.Linear)
        with torch.no_grad():
            last.weight.mul_(0.01)
            last.bias.zero_()

    def action_mean(self, obs: dict[str, Tensor]) -> Tensor:
        """Deterministic action from the current reference frame, state and last action."""
        # Only the first frame of the window: the current reference, as BeyondMimic observes it.
        x = self.normalizer(self._frame_state(obs))
        return self.actor(torch.cat([x, obs["prev_action"]], -1))

    def _frame_state(self, obs: dict[str, Tensor]) -> Tensor:
        return torch.cat([obs["window"][..., : self.frame_dim], obs["state"]], -1)

    def update_normalizers(self, data: dict[str, Tensor], reduce: Reduce | None = None) -> None:
        """Merge the observations of a collected segment into the input statistics."""
        self.normalizer.update(self._frame_state(data), reduce)
        self.critic.normalizer.update(data["critic"], reduce)
