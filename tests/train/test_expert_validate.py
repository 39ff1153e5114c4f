"""The expert's path criterion on hand-made trajectories of a real walk (known verdicts)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from tests.eval.trajectories import clip, data, fallen, still, track

from bwm.state import BodyIndex
from bwm.train.expert_config import ValidationCfg
from bwm.train.expert_validate import path_scores

WALK = "walk_forward_loop_002__A022"


def _scores(g1, g1_model, robot_motion, ref_motion):
    d = data(track(g1, g1_model, robot_motion), track(g1, g1_model, ref_motion))
    err, ok, fell = path_scores(d, ValidationCfg(), BodyIndex.of(g1), 0.02)
    return float(err[0]), bool(ok[0]), bool(fell[0])


def test_the_reference_itself_keeps_to_the_path(samples, g1, g1_model):
    walk = clip(samples, g1, WALK)
    err, ok, fell = _scores(g1, g1_model, walk, walk)
    assert err == 0.0 and ok and not fell


def test_standing_while_the_reference_walks_away_leaves_the_path(samples, g1, g1_model):
    walk = clip(samples, g1, WALK)
    err, ok, fell = _scores(g1, g1_model, still(g1, walk, walk.num_frames), walk)
    # The walk covers 5.8 m: the mean root error of a robot left at its start is metres.
    assert err > 1.0 and not ok and not fell


def test_lying_down_is_a_fall_and_off_the_path(samples, g1, g1_model):
    walk = clip(samples, g1, WALK)
    _, ok, fell = _scores(g1, g1_model, fallen(g1, walk, walk.num_frames), walk)
    assert fell and not ok


def test_a_shorter_drift_than_the_limit_passes(samples, g1, g1_model):
    walk = clip(samples, g1, WALK)
    shifted = replace(walk, root_pos_w=walk.root_pos_w + np.array([0.3, 0.0, 0.0]))
    err, ok, _ = _scores(g1, g1_model, shifted, walk)
    # A constant offset never changes the displacement over 2 s: on the path, 0.3 m off it.
    assert abs(err - 0.3) < 1e-4 and ok
