"""The quality measures against values known by construction."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from tests.conftest import standing_motion

from bwm.motion.kinematics import forward_kinematics
from bwm.motion.motion import Motion
from bwm.motion.validate import geom_lowest_z
from bwm.retarget.quality import clip_quality, keypoint_distance_m, self_penetration_m


def _gliding(g1, rm, speed_m_s: float, num_frames: int = 50) -> Motion:
    """The zero pose (legs straight) standing on z = 0, sliding along x at a fixed speed."""
    t = np.arange(num_frames) / 50.0

    def clip(height_m: float) -> Motion:
        root = np.stack([speed_m_s * t, 0 * t, 0 * t + height_m], axis=1)
        return Motion(
            name="glide",
            fps=50.0,
            root_pos_w=root,
            root_quat_w=np.tile([1.0, 0, 0, 0], (num_frames, 1)),
            joint_pos=np.zeros((num_frames, g1.num_joints)),
            joint_names=g1.joint_names,
        )

    kin = forward_kinematics(rm, clip(1.0))
    lowest = geom_lowest_z(rm, kin.geom_xpos, kin.geom_xmat).min()
    return clip(1.0 - lowest)


def test_distance_of_a_clip_to_itself_and_to_a_shifted_copy(g1, g1_model):
    a = standing_motion(g1, num_frames=20)
    shifted = dataclasses.replace(a, root_pos_w=a.root_pos_w + np.array([0.3, -0.4, 0.0]))
    assert keypoint_distance_m(g1_model, a, a) == pytest.approx(0.0, abs=1e-12)
    assert keypoint_distance_m(g1_model, a, shifted) == pytest.approx(0.0, abs=1e-9)
    assert keypoint_distance_m(g1_model, a, shifted, align=False) == pytest.approx(0.5)


def test_sliding_is_the_speed_of_feet_in_contact(g1, g1_model):
    q = clip_quality(g1_model, _gliding(g1, g1_model, 0.2))
    assert q.contact_fraction == 1.0
    assert q.foot_sliding_m_s == pytest.approx(0.2, rel=1e-6)
    assert q.floor_penetration_m == pytest.approx(0.0, abs=1e-9)


def test_zero_pose_has_no_self_penetration_but_crossed_legs_do(g1, g1_model):
    qpos = g1_model.qpos(
        np.array([[0, 0, 0.8]]), np.array([[1.0, 0, 0, 0]]), np.zeros((1, g1.num_joints))
    )
    assert self_penetration_m(g1_model, qpos) == 0.0
    crossed = np.zeros((1, g1.num_joints))
    crossed[0, g1.joint_names.index("left_hip_roll_joint")] = -0.5  # left leg swung inwards
    qpos = g1_model.qpos(np.array([[0, 0, 0.8]]), np.array([[1.0, 0, 0, 0]]), crossed)
    assert self_penetration_m(g1_model, qpos) > 0.01
