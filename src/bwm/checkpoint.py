"""Checkpoints: written atomically, carrying the config, the corpus hash and the code version."""

from __future__ import annotations

import subprocess
from pathlib import Path

import torch

import bwm
from bwm.atomic import atomic_write
from bwm.errors import BwmInputError


def code_version() -> str:
    """Bwm's version plus the git commit when run from a checkout."""
    try:
        root = Path(__file__).resolve().parents[2]
        sha = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=False,
            timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        sha = ""
    return f"{bwm.__version__}+{sha}" if sha else bwm.__version__


def save_checkpoint(path: str | Path, payload: dict) -> Path:
    """torch.save to a temporary name in the same folder, then rename."""
    return atomic_write(path, lambda p: torch.save(payload, p))


def load_checkpoint(
    path: str | Path,
    map_location: str | torch.device = "cpu",
    keys: tuple[str, ...] = ("policy", "train_cfg"),
) -> dict:
    """Read a checkpoint written by `save_checkpoint`; one clear error otherwise.

    `keys` must be in it: a run's checkpoint by default (a rank's part names its own).
    """
    path = Path(path)
    if not path.is_file():
        raise BwmInputError(
            path, "no such checkpoint", "train one with `bwm train` or check the path"
        )
    try:
        payload = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as exc:
        raise BwmInputError(
            path, f"not a readable checkpoint ({exc})", "use a file written by `bwm train`"
        ) from None
    if not isinstance(payload, dict) or any(k not in payload for k in keys):
        raise BwmInputError(path, "not a bwm checkpoint", "use a file written by `bwm train`")
    return payload


def load_network(
    path: str | Path, device: str | torch.device = "cpu"
) -> tuple[object, torch.nn.Module]:
    """The trained network of a `bwm train` checkpoint, ready to act: (train_cfg, module).

    The BWM comes back as its `BehaviorWorldModel` (the critic is dropped), the MLP baseline as
    its `MLPTracker`; neither needs the training stack. Evaluation and deployment both call this.
    """
    from bwm.model import BehaviorWorldModel
    from bwm.model.mlp import MLPTracker
    from bwm.observations import FRAME_DIM

    ck = load_checkpoint(path, device)
    cfg, weights = ck["train_cfg"], ck["policy"]
    m = cfg.model
    if cfg.policy == "mlp":
        critic_dim = weights["critic.net.0.weight"].shape[1]
        module = MLPTracker(FRAME_DIM, m.state_dim, m.action_dim, critic_dim, cfg.mlp_hidden, m)
        module.load_state_dict(weights)
    else:
        module = BehaviorWorldModel(m)
        prefix = "model."
        module.load_state_dict(
            {k[len(prefix) :]: v for k, v in weights.items() if k.startswith(prefix)}
        )
    return cfg, module.to(device).eval()
