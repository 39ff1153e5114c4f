"""Each annotation stage on hand-built inputs with known answers."""

from __future__ import annotations

import numpy as np

from bwm.terrain import Box
from bwm.terrain.annotate.candidates import candidate_mask, voxel_dedup
from bwm.terrain.annotate.clustering import cluster_points
from bwm.terrain.annotate.config import AnnotateCfg
from bwm.terrain.annotate.contacts import detect_contacts
from bwm.terrain.annotate.expansion import expand_box
from bwm.terrain.annotate.fitting import fit_cluster
from bwm.terrain.annotate.geometry import (
    box_sdf,
    segment_box_distance,
    segment_segment_distance,
)
from bwm.terrain.annotate.labels import terrain_label
from bwm.terrain.annotate.penetration import penetration_keep
from bwm.terrain.annotate.replay import smooth_tracks
from bwm.terrain.annotate.sampling import sample_capsule


def test_capsule_samples_lie_on_the_surface_with_outward_normals():
    pos, nrm = sample_capsule(0.02, 0.05, 0.005)
    axis = np.clip(pos[:, 2], -0.05, 0.05)
    radial = pos - np.stack([0 * axis, 0 * axis, axis], 1)
    np.testing.assert_allclose(np.linalg.norm(radial, axis=1), 0.02, atol=1e-9)
    np.testing.assert_allclose(radial / 0.02, nrm, atol=1e-9)


def test_falling_point_starts_contact_at_the_known_frame():
    # A point falls at 1 m/s, brakes at 5 m/s^2 over 0.2 s to rest on a plane at frame 60.
    fps, t = 50.0, np.arange(150) / 50.0
    t_stop = 60 / fps
    v = np.where(t < t_stop - 0.2, -1.0, np.minimum(0.0, -1.0 + 5.0 * (t - (t_stop - 0.2))))
    z = 0.5 + np.concatenate([[0], np.cumsum(v[:-1]) / fps])
    pos = np.zeros((150, 1, 3))
    pos[:, 0, 2] = z
    cfg = AnnotateCfg()
    p, vel, acc = smooth_tracks(pos, fps, cfg.savgol_window_s, cfg.savgol_order)
    normal = np.tile([0, 0, -1.0], (150, 1, 1))
    con = detect_contacts(p, vel, acc, normal, cfg)
    # |v| drops below 0.2 m/s 0.04 s before rest: frame 58 (smoothing shifts it by <= 1).
    assert len(con.start) == 1 and abs(int(con.start[0]) - 58) <= 1
    np.testing.assert_allclose(con.support_normal[0], [0, 0, 1], atol=1e-9)


def test_a_slow_point_without_deceleration_is_no_contact():
    pos = np.zeros((100, 1, 3))
    pos[:, 0, 0] = 0.1 * np.arange(100) / 50.0  # Drifts at 0.1 m/s, never decelerates.
    cfg = AnnotateCfg()
    p, vel, acc = smooth_tracks(pos, 50.0, cfg.savgol_window_s, cfg.savgol_order)
    con = detect_contacts(p, vel, acc, np.tile([0, 0, -1.0], (100, 1, 1)), cfg)
    assert len(con.start) == 0


def test_segment_distances_match_hand_values():
    d = segment_segment_distance(
        np.array([0, 0, 0.0]),
        np.array([1, 0, 0.0]),
        np.array([0.5, -1, 0.3]),
        np.array([0.5, 1, 0.3]),
    )
    assert abs(d - 0.3) < 1e-12
    rot, half = np.eye(3), np.array([0.5, 0.5, 0.005])
    d = segment_box_distance(
        np.array([-1, 0, 0.2]), np.array([0.2, 0, 0.05]), np.zeros(3), rot, half
    )
    assert abs(d - 0.045) < 1e-6
    assert box_sdf(np.zeros(3), np.zeros(3), rot, half) == -0.005


