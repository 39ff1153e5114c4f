"""Clip-seconds evaluated per wall second, on 1 and 2 workers (full-length MuJoCo rollouts).

Both physics profiles are timed: the training one (position actuators at 200 Hz) and the
evaluation one (explicit PD torques at 1 kHz, elliptic cones, 50 solver iterations).
Trains nothing: a freshly initialised checkpoint of each policy is enough to time the rollouts
(an untrained policy falls, but every clip is still played to its end). Usage:

    .venv/bin/python benchmarks/eval_throughput.py [--clips 8] [--model cpu-small]
"""

from __future__ import annotations

from bwm.openmp import limit_openmp_spin

limit_openmp_spin()  # before torch loads libgomp, as `bwm` does

import argparse
import dataclasses
import time
from pathlib import Path

from bwm.cli.eval_setup import env_factory, physics, policy_factory
from bwm.eval.config import EvalCfg
from bwm.eval.rollout import evaluate
from bwm.model.config import MODEL_PRESETS
from bwm.motion.corpus import Corpus
from bwm.motion.samples import fetch_samples
from bwm.train.config import TrainCfg
from bwm.train.run import build_runner


def flat_clips(count: int) -> Corpus:
    samples = fetch_samples()
    clips = [
        dataclasses.replace(c, motion=str(samples.path(c.motion)))
        for c in samples.clips
        if c.label == "flat" and c.duration_s < 15
    ][:count]
    return Corpus(root=samples.root, robot=samples.robot, clips=tuple(clips))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--clips", type=int, default=8)
    p.add_argument("--model", default="cpu-small", choices=sorted(MODEL_PRESETS))
    p.add_argument("--policies", default="bwm,mlp")
    args = p.parse_args()
    corpus = flat_clips(args.clips)
    seconds = corpus.duration_s
    print(f"{len(corpus.clips)} clips, {seconds:.1f} s of motion")
    for policy in args.policies.split(","):
        out = Path("runs/eval_throughput") / policy
        cfg = TrainCfg(
            policy=policy,
            num_envs=4,
            iterations=0,
            out_dir=out,
            progress=False,
            model=MODEL_PRESETS[args.model](),
        )
        runner = build_runner(cfg, corpus=corpus)
        make_policy = policy_factory(str(runner.save(out / "init.pt")), 3.0)
        for profile in ("training", "eval"):
            make_env = env_factory(physics(profile), 0)
            for workers in (1, 2):
                t = time.perf_counter()
                cfg = EvalCfg(workers=workers, batch_envs=4)
                rows = evaluate(make_env, make_policy, corpus, "standard", cfg)
                wall = time.perf_counter() - t
                print(
                    f"{policy:4} {profile:8} {workers} worker(s): {len(rows)} clips in "
                    f"{wall:6.1f} s -> {seconds / wall:5.2f} clip-seconds per wall second"
                )


if __name__ == "__main__":
    main()
