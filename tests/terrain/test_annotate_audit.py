"""The audit's verdict on hand-made predictions."""

from __future__ import annotations

import numpy as np
import pytest

from bwm.terrain import Box, Terrain
from bwm.terrain.audit import AuditTolerances, audit

UP = np.array([1.0, 0, 0, 0])


def _tread(x: float, top: float) -> Box:
    return Box(np.array([x, 0, top / 2]), UP, np.array([0.15, 0.4, top / 2]))


def _plate(x: float, top: float, tilt_deg: float = 0.0) -> Box:
    half = np.radians(tilt_deg) / 2
    quat = np.array([np.cos(half), np.sin(half), 0, 0])
    return Box(np.array([x, 0, top - 0.005]), quat, np.array([0.1, 0.1, 0.005]))


TRUTH = Terrain((_tread(0.0, 0.15), _tread(0.3, 0.30)))


def test_exact_reconstruction_is_correct():
    result = audit(Terrain((_plate(0.0, 0.15), _plate(0.3, 0.3))), TRUTH)
    assert result.correct and not result.spurious
    assert all(s.found and s.height_error_m < 1e-9 for s in result.supports)


def test_missed_low_tilted_and_spurious_boxes_fail():
    assert not audit(Terrain((_plate(0.0, 0.15),)), TRUTH).correct  # Second tread missing.
    low = audit(Terrain((_plate(0.0, 0.12), _plate(0.3, 0.3))), TRUTH)
    assert not low.supports[0].found and abs(low.supports[0].height_error_m - 0.03) < 1e-9
    tilted = audit(Terrain((_plate(0.0, 0.15, 8.0), _plate(0.3, 0.3))), TRUTH)
    assert not tilted.correct and tilted.supports[0].orientation_error_deg == pytest.approx(8.0)
    extra = audit(Terrain((_plate(0.0, 0.15), _plate(0.3, 0.3), _plate(1.0, 0.5))), TRUTH)
    assert extra.spurious == (2,) and not extra.correct


def test_tolerances_are_parameters():
    pred = Terrain((_plate(0.0, 0.12), _plate(0.3, 0.3)))
    assert audit(pred, TRUTH, AuditTolerances(height_m=0.04)).correct
    with pytest.raises(ValueError):
        AuditTolerances(height_m=0)


def test_flat_truth_and_no_boxes_is_correct():
    assert audit(Terrain(()), Terrain(())).correct