def test_point_inside_a_capsule_is_rejected():
    points = np.array([[0.0, 0, 0.5], [1.0, 0, 0.5]])
    normals = np.tile([0, 0, 1.0], (2, 1))
    # One vertical capsule of radius 5 cm through the first point's column, two frames.
    a = np.array([[[0.0, 0, 0.3]], [[0.0, 0, 0.3]]])
    b = np.array([[[0.0, 0, 0.6]], [[0.0, 0, 0.6]]])
    keep = penetration_keep(points, normals, a, b, np.array([0.05]), 0.05, 0.003, 0.003)
    assert keep.tolist() == [False, True]


def test_two_treads_10cm_apart_form_two_clusters(rng):
    xy = rng.uniform(0, 0.25, size=(400, 2))
    # 0.225 - 0.125 rounds to exactly 0.1 in binary, so the rise is 10 cm, not a hair less.
    lower = np.c_[xy[:200], np.full(200, 0.125)]
    upper = np.c_[xy[200:] + np.array([0.25, 0.0]), np.full(200, 0.225)]
    pts = np.concatenate([lower, upper])
    labels = cluster_points(
        pts,
        np.tile([0, 0, 1.0], (400, 1)),
        radius_m=0.15,
        angle_deg=40,
        offset_m=0.10,
        min_samples=8,
    )
    assert len(set(labels[:200])) == 1 and len(set(labels[200:])) == 1
    assert labels[0] != labels[-1] and -1 not in labels


def test_l_shaped_cluster_splits_and_box_top_sits_at_lowest_point(rng):
    a = np.c_[rng.uniform(0, 0.6, 300), rng.uniform(0, 0.1, 300)]
    b = np.c_[rng.uniform(0, 0.1, 300), rng.uniform(0, 0.6, 300)]
    xy = np.concatenate([a, b])
    pts = np.c_[xy, 0.3 + rng.uniform(0, 0.004, 600)]
    boxes = fit_cluster(pts, np.tile([0, 0, 1.0], (600, 1)), AnnotateCfg())
    assert len(boxes) >= 2
    for box, _ in boxes:
        assert abs(box.top_center[2] - pts[:, 2].min()) < 1e-3 < abs(box.normal[2])


def test_expansion_stops_at_the_robot():
    box = Box(np.array([0, 0, 0.295]), np.array([1.0, 0, 0, 0]), np.array([0.05, 0.05, 0.005]))
    # A vertical capsule of radius 2 cm at x = 0.12 blocks growth toward +x only.
    a = np.array([[[0.12, 0, 0.0]]])
    b = np.array([[[0.12, 0, 0.5]]])
    grown = expand_box(box, a, b, np.array([0.02]), max_m=0.1, iters=10, tolerance_m=0.0)
    hi_x = grown.center[0] + grown.half_extents[0]
    lo_x = grown.center[0] - grown.half_extents[0]
    assert abs(hi_x - 0.10) < 2e-3 and abs(lo_x + 0.15) < 1e-9


def test_anchored_expansion_keeps_the_centre_over_the_fitted_footprint():
    # A toe box 2 cm long (x) with a capsule 1 cm behind it: unanchored, it grows 1 cm back
    # and the whole 10 cm margin forward, its centre 4.5 cm ahead of the fitted one (past an
    # edge the motion never shows, into the air); anchored, the front grows 2 cm (the fitted
    # length) more than the back, and the centre stays on the fitted footprint's front end.
    # Along y nothing stops it either way.
    box = Box(np.array([0, 0, 0.295]), np.array([1.0, 0, 0, 0]), np.array([0.01, 0.03, 0.005]))
    a = np.array([[[-0.04, 0, 0.0]]])
    b = np.array([[[-0.04, 0, 0.5]]])
    kw = {"max_m": 0.1, "iters": 12, "tolerance_m": 0.0}
    free = expand_box(box, a, b, np.array([0.02]), **kw)
    anchored = expand_box(box, a, b, np.array([0.02]), anchored=True, **kw)
    lo, hi = free.center[0] - free.half_extents[0], free.center[0] + free.half_extents[0]
    assert abs(lo + 0.02) < 1e-3 and abs(hi - 0.11) < 1e-9
    lo, hi = (
        anchored.center[0] - anchored.half_extents[0],
        anchored.center[0] + anchored.half_extents[0],
    )
    assert abs(lo + 0.02) < 1e-3 and abs(hi - 0.04) < 1e-3
    assert abs(anchored.center[0] - 0.01) < 1e-3
    np.testing.assert_allclose(anchored.half_extents[1], free.half_extents[1])
    np.testing.assert_allclose(anchored.half_extents[1], 0.13)


