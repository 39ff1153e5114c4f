"""A checkpoint of an untrained small BWM for a given run configuration (no training run)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch
from tests.small_model import SMALL

from bwm.checkpoint import save_checkpoint
from bwm.env.config import EnvCfg, ObservationCfg
from bwm.model import BehaviorWorldModel
from bwm.sim.scene import SceneCfg
from bwm.train.config import TrainCfg, interface_sizes


def run_cfg(scene: SceneCfg | None = None, window_frames: int = 10) -> TrainCfg:
    """The small network's run on `scene`, its window `window_frames` frames long."""
    env = EnvCfg(
        scene=scene or SceneCfg(), observations=ObservationCfg(window_frames=window_frames)
    )
    model = dataclasses.replace(SMALL, **interface_sizes(env, 29))
    return TrainCfg(env=env, model=model)


def write_checkpoint(path: Path, cfg: TrainCfg) -> Path:
    """Save weights of cfg's network with cfg stored as `bwm train` stores it (both forms)."""
    torch.manual_seed(0)
    weights = {f"model.{k}": v for k, v in BehaviorWorldModel(cfg.model).state_dict().items()}
    payload = {"policy": weights, "train_cfg": cfg, "train_cfg_dict": dataclasses.asdict(cfg)}
    return save_checkpoint(path, payload)
