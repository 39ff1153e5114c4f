"""Hands and knees: a limb touches only after coming in, and a slow swing is no contact."""

from __future__ import annotations

import numpy as np

from bwm.terrain.annotate.config import AnnotateCfg
from bwm.terrain.annotate.contacts import approached, run_state_machine

FPS = 50.0
DOWN = np.array([0.0, 0.0, -1.0])
"""Outward normal of the bottom of a link (its support lies below)."""


def test_approach_is_motion_into_the_outward_normal_within_the_window():
    # Down at 0.3 m/s over frames 10-19, still after; up at 0.3 m/s from frame 40.
    v = np.zeros(60)
    v[10:20], v[40:] = -0.3, 0.3
    z = 1.0 + np.concatenate([[0.0], np.cumsum(v[:-1]) / FPS])
    pos = np.zeros((60, 1, 3))
    pos[:, 0, 2] = z
    normal = np.tile(DOWN, (60, 1, 1))
    came_in = approached(pos, normal, FPS, 0.1, window=10)[:, 0]
    # Central differences see the descent at frames 10-20; a frame counts it over the 10
    # frames before it, so frames 11-30 have approached, and the rise never does.
    expected = np.zeros(60, bool)
    expected[11:31] = True
    np.testing.assert_array_equal(came_in, expected)


def test_drift_per_sample_ends_contacts_at_their_own_distance():
    # Two samples creep along x at 2 cm per 10 frames from frame 0, both allowed to start.
    t = np.arange(40)
    pos = np.zeros((40, 2, 3))
    pos[:, :, 0] = 0.002 * t[:, None]
    can_start = np.zeros((40, 2), bool)
    can_start[0] = True
    sliding = np.zeros((40, 2), bool)
    sample, start, end = run_state_machine(pos, can_start, sliding, np.array([0.05, 0.015]))
    ends = dict(zip(sample.tolist(), end.tolist(), strict=True))
    # Distance 0.002 t passes 1.5 cm after frame 7 and 5 cm after frame 25.
    assert ends == {1: 8, 0: 26} and start.tolist() == [0, 0]


def test_limb_defaults_cover_hands_and_knees_not_feet_or_seats():
    cfg = AnnotateCfg()
    assert {"left_wrist_yaw_link", "right_knee_link"} <= set(cfg.limb_links)
    assert not set(cfg.limb_links) & {"left_ankle_roll_link", *cfg.seat_links}
    assert cfg.limb_vertical_band_m < cfg.vertical_band_m and cfg.limb_drift_m < cfg.drift_m
