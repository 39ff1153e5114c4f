"""Load a trained policy for deployment (only the network; no simulator, no optimiser)."""

from __future__ import annotations

from pathlib import Path

from bwm.checkpoint import load_network
from bwm.errors import BwmInputError
from bwm.model import BehaviorWorldModel


def load_bwm(path: str | Path, device: str = "cpu") -> BehaviorWorldModel:
    """The Behavior World Model saved by `bwm train` (the critic is dropped)."""
    cfg, module = load_network(path, device)
    if not isinstance(module, BehaviorWorldModel):
        raise BwmInputError(
            path,
            f"holds a {cfg.policy!r} policy, not the BWM",
            "use a checkpoint trained with `--policy bwm`",
        )
    return module
