"""The privileged expert: the MLP tracker's input plus the path features only a simulator has.

Its actor reads [normalised (current reference frame, s_t), a_{t-1}, normalised privileged],
the first part exactly the MLP baseline's, so a DAgger-distilled MLP student's weights load into
it with zero weights on the privileged columns (`warm_start`): PPO then begins from a policy
that already stands and walks, and acts exactly as the student did until the update moves it.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
from torch import Tensor, nn

from bwm.model import action_log_prob
from bwm.model.config import ModelCfg
from bwm.model.normalizer import Reduce, RunningNormalizer
from bwm.train.policies import Evaluation, MLPActorCritic, gaussian_entropy

__all__ = ["ExpertActorCritic", "bc_error", "warm_start"]


def bc_error(mean: Tensor, target: Tensor, cap: float) -> Tensor:
    """Squared error to the teacher's action summed over joints, capped per sample, (...,).

    The cap keeps a state the teacher handles badly (or one far from its data) from dominating
    the anchor: beyond `cap` the sample pulls no more (and has no gradient).
    """
    return (mean - target).square().sum(-1).clamp_max(cap)


class ExpertActorCritic(MLPActorCritic):
    """`MLPActorCritic` whose actor also sees `obs["privileged"]` (N, P).

    Args:
        frame_dim: One reference frame (44).
        state_dim: s_t (67).
        action_dim: Joints (29).
        critic_dim: The critic's input (its privileged part included).
        privileged_dim: P, the expert's extra input.
        hidden: Actor hidden widths.
        model_cfg: Critic settings and the initial action log-std.
    """

    def __init__(
        self,
        frame_dim: int,
        state_dim: int,
        action_dim: int,
        critic_dim: int,
        privileged_dim: int,
        hidden: tuple[int, ...],
        model_cfg: ModelCfg,
    ) -> None:
        super().__init__(frame_dim, state_dim, action_dim, critic_dim, hidden, model_cfg)
        self.privileged_dim = privileged_dim
        self.priv_normalizer = RunningNormalizer(privileged_dim)
        first = self.actor[0]
        assert isinstance(first, nn.Linear)
        wide = nn.Linear(first.in_features + privileged_dim, first.out_features)
        with torch.no_grad():
            wide.weight[:, : first.in_features] = first.weight
            wide.weight[:, first.in_features :] = 0.0
            wide.bias.copy_(first.bias)
        self.actor[0] = wide
        self.bc_weight = 0.0
        """Weight of the behaviour-cloning anchor in `aux_loss` (the trainer sets it)."""
        self.bc_cap = math.inf
        """Per-sample cap of the anchor's squared error (`bc_error`)."""

    def action_mean(self, obs: dict[str, Tensor]) -> Tensor:
        """Deterministic action from the student's inputs and the privileged ones."""
        x = self.normalizer(self._frame_state(obs))
        p = self.priv_normalizer(obs["privileged"])
        return self.actor(torch.cat([x, obs["prev_action"], p], -1))

    def update_normalizers(self, data: dict[str, Tensor], reduce: Reduce | None = None) -> None:
        """Merge a segment's observations into the input statistics."""
        super().update_normalizers(data, reduce)
        self.priv_normalizer.update(data["privileged"], reduce)

    def evaluate(self, seg: dict[str, Tensor], prefix: None) -> Evaluation:
        """Recompute a segment (B, T, ...); `aux` holds the anchor's error with teacher labels."""
        mean = self.action_mean(seg)
        log_std = self.log_std.expand_as(mean)
        aux = {}
        if "teacher_action" in seg:
            aux["bc"] = bc_error(mean, seg["teacher_action"], self.bc_cap).mean()
        return Evaluation(
            action_log_prob(seg["action"], mean, log_std),
            gaussian_entropy(log_std),
            self.critic(seg["critic"]),
            mean,
            log_std,
            aux,
        )

    def aux_loss(self, aux: dict[str, Tensor]) -> Tensor:
        """The behaviour-cloning anchor, bc_weight * capped squared error (0 without labels)."""
        if "bc" not in aux:
            return self.log_std.new_zeros(())
        return self.bc_weight * aux["bc"]


def warm_start(expert: ExpertActorCritic, student_path: Path) -> None:
    """Load an MLP student's actor, its input statistics and its log-std into `expert`.

    The privileged columns of the first layer stay zero, so the expert's action equals the
    student's; the critic (whose input is wider) and the privileged statistics start fresh.

    Raises:
        BwmInputError: When the checkpoint is not an MLP policy of the same sizes.
    """
    from bwm.checkpoint import load_checkpoint
    from bwm.errors import BwmInputError

    state = load_checkpoint(student_path)["policy"]
    own = expert.state_dict()
    keys = [k for k in state if k.startswith(("actor.", "normalizer.")) or k == "log_std"]
    if "actor.0.weight" not in state:
        raise BwmInputError(
            student_path, "no MLP actor in this checkpoint", "distil one with --policy mlp"
        )
    w = state["actor.0.weight"]
    p = expert.privileged_dim
    bad = [k for k in keys if k != "actor.0.weight" and own[k].shape != state[k].shape]
    if bad or own["actor.0.weight"].shape != (w.shape[0], w.shape[1] + p):
        raise BwmInputError(
            student_path,
            f"its MLP does not fit the expert (mismatched {bad or ['actor.0.weight']})",
            "distil the student with the expert's --train.mlp-hidden",
        )
    with torch.no_grad():
        for k in keys:
            if k == "actor.0.weight":
                own[k][:, : w.shape[1]] = w
                own[k][:, w.shape[1] :] = 0.0
            else:
                own[k].copy_(state[k])
