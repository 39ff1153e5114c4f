"""Compare distillation runs at matched samples from the histories their checkpoints carry.

Each checkpoint named is one arm (e.g. the BWM, the MLP baseline, the BWM with the world-model
terms off, all stopped at the same iteration of the same schedule). Printed per arm: the
samples seen, and the means over its last `--window` iterations of the imitation loss on every
state, the student's error on the states it reached by itself (DAgger's on-policy error), the
teacher's share of executed actions, the tracking reward per step, the length of finished
episodes (training physics, randomization and pushes on) and the Eq. (2) terms. Usage:

    .venv/bin/python benchmarks/distill_ablation.py NAME=CKPT [NAME=CKPT ...] [--window 10]
"""

from __future__ import annotations

import argparse
import math

from bwm.checkpoint import load_checkpoint

COLUMNS = {
    "action MSE": "loss/action_mse",
    "on-policy MSE": "distill/on_policy_mse",
    "teacher share": "distill/teacher_share",
    "tracking reward/step": "reward/tracking",
    "episode length (steps)": "episode/length",
    "next-state": "loss/next_state",
    "GMM NLL": "loss/gmm_nll",
    "recon": "loss/recon",
}


def _mean(values: list[float]) -> float:
    finite = [v for v in values if not math.isnan(v)]
    return sum(finite) / len(finite) if finite else float("nan")


def arm_row(path: str, window: int) -> dict[str, float]:
    """The means of `COLUMNS` over the last `window` iterations of the run in `path`."""
    ck = load_checkpoint(path)
    last = ck["history"][-window:]
    row = {"samples": float(ck.get("samples", 0)), "iterations": float(ck["iteration"])}
    for label, key in COLUMNS.items():
        row[label] = _mean([h[key] for h in last if key in h])
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("arms", nargs="+", help="NAME=CHECKPOINT")
    parser.add_argument("--window", type=int, default=10)
    args = parser.parse_args()
    header = ["arm", "iterations", "samples", *COLUMNS]
    print("| " + " | ".join(header) + " |")
    print("|" + " --- |" * len(header))
    for arm in args.arms:
        name, _, path = arm.partition("=")
        row = arm_row(path, args.window)
        cells = [f"{row['iterations']:.0f}", f"{row['samples']:.0f}"]
        cells += [f"{row[c]:.3f}" for c in COLUMNS]
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
