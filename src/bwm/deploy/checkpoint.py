"""Load a trained policy for deployment (only the network; no simulator, no optimiser)."""

from __future__ import annotations

from pathlib import Path

from bwm.checkpoint import load_checkpoint
from bwm.errors import BwmInputError
from bwm.model import BehaviorWorldModel


def load_bwm(path: str | Path, device: str = "cpu") -> BehaviorWorldModel:
    """The Behavior World Model saved by `bwm train` (the critic is dropped)."""
    ck = load_checkpoint(path, device)
    cfg = ck["train_cfg"]
    if cfg.policy != "bwm":
        raise BwmInputError(
            path,
            f"holds a {cfg.policy!r} policy, not the BWM",
            "use a checkpoint trained with `--policy bwm`",
        )
    model = BehaviorWorldModel(cfg.model).to(device)
    prefix = "model."
    model.load_state_dict(
        {k[len(prefix) :]: v for k, v in ck["policy"].items() if k.startswith(prefix)}
    )
    return model.eval()
