"""CPU seconds and wall seconds of one whole training iteration (`Runner.iterate`).

Process CPU time (every thread: the simulator's, torch's) is the figure to compare code by on
a machine that other jobs share: wall time moves with their load, the work a step does much
less. The script uses only `TrainCfg` and `build_runner`, so the same file times an older
checkout too (old and new in turn, each a fresh process):

    for src in /path/to/old/src src; do
        PYTHONPATH=$src .venv/bin/python benchmarks/iteration_cpu.py --iterations 5
    done
"""

from __future__ import annotations

from bwm.openmp import limit_openmp_spin

limit_openmp_spin()  # before torch loads libgomp, as `bwm` does

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch

import bwm
from bwm.train.config import TrainCfg
from bwm.train.run import build_runner


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--policy", default="mlp")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as out:
        cfg = TrainCfg(
            policy=args.policy,
            num_envs=args.num_envs,
            iterations=10**6,
            out_dir=Path(out),
            save_interval=10**6,
            progress=False,
            num_threads=args.threads,
        )
        runner = build_runner(cfg)
        runner.iterate()  # warm-up
        cpu, wall = [], []
        for _ in range(args.iterations):
            w0, c0 = time.perf_counter(), time.process_time()
            runner.iterate()
            cpu.append(time.process_time() - c0)
            wall.append(time.perf_counter() - w0)
    print(
        f"{Path(bwm.__file__).parent}: policy {args.policy}, {args.num_envs} envs, "
        f"median of {args.iterations} iterations: CPU {statistics.median(cpu):.3f} s, "
        f"wall {statistics.median(wall):.3f} s per iteration"
    )


if __name__ == "__main__":
    main()
