"""OpenMP settings that must be in place before torch loads its OpenMP runtime.

After a parallel region, libgomp's worker threads spin for GOMP_SPINCOUNT iterations (300,000
by default, several milliseconds) before they sleep. A CPU training rollout alternates the
policy step (torch, two OpenMP threads) with the simulator (MuJoCo C on its own two threads),
and the spinning worker takes a core from the simulator. Measured with
`benchmarks/train_throughput.py` (64 envs, 2 cores, alternating runs): the rollout at 46-48% of
env-only stepping with the default, 56-57% with 100,000; the update no slower (2.9-3.3 s per
iteration either way). 20,000 gave the same rollout but a slower update (3.3-3.6 s): the
update's parallel regions are further apart.
"""

from __future__ import annotations

import os
import sys

GOMP_SPIN_COUNT = 100_000
"""Spin iterations of an idle libgomp worker before it sleeps (about 2 ms here)."""


def limit_openmp_spin() -> bool:
    """Set GOMP_SPINCOUNT unless the user set it; True if it can still take effect.

    libgomp reads its environment once, when torch is first imported, so this must run before
    that; afterwards it only passes the setting on to child processes (torchrun's workers).
    """
    os.environ.setdefault("GOMP_SPINCOUNT", str(GOMP_SPIN_COUNT))
    return "torch" not in sys.modules
