"""`bwm distill`: DAgger from released trackers into the Behavior World Model."""

from __future__ import annotations

from typing import Annotated

import tyro

from bwm.train.distill_config import DistillCfg


def distill(cfg: Annotated[DistillCfg, tyro.conf.arg(name="")]) -> int:
    """Distil teacher policies into a student; checkpoints load wherever `bwm train`'s do.

    The student acts in the tracking environment (randomization and pushes on); every state it
    visits is labelled by the teachers, and beta decides who acts. `bwm eval`, `bwm play`,
    `bwm export` and `bwm train --init-from` take the checkpoints it writes.
    """
    from bwm.train.distill_run import run_distillation

    runner, path = run_distillation(cfg)
    last = runner.history[-1] if runner.history else {}
    print(
        f"iterations {runner.iteration}, samples {runner.samples}, "
        f"action mse {last.get('loss/action_mse', float('nan')):.4f}"
    )
    print(f"checkpoint: {path}")
    return 0
