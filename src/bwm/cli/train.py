"""`bwm train`: sequence-level PPO on a corpus (CPU, one GPU, or many under torchrun)."""

from __future__ import annotations

from typing import Annotated

import tyro

from bwm.train.config import TrainCfg
from bwm.train.run import run_training


def train(cfg: Annotated[TrainCfg, tyro.conf.arg(name="")]) -> int:
    """Train the Behavior World Model (or `--policy mlp`, the baseline) and save checkpoints.

    Under `torchrun --nproc-per-node N -m bwm train ...` each rank steps its own environments
    and gradients are averaged (gloo on the CPU, NCCL on GPUs).
    """
    runner, path = run_training(cfg)
    last = runner.history[-1] if runner.history else {}
    print(
        f"iterations {runner.iteration}, mean reward {last.get('reward/total', float('nan')):.4f}"
    )
    print(f"checkpoint: {path}")
    return 0
