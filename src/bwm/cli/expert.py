"""`bwm expert`: the privileged expert trained by PPO in resumable pieces (docs/expert.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import tyro

from bwm.train.expert_config import ExpertCfg


def expert_train(
    cfg: Annotated[ExpertCfg, tyro.conf.arg(name="")],
    resume: Path | None = None,
    iterations: int | None = None,
) -> int:
    """Train the privileged expert (it sees its root velocity and path error) with PPO.

    Args:
        cfg: The run (every field a flag: `--path.path-limit-m`, `--anchor.weight-start`, ...).
        resume: A run directory (or one of its checkpoints) to continue bit for bit from its
            last checkpoint, with the configuration stored there; the other flags are ignored.
        iterations: Total iterations to reach (counting those before a resume).
    """
    from bwm.errors import BwmInputError
    from bwm.train.expert_run import run_expert

    if resume is not None and resume.is_dir():
        resume = resume / "latest.pt"
    if resume is not None and not resume.is_file():
        raise BwmInputError(resume, "no checkpoint to resume", "give a run directory of bwm expert")
    runner = run_expert(cfg, resume, iterations)
    print(f"iterations {runner.iteration}, samples {runner.samples}")
    print(f"checkpoint: {runner.cfg.out_dir / 'latest.pt'}")
    return 0


def expert_split(train_manifest: Path, out: Path) -> int:
    """Carve the expert's validation clips out of a training split (`bwm eval build-splits`).

    Writes OUT/train/manifest.json (trained on) and OUT/validation/manifest.json (the learning
    curve's clips, `bwm.train.expert_split.VALIDATION_CLIPS`).

    Args:
        train_manifest: The split's train/manifest.json.
        out: Folder for the two manifests.
    """
    from bwm.train.expert_split import write_expert_split

    for path in write_expert_split(train_manifest, out):
        print(f"wrote {path}")
    return 0
