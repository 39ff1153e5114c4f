"""Samples per second of the distillation loop, and where its time goes.

Each DAgger iteration collects T steps of N environments (the student acts, every teacher
labels every state, the simulator steps) and then updates the student. Printed per setting:
samples/s of the whole loop (median over iterations after one warm-up) and the median share
of an iteration spent in the teacher, the student's rollout step, the simulator (the rest of
the collection: physics, rewards, observations) and the update. Usage:

    .venv/bin/python benchmarks/distill.py --corpus runs/splits/train/manifest.json \
        [--num-envs 64] [--iterations 4] [--presets cpu-small paper] [--policies bwm]
"""

from __future__ import annotations

from bwm.openmp import limit_openmp_spin

limit_openmp_spin()  # before torch loads libgomp, as `bwm` does

import argparse
import statistics
import tempfile
from pathlib import Path

import torch

from bwm.train.distill_config import DistillCfg
from bwm.train.distill_run import build_distill_runner


def measure(cfg: DistillCfg, iterations: int) -> dict[str, float]:
    """Median samples/s and time shares over `iterations` after one warm-up iteration."""
    runner = build_distill_runner(cfg)
    runner.iterate()
    rows = [runner.iterate() for _ in range(iterations)]
    runner.env.close()
    out = {}
    total = [r["perf/iteration_s"] for r in rows]
    samples = cfg.num_envs * cfg.steps_per_env
    out["samples_per_s"] = statistics.median(samples / t for t in total)
    parts = {
        "teacher": "perf/teacher_s",
        "student": "perf/student_s",
        "simulator": "perf/sim_s",
        "update": "perf/update_s",
    }
    for name, key in parts.items():
        out[name] = statistics.median(r[key] / t for r, t in zip(rows, total, strict=True))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--corpus", type=Path, default=None)
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps-per-env", type=int, default=24)
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--presets", nargs="+", default=["cpu-small", "paper"])
    parser.add_argument("--policies", nargs="+", default=["bwm"])
    parser.add_argument("--teachers", nargs="+", default=["holosoma-wbt"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(
        f"{args.num_envs} envs x {args.steps_per_env} steps per iteration, "
        f"{args.threads} torch threads, teachers {', '.join(args.teachers)}"
    )
    print("| student | samples/s | teacher | student step | simulator | update |")
    print("| --- | --- | --- | --- | --- | --- |")
    for policy in args.policies:
        for preset in args.presets if policy == "bwm" else ["-"]:
            with tempfile.TemporaryDirectory() as tmp:
                cfg = DistillCfg(
                    teachers=tuple(args.teachers),
                    policy=policy,
                    model_preset=preset if policy == "bwm" else "cpu-small",
                    num_envs=args.num_envs,
                    steps_per_env=args.steps_per_env,
                    corpus=args.corpus,
                    iterations=args.iterations + 1,
                    out_dir=Path(tmp),
                    num_threads=args.threads,
                    progress=False,
                )
                r = measure(cfg, args.iterations)
            label = f"{policy} {preset}" if policy == "bwm" else policy
            shares = " | ".join(
                f"{100 * r[k]:.0f} %" for k in ("teacher", "student", "simulator", "update")
            )
            print(f"| {label} | {r['samples_per_s']:.0f} | {shares} |", flush=True)


if __name__ == "__main__":
    main()
