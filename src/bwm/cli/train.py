"""`bwm train`: sequence-level PPO on a corpus (CPU, one GPU, or many under torchrun)."""

from __future__ import annotations

from bwm.errors import BwmInputError

DESCRIPTION = """Train the Behavior World Model (or `--policy mlp`, the baseline) and save
checkpoints. Every field of the run configuration is a flag (`--env.fallen.fraction 0.2`,
`--model.d-model 128`, `--schedule.enabled`). `--preset NAME` chooses the
defaults: {presets}. Under `torchrun --nproc-per-node N -m bwm train ...` each rank steps its
own environments and gradients are averaged (gloo on the CPU, NCCL on GPUs)."""


def split_preset(args: list[str]) -> tuple[str, list[str]]:
    """`--preset NAME` (or `--preset=NAME`) anywhere in `args`, and the other arguments."""
    from bwm.train.config import PRESETS

    name, rest, i = "default", [], 0
    while i < len(args):
        if args[i] == "--preset" and i + 1 < len(args):
            name, i = args[i + 1], i + 2
            continue
        if args[i].startswith("--preset="):
            name = args[i].split("=", 1)[1]
        else:
            rest.append(args[i])
        i += 1
    if name not in PRESETS:
        raise BwmInputError(
            "--preset", f"unknown preset {name!r}", f"use one of {', '.join(PRESETS)}"
        )
    return name, rest


def parse(args: list[str], prog: str = "bwm train"):
    """The `TrainCfg` the arguments describe (the preset's defaults, then the flags)."""
    import tyro

    from bwm.train.config import PRESETS, TrainCfg

    name, rest = split_preset(args)
    return tyro.cli(
        TrainCfg,
        args=rest,
        default=PRESETS[name](),
        prog=prog,
        description=DESCRIPTION.format(presets=", ".join(PRESETS)),
    )


def train(args: list[str], prog: str = "bwm train") -> int:
    """Parse the run configuration, train, and print where the checkpoint is."""
    from bwm.train.run import run_training

    runner, path = run_training(parse(args, prog))
    last = runner.history[-1] if runner.history else {}
    print(
        f"iterations {runner.iteration}, mean reward {last.get('reward/total', float('nan')):.4f}"
    )
    print(f"checkpoint: {path}")
    return 0


train.parses_own_args = True  # ty: ignore[missing-attribute]