def test_the_pipeline_grows_its_boxes_anchored_by_default():
    # The toe print above, fitted and grown by the pipeline with the default config: its
    # centre stays on the print's front end (unanchored, it moved 4.5 cm ahead, the noisy
    # tall box's toe boxes past the front edge of the top).
    from bwm.terrain.annotate.pipeline import _expand
    from bwm.terrain.annotate.surfaces import Merger, Part

    x, y = np.meshgrid(np.linspace(-0.01, 0.01, 5), np.linspace(-0.03, 0.03, 7))
    pts = np.c_[x.ravel(), y.ravel(), np.full(x.size, 0.30)]
    up = np.tile([0, 0, 1.0], (len(pts), 1))
    robot = (np.array([[[-0.04, 0, 0.0]]]), np.array([[[-0.04, 0, 0.5]]]), np.array([0.02]))
    m = Merger(pts, up, np.zeros(len(pts), int), np.ones(len(pts), bool), robot, AnnotateCfg())
    idx = np.arange(len(pts))
    (grown,), _ = _expand([Part(idx, m.surface(idx))], m, np.full(len(pts), "left_ankle_roll_link"))
    assert abs(grown.center[0] - 0.01) < 2e-3
    reach_x = np.abs(grown.rotation[0]) @ grown.half_extents  # along the world x
    assert grown.center[0] + reach_x < 0.05  # unanchored: 0.11


def test_candidates_use_the_support_normal_not_the_outward_one():
    # A sole point's outward normal points down, so its support faces up and is kept; a
    # point on top of the foot has a downward support and is dropped, as is the floor band.
    con_outward = np.array([[0, 0, -1.0], [0, 0, 1.0], [0, 0, -1.0]])
    points = np.array([[0, 0, 0.3], [0, 0, 0.3], [0, 0, 0.05]])
    keep = candidate_mask(points, -con_outward, np.zeros(3), floor_height_m=0.10)
    assert keep.tolist() == [True, False, False]
    dedup = voxel_dedup(np.array([[0.0, 0, 0], [0.0004, 0, 0], [0.002, 0, 0]]), 0.001)
    assert dedup.tolist() == [0, 2]


def _level(x: float, top: float) -> Box:
    return Box(np.array([x, 0, top - 0.005]), np.array([1.0, 0, 0, 0]), np.array([0.1, 0.1, 0.005]))


def test_labels_from_boxes_and_links():
    feet = ("left_ankle_roll_link", "right_ankle_roll_link")
    foot = {"left_ankle_roll_link"}
    seat = ("pelvis", "left_hip_roll_link")
    assert terrain_label([], [], feet, seat) == "flat"
    assert terrain_label([_level(0, 0.3)], [foot], feet, seat) == "platform"
    assert terrain_label([_level(0, 0.15), _level(0.3, 0.3)], [foot, foot], feet, seat) == "stairs"
    assert terrain_label([_level(0, 0.45)], [{"left_hip_roll_link"}], feet, seat) == "seat"
    assert terrain_label([_level(0, 0.45)], [{"left_wrist_yaw_link"}], feet, seat) == "other"
