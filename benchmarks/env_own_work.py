"""The environment's own work per control step, apart from the physics: the figure to compare
two versions of the env code by (the physics is the same in both).

    .venv/bin/python benchmarks/env_own_work.py [--num-envs 64] [--steps 50] [--repeats 5]

Runs the training `EnvCfg` (randomization, pushes, masks, fallen starts, auto-reset) on the
sample corpus with seeded actions 0.3 * N(0, 1), which end episodes often (resets most steps).
Prints medians over the repeats of: the main thread's CPU time per step (the simulator's
workers step physics on other threads, so this is the env's own tensor work, and on a shared
machine it does not count time the thread waited for a core), the wall time per step outside
`sim.step`, and the wall time inside it. To compare two checkouts, run each in turn several
times with `PYTHONPATH=<checkout>/src` and take the median of the paired ratios.
"""

from __future__ import annotations

from bwm.openmp import limit_openmp_spin

limit_openmp_spin()  # before torch loads libgomp, as `bwm` does

import argparse
import statistics
import time

import torch

from bwm.env.config import EnvCfg
from bwm.env.env import TrackingEnv
from bwm.motion.corpus import load_corpus
from bwm.motion.samples import samples_manifest


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=2, help="simulator worker threads")
    a = p.parse_args()
    torch.set_num_threads(1)  # as the rollout runs the env (TrainCfg.rollout_torch_threads)
    n = a.num_envs
    env = TrackingEnv(EnvCfg(num_threads=a.threads), load_corpus(samples_manifest()), n, seed=0)
    env.reset()
    inner, physics_s = env.sim.step, [0.0]

    def timed_step(targets):
        t0 = time.perf_counter()
        inner(targets)
        physics_s[0] += time.perf_counter() - t0

    env.sim.step = timed_step
    gen = torch.Generator().manual_seed(0)
    actions = [0.3 * torch.randn(n, env.robot.num_joints, generator=gen) for _ in range(a.steps)]
    for action in actions[:10]:  # warm-up: first calls allocate
        env.step(action)
    cpu, own, phys, resets = [], [], [], 0
    for _ in range(a.repeats):
        physics_s[0] = 0.0
        t, c = time.perf_counter(), time.thread_time()
        for action in actions:
            resets += int(env.step(action)[2].sum())
        wall = time.perf_counter() - t
        cpu.append((time.thread_time() - c) / a.steps * 1e3)
        own.append((wall - physics_s[0]) / a.steps * 1e3)
        phys.append(physics_s[0] / a.steps * 1e3)
    med = statistics.median
    print(f"{n} envs, {a.threads} simulator threads, {a.steps} steps x {a.repeats} (medians)")
    print(f"env main-thread CPU: {med(cpu):6.2f} ms/step")
    print(f"env own wall:        {med(own):6.2f} ms/step (outside sim.step)")
    print(f"physics wall:        {med(phys):6.2f} ms/step (sim.step)")
    print(f"episodes ended:      {resets / (a.steps * a.repeats):6.2f} per step")
    env.close()


if __name__ == "__main__":
    main()
