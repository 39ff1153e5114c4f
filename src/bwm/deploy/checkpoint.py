"""Load a trained policy for deployment (only the network; no simulator, no optimiser)."""

from __future__ import annotations

from pathlib import Path

from bwm.checkpoint import load_policy
from bwm.errors import BwmInputError
from bwm.model import BehaviorWorldModel


def load_bwm(path: str | Path, device: str = "cpu") -> BehaviorWorldModel:
    """The Behavior World Model saved by `bwm train` (or `pretrained`; the critic is dropped)."""
    trained = load_policy(path, device)
    if trained.cfg.policy != "bwm":
        raise BwmInputError(
            trained.path,
            f"holds a {trained.cfg.policy!r} policy, not the BWM",
            "use a checkpoint trained with `--policy bwm`",
        )
    return trained.module.model.eval()
