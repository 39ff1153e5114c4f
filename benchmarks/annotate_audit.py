"""Audit table of terrain annotation on procedural clips, clean and noisy, per kind.

Generates (or loads from the cache) `--seeds` clips per kind and noise level, annotates each
with its kind's contact links and prints, per kind: clips correct, supports found, missed,
spurious boxes, height and angle errors of the found supports, the worst box-robot clearance,
the most boxes in a clip and the clips over the box budget. Clip generation (IK) dominates a
cold run; cached clips annotate in about a second each.
Usage: python benchmarks/annotate_audit.py [--seeds 50] [--kinds step,seat] [--truth noisy]
"""

from __future__ import annotations

import argparse
import json
import time

from bwm.robots import get_robot
from bwm.robots.model import RobotModel
from bwm.synth import KINDS
from bwm.synth.audit import audit_clip, audit_table


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=50, help="clips per kind (seeds 0..N-1)")
    parser.add_argument("--kinds", default=",".join(KINDS), help="comma-separated kinds")
    parser.add_argument("--truth", choices=("clean", "noisy", "both"), default="both")
    parser.add_argument("--failures", action="store_true", help="print each incorrect clip")
    args = parser.parse_args()
    rm = RobotModel.build(get_robot("g1"))
    levels = {"clean": (False,), "noisy": (True,), "both": (False, True)}[args.truth]
    rows, t0 = [], time.perf_counter()
    for noisy in levels:
        for kind in args.kinds.split(","):
            for seed in range(args.seeds):
                row = audit_clip(rm, kind, seed, noisy)
                rows.append(row)
                if args.failures and not row.correct:
                    print(json.dumps(row.__dict__, default=str), flush=True)
            # The table so far after every kind: a cold run takes long on a small machine.
            print(audit_table(rows), f"\n{time.perf_counter() - t0:.0f} s\n", flush=True)
    print(f"{len(rows)} clips in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
