"""The retargeting noise model: its parts on hand-made inputs, its clips against real figures."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from tests.conftest import standing_motion

from bwm.synth import make_clip
from bwm.synth.ik import Targets
from bwm.synth.noise import (
    MEASURED,
    NoiseCfg,
    Sole,
    glitch,
    perturb_targets,
    stance_segments,
)
from bwm.synth.plan import foot_shape, sole_capsules
from bwm.synth.stance import boxes_surface, stance_runs, stance_stats, summarize
from bwm.synth.traj import yaw_quat
from bwm.terrain import Box


def test_runs_and_segments_on_hand_made_tracks():
    speed = np.array([0.0, 0, 0, 1, 0, 0, 1, 0, 0, 0, 0])
    assert stance_runs(speed, 0.5, 3) == [(0, 3), (7, 11)]
    pos = np.zeros((8, 3))
    pos[3:5, 0] = [0.1, 0.2]
    pos[5:, 0] = 0.3
    # Frames 0-2 stand still, 3 and 4 move, 5-7 stand again.
    assert stance_segments(pos) == [(0, 3), (5, 8)]


def test_sole_drop_level_equals_the_foot_shape_and_pitch_lowers_the_toe(g1_model):
    sole = Sole(*sole_capsules(g1_model))
    assert sole.drop(np.eye(3)[None])[0] == pytest.approx(foot_shape(g1_model).sole_drop_m)
    # Toe down by 10 degrees: the lowest point is a toe end, at z = sin(10) x - cos(10) z - r.
    rot = Rotation.from_euler("y", np.radians(10)).as_matrix()
    z = sole.ends @ rot[2] - sole.radius
    assert sole.drop(rot[None])[0] == pytest.approx(-z.min())
    toe = sole.ends[np.argmin(z)]
    assert toe[0] == sole.ends[:, 0].max()


def _standing_targets(frames: int = 40) -> Targets:
    feet = np.zeros((2, frames, 3))
    feet[0, :, 1], feet[1, :, 1] = 0.12, -0.12
    feet[:, :, 2] = 0.05
    feet[0, 15:25, 0] = np.linspace(0.0, 0.3, 10)  # The left foot steps once.
    feet[0, 25:, 0] = 0.3
    zero = np.zeros(frames)
    pelvis = np.c_[zero, zero, zero + 0.75]
    return Targets(feet, np.stack([yaw_quat(zero)] * 2), pelvis, yaw_quat(zero), yaw_quat(zero))


def test_a_pure_height_offset_moves_every_stance_by_exactly_that(g1_model):
    cfg = NoiseCfg(
        clip_offset_mean_m=-0.01,
        clip_offset_sd_m=0.0,
        height_sd_m=0.0,
        tilt_sd_deg=0.0,
        edge_prob=0.0,
        shift_sd_m=0.0,
        slide_median_m=0.0,
        marker_sd_m=0.0,
    )
    clean = _standing_targets()
    sole = Sole(*sole_capsules(g1_model))
    noisy, drawn = perturb_targets(clean, sole, 50.0, np.random.default_rng(0), cfg)
    assert drawn["clip_offset_m"] == -0.01
    # Inside each stance (away from the resampling's half-frame shift) only z moved, by 1 cm.
    for foot, (a, b) in ((0, (0, 14)), (0, (27, 39)), (1, (0, 39))):
        d = noisy.foot_pos[foot, a:b] - clean.foot_pos[foot, a:b]
        np.testing.assert_allclose(d, np.tile([0, 0, -0.01], (b - a, 1)), atol=1e-12)
    np.testing.assert_allclose(noisy.foot_quat, clean.foot_quat, atol=1e-12)


def test_tilted_placements_keep_their_lowest_point_at_the_placement_height(g1_model):
    cfg = NoiseCfg(clip_offset_sd_m=0.0, height_sd_m=0.0, marker_sd_m=0.0, edge_prob=1.0)
    clean = _standing_targets()
    sole = Sole(*sole_capsules(g1_model))
    noisy, _ = perturb_targets(clean, sole, 50.0, np.random.default_rng(3), cfg)
    rot = Rotation.from_quat(noisy.foot_quat[1, 5:35][:, [1, 2, 3, 0]]).as_matrix()
    tilt = np.degrees(np.arccos(rot[:, 2, 2]))
    assert tilt.min() > cfg.edge_tilt_deg[0] - 0.5  # Every placement is an edge stance.
    lowest = noisy.foot_pos[1, 5:35, 2] - sole.drop(rot)
    level = clean.foot_pos[1, 0, 2] - sole.drop(np.eye(3)[None])[0]
    np.testing.assert_allclose(lowest, level + cfg.clip_offset_mean_m, atol=1e-9)


def test_boxes_surface_is_the_highest_top_below_a_point():
    up = np.array([1.0, 0, 0, 0])
    low = Box(np.array([0.0, 0, 0.1]), up, np.array([0.5, 0.5, 0.1]))
    high = Box(np.array([0.3, 0, 0.2]), up, np.array([0.1, 0.1, 0.2]))
    surface = boxes_surface((low, high))
    assert surface(np.array([0.0, 0.0]))[0] == pytest.approx(0.2)
    assert surface(np.array([0.3, 0.0]))[0] == pytest.approx(0.4)
    assert surface(np.array([2.0, 0.0]))[0] == 0.0


FIGURE_TOLERANCE = 0.5
"""Generated figures lie within this fraction of the measured ones (few clips in the test)."""


@pytest.fixture(scope="module")
def noisy_summary(g1_model):
    stats = []
    for kind in ("step", "stairs", "platform"):
        for seed in (0, 1):
            clip = make_clip(kind, seed, noisy=True)
            stats.append(stance_stats(g1_model, clip.motion, boxes_surface(clip.terrain.boxes)))
    return summarize(stats)


@pytest.mark.parametrize(
    "figure", ["height_spread_m", "tilt_p50_deg", "tilt_p95_deg", "slide_p50_m", "slide_p95_m"]
)
def test_noisy_clips_stand_as_the_real_retargets_measured(noisy_summary, figure):
    got, want = getattr(noisy_summary, figure), getattr(MEASURED, figure)
    assert abs(got - want) <= FIGURE_TOLERANCE * want, f"{figure}: {got:.4f} vs {want:.4f}"


def test_clean_clips_stand_still_and_level(g1_model):
    clip = make_clip("stairs", 0)
    s = summarize([stance_stats(g1_model, clip.motion, boxes_surface(clip.terrain.boxes))])
    assert s.height_spread_m < 0.002 and s.tilt_p95_deg < 1.0 and s.slide_p95_m < 0.005


@pytest.mark.samples
def test_measured_figures_are_those_of_the_real_sample_clips(samples, g1_model):
    from bwm.synth.stance import sample_figures

    got = sample_figures(samples, g1_model)
    assert got.stances == MEASURED.stances
    for figure in ("height_spread_m", "height_p95_m", "tilt_p50_deg", "tilt_p95_deg"):
        assert getattr(got, figure) == pytest.approx(getattr(MEASURED, figure), rel=0.02)
    assert got.slide_p50_m == pytest.approx(MEASURED.slide_p50_m, rel=0.02)
    assert got.slide_p95_m == pytest.approx(MEASURED.slide_p95_m, rel=0.02)


def test_glitches_jump_single_frames_and_never_down(g1):
    motion = standing_motion(g1, num_frames=400)
    cfg = NoiseCfg(glitch_rate_hz=2.0)
    out, frames = glitch(motion, np.random.default_rng(1), cfg)
    moved = np.flatnonzero(np.any(out.root_pos_w != motion.root_pos_w, axis=1))
    assert moved.tolist() == frames and len(frames) > 3
    assert np.all(out.root_pos_w[frames, 2] >= motion.root_pos_w[frames, 2])
    np.testing.assert_array_equal(out.joint_pos, motion.joint_pos)
