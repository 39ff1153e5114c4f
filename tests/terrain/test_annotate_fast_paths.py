"""The fast paths of the pipeline give exactly what the plain computations they replace give."""

from __future__ import annotations

import numpy as np
import pytest

from bwm.synth import make_clip
from bwm.terrain.annotate.contacts import _window_count, contact_signals
from bwm.terrain.annotate.geometry import geom_segments, segment_box_cuts, segment_box_distance
from bwm.terrain.annotate.penetration import penetration_keep
from bwm.terrain.annotate.replay import (
    geom_poses,
    hull_depth,
    hull_exposed,
    replay,
    smooth_tracks,
)
from bwm.terrain.annotate.sampling import sample_links, to_world


@pytest.fixture(scope="module")
def stairs(g1_model):
    motion = make_clip("stairs", 0).motion
    samples = sample_links(g1_model, g1_model.robot.contact_links_default, 0.01)
    poses = geom_poses(g1_model, motion)
    return motion, samples, poses, geom_segments(g1_model, *poses)


def test_fused_replay_equals_mapping_every_sample(stairs):
    # The reference is the previous implementation: every quantity mapped to every sample.
    motion, samples, (xpos, xmat), segments = stairs
    tracks = replay(samples, (xpos, xmat), segments, motion.fps, 0.18, 3, 0.01)
    t, g = xpos.shape[:2]
    flat = np.concatenate([xpos.reshape(t, -1), xmat.reshape(t, -1)], axis=1)
    raw, normal = to_world(samples, xpos, xmat, np.float32)
    pos, vel, acc = (
        to_world(
            samples, s[:, : 3 * g].reshape(t, g, 3), s[:, 3 * g :].reshape(t, g, 3, 3), np.float32
        )[0]
        for s in smooth_tracks(flat, motion.fps, 0.18, 3)
    )
    np.testing.assert_array_equal(tracks.pos, pos)
    np.testing.assert_array_equal(tracks.normal, normal)
    signals = contact_signals(vel, acc, normal)
    for got, want in zip((tracks.speed_n, tracks.speed_t, tracks.decel), signals, strict=True):
        np.testing.assert_array_equal(got, want)
    depth = hull_depth(samples, *segments, raw, normal)
    np.testing.assert_array_equal(tracks.exposed, depth < 0.01)


@pytest.mark.parametrize("band", [0.0, 0.004, 0.01, 0.02])
def test_rigid_hull_mask_equals_the_per_frame_depth(stairs, band):
    _, samples, (xpos, xmat), segments = stairs
    raw, normal = to_world(samples, xpos, xmat, np.float32)
    want = hull_depth(samples, *segments, raw, normal) < band
    np.testing.assert_array_equal(hull_exposed(samples, segments, raw, normal, band), want)


def test_window_count_equals_a_direct_count():
    flags = np.random.default_rng(0).random((57, 9)) < 0.4
    for window in (1, 10, 57, 80):
        want = np.stack([flags[max(t - window, 0) : t].sum(axis=0) for t in range(57)])
        np.testing.assert_array_equal(_window_count(flags, window), want)


def test_bounded_segment_box_test_equals_the_golden_search():
    rng = np.random.default_rng(1)
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    center, half = np.array([0.1, -0.2, 0.4]), np.array([0.15, 0.1, 0.005])
    a = center + rng.normal(scale=0.12, size=(4000, 3))
    b = a + rng.normal(scale=0.1, size=(4000, 3))
    radius = rng.uniform(0.01, 0.05, 4000)
    clearance = segment_box_distance(a, b, center, rot, half) - radius
    # A quarter of the segments get radii that put them within 0.1 um of the threshold.
    edge = rng.random(4000) < 0.25
    radius[edge] += clearance[edge] + 0.005 + rng.uniform(-1e-7, 1e-7, edge.sum())
    want = segment_box_distance(a, b, center, rot, half) - radius < -0.005
    got = segment_box_cuts(a, b, radius, center, rot, half, 0.005)
    np.testing.assert_array_equal(got, want)
    assert got.any() and not got.all()
    assert segment_box_cuts(a, b, radius, center, rot, half, 0.005, any_only=True).any()


def test_pruned_penetration_equals_the_unpruned_test(stairs):
    from bwm.terrain.annotate import penetration

    _, _, _, (a, b, r) = stairs
    rng = np.random.default_rng(2)
    points = a[::40, ::3].reshape(-1, 3)
    points = points + rng.normal(scale=0.06, size=points.shape)
    normals = rng.normal(size=points.shape)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    keep = penetration_keep(points, normals, a, b, r, 0.05, 0.003, 0.005)
    plain = penetration._may_cut
    try:
        penetration._may_cut = lambda mid, hc, a_, b_, r_, idx, tg, tol: (idx, tg)
        want = penetration_keep(points, normals, a, b, r, 0.05, 0.003, 0.005)
    finally:
        penetration._may_cut = plain
    np.testing.assert_array_equal(keep, want)
    assert keep.any() and not keep.all()
