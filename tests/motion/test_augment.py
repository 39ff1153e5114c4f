"""Mirrored and time-scaled clips: the mirror image is the robot's own reflection, speeds add up."""

from __future__ import annotations

import numpy as np
import pytest
from tests.conftest import standing_motion

from bwm.motion.augment import mirror, mirror_joint_map, time_scaled
from bwm.motion.kinematics import forward_kinematics
from bwm.motion.motion import Motion


def _random_motion(g1, g1_model, rng, num_frames: int = 12) -> Motion:
    base = standing_motion(g1, num_frames=num_frames, fps=50.0, yaw_rate_rad_s=0.7)
    lo, hi = g1_model.joint_range_rad.T
    joints = rng.uniform(lo, hi, size=(num_frames, len(lo)))
    pos = base.root_pos_w + rng.normal(0, 0.2, size=(num_frames, 3))
    quat = rng.normal(size=(num_frames, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return Motion(
        name="r", fps=50.0, root_pos_w=pos, root_quat_w=quat, joint_pos=joints,
        joint_names=g1.joint_names,
    )  # fmt: skip


def test_g1_joint_map_swaps_sides_and_flips_roll_and_yaw_only(g1):
    source, sign = mirror_joint_map(g1.joint_names)
    names = g1.joint_names
    assert names[source[names.index("left_knee_joint")]] == "right_knee_joint"
    assert names[source[names.index("right_wrist_yaw_joint")]] == "left_wrist_yaw_joint"
    assert names[source[names.index("waist_yaw_joint")]] == "waist_yaw_joint"
    flipped = {n for n, s in zip(names, sign, strict=True) if s < 0}
    per_side = ("hip_roll", "hip_yaw", "ankle_roll", "shoulder_roll", "shoulder_yaw")
    per_side += ("wrist_roll", "wrist_yaw")
    expected = {f"{side}_{j}_joint" for side in ("left", "right") for j in per_side}
    assert flipped == expected | {"waist_yaw_joint", "waist_roll_joint"}
    with pytest.raises(ValueError, match="no mirror twin"):
        mirror_joint_map(("left_hip_pitch_joint", "waist_yaw_joint"))


def test_mirrored_bodies_are_the_reflection_of_the_original_bodies(g1, g1_model, rng):
    motion = _random_motion(g1, g1_model, rng)
    fk, fk_m = forward_kinematics(g1_model, motion), forward_kinematics(g1_model, mirror(motion))
    names = fk.body_names

    def twin(n: str) -> str:
        return n.replace("left_", "@").replace("right_", "left_").replace("@", "right_")

    swap = [names.index(twin(n)) for n in names]
    reflected = fk.body_pos_w[:, swap] * np.array([1.0, -1.0, 1.0])
    # The G1's two halves agree to the model file's 4-5 digits (0.01 mm measured).
    np.testing.assert_allclose(fk_m.body_pos_w, reflected, atol=1e-4)


def test_mirror_twice_is_the_identity(g1, g1_model, rng):
    motion = _random_motion(g1, g1_model, rng)
    twice = mirror(mirror(motion))
    np.testing.assert_allclose(twice.joint_pos, motion.joint_pos, atol=0)
    np.testing.assert_allclose(twice.root_pos_w, motion.root_pos_w, atol=0)
    same = np.abs(np.sum(twice.root_quat_w * motion.root_quat_w, axis=1))
    np.testing.assert_allclose(same, 1.0, atol=1e-12)


def test_time_scaling_changes_the_duration_and_keeps_the_path(g1):
    motion = standing_motion(g1, num_frames=101, fps=50.0, yaw_rate_rad_s=0.5)
    fast = time_scaled(motion, 2.0)
    assert fast.fps == 50.0 and fast.num_frames == 51
    np.testing.assert_allclose(fast.joint_pos, motion.joint_pos[::2], atol=1e-12)
    np.testing.assert_allclose(fast.root_pos_w, motion.root_pos_w[::2], atol=1e-12)
    slow = time_scaled(motion, 0.5)
    assert slow.num_frames == 201
    np.testing.assert_allclose(slow.root_pos_w[::2], motion.root_pos_w, atol=1e-12)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="speed"):
            time_scaled(motion, bad)
