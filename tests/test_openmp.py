"""The OpenMP spin setting: set before torch loads, never over the user's own value."""

from __future__ import annotations

import os
import subprocess
import sys

import torch  # noqa: F401  (loaded, as in any training process)

from bwm.openmp import GOMP_SPIN_COUNT, limit_openmp_spin


def test_sets_the_spin_count_unless_the_user_did(monkeypatch):
    monkeypatch.delenv("GOMP_SPINCOUNT", raising=False)
    assert limit_openmp_spin() is False  # this process imported torch already
    assert int(os.environ["GOMP_SPINCOUNT"]) == GOMP_SPIN_COUNT
    monkeypatch.setenv("GOMP_SPINCOUNT", "5")
    limit_openmp_spin()
    assert os.environ["GOMP_SPINCOUNT"] == "5"


def test_takes_effect_in_a_fresh_process():
    code = "from bwm.openmp import limit_openmp_spin; print(limit_openmp_spin())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"
