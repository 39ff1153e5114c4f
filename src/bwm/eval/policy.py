"""Deterministic policies for evaluation, loaded from any `bwm train` checkpoint.

The BWM runs through the deployed `Controller` with its filter at R_safe (paper 4.1: the filter
is part of the controller, R_safe = 3 unless told otherwise; `inf` switches it off); the MLP
baseline acts with its mean.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor

from bwm.checkpoint import load_network
from bwm.controller import Controller
from bwm.filter import R_SAFE, FilterCfg
from bwm.model import BehaviorWorldModel
from bwm.model.mlp import MLPTracker


@dataclass
class EvalPolicy:
    """One checkpoint, acting for a batch of environments."""

    name: str
    """Label in reports (file stem, plus the radius for the BWM)."""
    kind: str
    """"bwm" or "mlp"."""
    module: BehaviorWorldModel | MLPTracker
    """The trained actor-critic."""
    controller: Controller | None
    """The deployed step (BWM only)."""

    def reset(self, mask: Tensor) -> None:
        """Temporal reset of the environments in `mask` (B,)."""
        if self.controller is not None:
            self.controller.reset(mask)

    @torch.no_grad()
    def act(self, obs) -> tuple[Tensor, Tensor, Tensor]:
        """(action (B, 29), filter fired (B,), M^2 (B,)) for the observation."""
        if self.controller is None:
            assert isinstance(self.module, MLPTracker)
            d = {"window": obs.window, "state": obs.state, "prev_action": obs.prev_action}
            mean = self.module.action_mean(d)
            zeros = torch.zeros(mean.shape[0])
            return mean, zeros.bool(), zeros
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
