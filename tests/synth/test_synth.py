"""Procedural clips: kinematically consistent, feet still in stance and never inside supports."""

from __future__ import annotations

import numpy as np
import pytest

from bwm.motion.kinematics import forward_kinematics
from bwm.synth import KINDS, make_clip
from bwm.synth.clip import generate
from bwm.terrain.annotate.geometry import geom_segments, robot_box_clearance


@pytest.fixture(scope="module", params=KINDS)
def clip(request):
    return make_clip(request.param, 0)


def test_same_seed_same_clip():
    a, b = make_clip("flat", 3, use_cache=False), make_clip("flat", 3)
    np.testing.assert_array_equal(a.motion.joint_pos, b.motion.joint_pos)
    with pytest.raises(ValueError, match="unknown clip kind"):
        generate("ladder", 0)


def test_labels_and_supports_match_the_kind(clip):
    expected = {
        "step": "platform",
        "seat": "seat",
        "stairs": "stairs",
        "flat": "flat",
        "platform": "platform",
        "tallbox": "platform",
    }
    assert clip.label == expected[clip.kind]
    assert (len(clip.terrain.boxes) == 0) == (clip.kind == "flat")
    if clip.kind == "stairs":
        tops = [b.top_center[2] for b in clip.terrain.boxes]
        assert 3 <= len(tops) <= 6 and np.all(np.diff(tops) > 0.099)


def test_joints_within_limits(g1_model, clip):
    lo, hi = g1_model.joint_range_rad.T
    assert np.all(clip.motion.joint_pos >= lo - 1e-6) and np.all(clip.motion.joint_pos <= hi + 1e-6)


def _foot_geoms(rm):
    feet = rm.body_ids(rm.robot.foot_bodies)
    return np.isin(rm.model.geom_bodyid[rm.collision_geom_ids], feet)


def test_feet_never_inside_floor_or_boxes(g1_model, clip):
    kin = forward_kinematics(g1_model, clip.motion)
    a, b, r = geom_segments(g1_model, kin.geom_xpos, kin.geom_xmat)
    feet = _foot_geoms(g1_model)
    floor = (np.minimum(a[..., 2], b[..., 2]) - r)[:, feet]
    assert floor.min() > -0.005
    for box in clip.terrain.boxes:
        clear = robot_box_clearance(a, b, r, box.center, box.rotation, box.half_extents)
        assert clear[:, feet].min() > -0.005


def test_feet_still_in_stance(g1_model, clip):
    kin = forward_kinematics(g1_model, clip.motion)
    ids = g1_model.body_ids(g1_model.robot.foot_bodies) - 1
    speed = np.linalg.norm(kin.body_lin_vel_w[:, ids], axis=-1)
    still = clip.stance.T
    assert still.any(axis=0).all()
    assert speed[still].max() < 0.01
