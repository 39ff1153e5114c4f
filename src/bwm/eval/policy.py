"""The policies evaluation runs: trained checkpoints, `hold`, and external peers.

Every policy acts through one small protocol, `EvalActor`: `act(obs, robot, ref)` returns the
action in bwm's action space (PD target = default + action_scale * action) with the filter's
firing flag and M^2 (zeros for policies without a filter). The BWM runs through the deployed
`Controller` with its filter at R_safe (paper 4.1: the filter is part of the controller,
R_safe = 3 unless told otherwise; `inf` switches it off); the MLP baseline acts with its mean;
`hold` (PD on the default pose, the do-nothing row every table should have) and external
trackers come from `bwm.eval.peers` and act through `PeerActor`. Checkpoints are read by
`bwm.checkpoint.load_network`, which needs no part of the training stack.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import torch
from torch import Tensor

from bwm.checkpoint import load_network
from bwm.controller import Controller
from bwm.filter import R_SAFE, FilterCfg
from bwm.model import BehaviorWorldModel
from bwm.model.mlp import MLPTracker

HOLD = "hold"
"""Name of the built-in do-nothing policy (a peer of `bwm.eval.peers`)."""


class EvalActor(Protocol):
    """A batch of deterministic policies as evaluation drives them."""

    name: str
    """Row label in Table 3 and the per-clip JSON."""

    def reset(self, mask: Tensor) -> None:
        """Temporal reset of the environments in `mask` (B,) bool."""

    def act(self, obs: Any, robot: Any, ref: Any) -> tuple[Tensor, Tensor, Tensor]:
        """(action (B, 29), filter fired (B,) bool, M^2 (B,)) for the current step."""


def _no_filter(n: int) -> tuple[Tensor, Tensor]:
    return torch.zeros(n, dtype=torch.bool), torch.zeros(n)


@dataclass
class PeerActor:
    """A peer tracker (`bwm.eval.peers.PeerPolicy`) as an `EvalActor`."""

    peer: Any
    """Has `name`, `reset(mask)` and `act(obs, robot, ref) -> (B, 29)`."""

    @property
    def name(self) -> str:
        """The peer's name."""
        return self.peer.name

    def reset(self, mask: Tensor) -> None:
        """Restart the peer's own clock in `mask`."""
        self.peer.reset(mask)

    @torch.no_grad()
    def act(self, obs, robot, ref) -> tuple[Tensor, Tensor, Tensor]:
        """The peer's action; it has no filter."""
        action = self.peer.act(obs, robot, ref)
        return (action, *_no_filter(action.shape[0]))


@dataclass
class EvalPolicy:
    """One trained checkpoint, acting for a batch of environments."""

    name: str
    """Label in reports (file stem, plus the radius for the BWM)."""
    kind: str
    """"bwm" or "mlp"."""
    module: BehaviorWorldModel | MLPTracker
    """The trained network (`bwm.checkpoint.load_network`)."""
    controller: Controller | None
    """The deployed step (BWM only)."""

    def reset(self, mask: Tensor) -> None:
        """Temporal reset of the environments in `mask` (B,)."""
        if self.controller is not None:
            self.controller.reset(mask)

    @torch.no_grad()
    def act(self, obs, robot=None, ref=None) -> tuple[Tensor, Tensor, Tensor]:
        """(action (B, 29), filter fired (B,), M^2 (B,)) for the observation."""
        if self.controller is None:
            assert isinstance(self.module, MLPTracker)
            d = {"window": obs.window, "state": obs.state, "prev_action": obs.prev_action}
            mean = self.module.action_mean(d)
            return (mean, *_no_filter(mean.shape[0]))
        self.controller.reset(obs.episode_start)
        res = self.controller.step(obs.window, obs.state, a_prev=obs.prev_action)
        return res.action, res.fired, res.m2


def load_eval_policy(path: str | Path, num_envs: int, r_safe: float = R_SAFE) -> EvalPolicy:
    """The policy in checkpoint `path` for `num_envs` environments."""
    _, module = load_network(path)
    stem = Path(path).stem if Path(path).stem != "latest" else Path(path).parent.name
    if isinstance(module, MLPTracker):
        return EvalPolicy(f"{stem} (MLP)", "mlp", module, None)
    label = "off" if math.isinf(r_safe) else f"{r_safe:g}"
    ctrl = Controller(module, FilterCfg(r_safe=r_safe), num_envs)
    return EvalPolicy(f"{stem} (BWM, R_safe {label})", "bwm", module, ctrl)
