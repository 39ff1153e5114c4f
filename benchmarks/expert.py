"""Throughput of the privileged expert's training loop on the CPU, in samples per second.

Builds the run `bwm expert train` would (the expert environment with its speed copies, the
privileged MLP, the teacher when the anchor is on) and times, per iteration: the rollout
(policy step, teacher labels, environment step), the PPO update, and the whole iteration;
prints the medians and the samples/s they give. Usage:

    .venv/bin/python benchmarks/expert.py --corpus TRAIN_MANIFEST [--num-envs 128]
        [--iterations 6] [--no-anchor] [--threads 2]

The first iteration (allocation, the first normalizer update) is left out of the medians.
"""

from __future__ import annotations

from bwm.openmp import limit_openmp_spin

limit_openmp_spin()  # before torch loads libgomp, as `bwm` does

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import torch

from bwm.train.expert_config import AnchorCfg, ExpertCfg, ValidationCfg
from bwm.train.expert_run import build_expert_runner


def main() -> None:
    """Parse the arguments, run the iterations, print the medians."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", type=Path, default=None)
    ap.add_argument("--num-envs", type=int, default=128)
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-anchor", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    base = ExpertCfg()
    cfg = ExpertCfg(
        train=dataclasses.replace(
            base.train,
            num_envs=args.num_envs,
            corpus=args.corpus,
            num_threads=args.threads,
            critic_warmup_iterations=0,
            out_dir=Path("/tmp/bwm_expert_benchmark"),
        ),
        anchor=AnchorCfg(enabled=not args.no_anchor),
        validation=ValidationCfg(),
    )
    runner = build_expert_runner(cfg)
    rows = []
    for _ in range(args.iterations):
        t0 = time.perf_counter()
        stats = runner.iterate()
        total = time.perf_counter() - t0
        rows.append((total - stats["perf/update_s"], stats["perf/update_s"], total))
    rows = rows[1:] if len(rows) > 1 else rows
    samples = args.num_envs * cfg.train.ppo.num_steps_per_env
    rollout, update, total = (statistics.median(r[i] for r in rows) for i in range(3))
    print(
        f"envs {args.num_envs}, threads {args.threads}, anchor {not args.no_anchor}, "
        f"{samples} samples per iteration, medians of {len(rows)} iterations"
    )
    print(f"rollout {rollout:.3f} s ({samples / rollout:.0f} samples/s)")
    print(f"update  {update:.3f} s")
    print(f"loop    {total:.3f} s ({samples / total:.0f} samples/s)")


if __name__ == "__main__":
    main()
