"""Real-time rate of the live loop (`bwm play`'s loop) on one CPU thread.

Paper-size BWM with untrained weights (timing does not depend on them), a real sample clip,
MuJoCo at 200 Hz, sleeping to 50 Hz. Prints the p50 / p99 stage timings, deadline overruns after
warm-up and the load average before and after (on a shared machine, read them together).
Asserts nothing about timing.

    .venv/bin/python benchmarks/play_rate.py [--duration-s 20] [--clip NAME]
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import tyro

from bwm.controller import Controller
from bwm.deploy.loop import LiveLoop, LoopCfg
from bwm.deploy.plant import SimPlant
from bwm.deploy.sources import FileSource
from bwm.model import BehaviorWorldModel, ModelCfg
from bwm.motion.samples import fetch_samples
from bwm.robots import get_robot


@dataclass(frozen=True, kw_only=True)
class Args:
    """Benchmark options."""

    duration_s: float = 20.0
    """Loop time to run (the clip is replayed from its start; a clip shorter stops earlier)."""
    clip: str = "walk_forward_loop_002__A022"
    """Sample clip name (`bwm data samples`)."""
    threads: int = 1
    """Torch threads."""


def main(args: Args) -> None:
    torch.set_num_threads(args.threads)
    corpus = fetch_samples()
    entry = next(c for c in corpus.clips if c.name == args.clip)
    robot = get_robot("g1")
    plant = SimPlant(robot)
    source = FileSource.from_file(corpus.path(entry.motion), robot.joint_names)
    m = source.motion
    plant.start_on(m)
    torch.manual_seed(0)
    controller = Controller(BehaviorWorldModel(ModelCfg()).eval(), 3.0)
    loop = LiveLoop(controller, source, plant, LoopCfg(max_duration_s=args.duration_s))
    before = os.getloadavg()
    report = loop.run()
    after = os.getloadavg()
    loop.close()
    plant.close()
    print(f"clip {args.clip} ({m.duration_s:.1f} s), torch threads {args.threads}")
    print(f"load average before {before[0]:.2f} / after {after[0]:.2f} on {os.cpu_count()} cores")
    print(report.text())


if __name__ == "__main__":
    main(tyro.cli(Args))
