"""The two actor-critics the runner trains: the Behavior World Model and the MLP baseline.

Both expose the same three calls. `act` runs one rollout step for all environments and keeps
whatever recurrent state the policy has; `prefix` returns that state, detached, at the start of
a segment; `evaluate` recomputes a whole stored segment for a subset of environments, with
gradients, attached to that prefix, and returns what the PPO loss needs plus the auxiliary
losses. Their `critic` module values the privileged observation; the runner calls it once over
the collected segment, before the update, rather than at every rollout step.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor, nn

from bwm.controller import Controller
from bwm.filter import retraction_ratio
from bwm.model import BehaviorWorldModel, Critic, ModelCfg, action_log_prob, gmm_log_prob
from bwm.model.encoder import masked_mean, reference_losses
from bwm.model.mlp import MLPTracker
from bwm.model.normalizer import Reduce
from bwm.train.config import R_SAFE_TRAINING, AuxLossCfg

OBS_KEYS = (
    "window",
    "window_clean",
    "state",
    "prev_action",
    "critic",
    "episode_start",
    "privileged",
)
"""What the runner stores per step of the observation (the environment's `obs` mapping; the
privileged expert's environment adds `privileged`)."""


class Act(NamedTuple):
    """One rollout step's decision, per environment."""

    action: Tensor
    """Sampled action, (N, A)."""
    log_prob: Tensor
    """log pi(a | history), (N,)."""
    mean: Tensor
    """Action mean, (N, A)."""
    log_std: Tensor
    """Action log-std, (N, A)."""
    fired: Tensor
    """The deployment filter fired, bool (N,) (always False in training, R_safe = inf)."""
    extras: dict[str, Tensor] | None = None
    """Further per-step tensors the collector stores by name (distillation's teacher labels)."""


class Evaluation(NamedTuple):
    """A segment recomputed with gradients, leading shape (B, T)."""

    log_prob: Tensor
    entropy: Tensor
    value: Tensor
    mean: Tensor
    log_std: Tensor
    aux: dict[str, Tensor]
    """Auxiliary losses (scalars, unweighted) by name; empty for the MLP."""


def filter_as_affine(
    z_raw: Tensor, z_filtered: Tensor, m2: Tensor, fired: Tensor, r_safe: float | Tensor
) -> tuple[Tensor, Tensor]:
    """The filter's retraction of one step as z* = offset + ratio * z_raw (Eq. 4).

    Eq. (4) is z* = mu + (R / M) (z_raw - mu): with ratio = R / M where the filter fired (1
    elsewhere), offset = z* - ratio * z_raw = (1 - ratio) mu, so no division by 1 - ratio.

    Args:
        z_raw: Raw commands, (N, D).
        z_filtered: Committed commands, (N, D).
        m2: M^2 of the raw commands under the selected component, (N,).
        fired: Where the filter retracted, bool (N,).
        r_safe: The radius it used, float or (N,).

    Returns:
        (ratio (N,), offset (N, D)).
    """
    r = r_safe.to(z_raw.dtype) if isinstance(r_safe, Tensor) else float(r_safe)
    ratio = torch.where(fired, retraction_ratio(m2, r), 1.0)
    return ratio, z_filtered - ratio[:, None] * z_raw


def filtered_command(z: Tensor, ratio: Tensor, offset: Tensor) -> Tensor:
    """The committed command for recomputed raw commands, the rollout's retraction held fixed.

    Gradients reach the encoder through `z` scaled by the ratio; the ratio and the mode it
    retracts toward are constants of the rollout (the filter is locally this affine map).

    Args:
        z: Raw commands recomputed with gradients, (..., D).
        ratio: The rollout's R / M (1 where the filter did not fire), (...,).
        offset: The rollout's (1 - ratio) mu, (..., D).
    """
    return offset + ratio.unsqueeze(-1) * z


def gaussian_entropy(log_std: Tensor) -> Tensor:
    """Entropy of a diagonal Gaussian, summed over the last axis."""
    return (log_std + 0.5 * math.log(2 * math.pi * math.e)).sum(-1)


class BWMActorCritic(nn.Module):
    """The Behavior World Model acting through the deployed `Controller` step."""

    def __init__(
        self, model_cfg: ModelCfg, critic_dim: int, aux: AuxLossCfg, num_envs: int
    ) -> None:
        super().__init__()
        self.model = BehaviorWorldModel(model_cfg)
        self.critic = Critic(critic_dim, model_cfg)
        self.aux_cfg = aux
        self.num_envs = num_envs
        self.controller: Controller | None = None
        self.rollout_r_safe = R_SAFE_TRAINING
        """Radius of the filter the rollout acts through; finite: the update trains the
        controller as deployed (`filtered_command`), the filter's ratio held fixed."""

    def _controller(self) -> Controller:
        if self.controller is None:
            self.controller = Controller(self.model, self.rollout_r_safe, self.num_envs)
        return self.controller

    @property
    def action_log_std(self) -> nn.Parameter:
        """The state-independent action log-std (A,) the rollout samples with."""
        return self.model.heads.action_log_std

    def set_num_envs(self, num_envs: int) -> None:
        """Act for `num_envs` environments from now on (the schedule's phase switch).

        The controller and its KV cache are rebuilt empty: every episode starts fresh there.
        """
        self.num_envs, self.controller = num_envs, None

    def prefix(self):
        """A copy of the KV cache before the segment's first token.

        A copy, because `step` writes the ring buffers in place as the segment is collected.
        """
        return self._controller().cache.detach().clone()

    @torch.no_grad()
    def act(self, obs: dict[str, Tensor], generator: torch.Generator) -> Act:
        """One rollout step: reset finished episodes' history, then the deployed step."""
        ctrl = self._controller()
        ctrl.reset(obs["episode_start"])
        res = ctrl.step(
            obs["window"], obs["state"], a_prev=obs["prev_action"], sample=True, generator=generator
        )
        out = res.out
        log_prob = action_log_prob(res.action, out.action_mean, out.action_log_std)
        extras = None
        if math.isfinite(self.rollout_r_safe):
            ratio, offset = filter_as_affine(
                res.z_raw, res.z_filtered, res.m2, res.fired, ctrl.r_safe
            )
            extras = {"filter_ratio": ratio, "filter_offset": offset}
        return Act(
            res.action,
            log_prob,
            out.action_mean,
            out.action_log_std,
            res.fired,
            extras,
        )

    def evaluate(self, seg: dict[str, Tensor], prefix) -> Evaluation:
        """Recompute a segment of B environments, (B, T, ...), attached to their prefix."""
        z = self.model.encode(seg["window"])
        z_cmd = z
        if "filter_ratio" in seg:
            z_cmd = filtered_command(z, seg["filter_ratio"], seg["filter_offset"])
        out = self.model.forward_sequence(
            seg["state"], seg["prev_action"], z_cmd, seg["episode_start"], prefix
        )
        # No transition is supervised across an episode boundary (paper 3.2, Eq. 2).
        valid = ~seg["done"]
        with torch.no_grad():
            z_next = self.model.encode(seg["next_window"])
        recon, cycle = reference_losses(self.model.encoder, z, seg["window_clean"])
        next_state = (out.next_state - seg["next_state"]).square().sum(-1)
        nll = -gmm_log_prob(z_next, out.logits, out.mu, out.log_sigma)
        aux = {
            "recon": recon,
            "cycle": cycle,
            "next_state": masked_mean(next_state, valid),
            "gmm_nll": masked_mean(nll, valid),
        }
        return Evaluation(
            action_log_prob(seg["action"], out.action_mean, out.action_log_std),
            gaussian_entropy(out.action_log_std),
            self.critic(seg["critic"]),
            out.action_mean,
            out.action_log_std,
            aux,
        )

    def update_normalizers(self, data: dict[str, Tensor], reduce: Reduce | None = None) -> None:
        """Merge the observations of a collected segment into the input statistics."""
        self.model.encoder.normalizer.update(data["window"], reduce)
        self.model.state_normalizer.update(data["state"], reduce)
        self.critic.normalizer.update(data["critic"], reduce)

    def aux_loss(self, aux: dict[str, Tensor]) -> Tensor:
        """The weighted sum of Eq. (2)'s auxiliary terms."""
        w = self.aux_cfg
        return (
            w.recon * aux["recon"]
            + w.cycle * aux["cycle"]
            + w.next_state * aux["next_state"]
            + w.gmm_nll * aux["gmm_nll"]
        )

    def rollout_state(self):
        """What a bit-for-bit resume needs of the controller."""
        return self._controller().state()

    def load_rollout_state(self, state) -> None:
        """Restore `rollout_state`."""
        self._controller().load_state(state)


class MLPActorCritic(MLPTracker):
    """The MLP baseline as the runner trains it: the network plus the rollout/update calls."""

    @property
    def action_log_std(self) -> nn.Parameter:
        """The state-independent action log-std (A,) the rollout samples with."""
        return self.log_std

    def prefix(self) -> None:
        """An MLP has no history."""
        return None

    @torch.no_grad()
    def act(self, obs: dict[str, Tensor], generator: torch.Generator) -> Act:
        """One rollout step."""
        mean = self.action_mean(obs)
        log_std = self.log_std.expand_as(mean)
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        action = mean + log_std.exp() * noise
        return Act(
            action,
            action_log_prob(action, mean, log_std),
            mean,
            log_std,
            torch.zeros_like(action[:, 0], dtype=torch.bool),
        )

    def evaluate(self, seg: dict[str, Tensor], prefix: None) -> Evaluation:
        """Recompute a segment (B, T, ...)."""
        mean = self.action_mean(seg)
        log_std = self.log_std.expand_as(mean)
        return Evaluation(
            action_log_prob(seg["action"], mean, log_std),
            gaussian_entropy(log_std),
            self.critic(seg["critic"]),
            mean,
            log_std,
            {},
        )

    def aux_loss(self, aux: dict[str, Tensor]) -> Tensor:
        """No auxiliary terms."""
        return self.log_std.new_zeros(())

    def rollout_state(self) -> None:
        """Nothing to keep between steps."""
        return None

    def load_rollout_state(self, state: None) -> None:
        """Nothing to restore."""
