"""Content fingerprints: the same arrays hash the same, any change does not, crops are found."""

from __future__ import annotations

import dataclasses

import numpy as np
from tests.conftest import standing_motion

from bwm.motion.augment import mirror
from bwm.motion.fingerprint import (
    QUANTUM,
    STRIDE_FRAMES,
    WINDOW_FRAMES,
    digest,
    quantized,
    window_hashes,
)
from bwm.motion.io import read_motion, write_motion


def test_same_arrays_same_digest_one_changed_joint_differs(g1):
    a = standing_motion(g1, num_frames=80)
    b = dataclasses.replace(a, name="other", source="elsewhere")  # names and paths never enter
    assert digest(a) == digest(b)
    joints = a.joint_pos.copy()
    joints[40, 7] += 3 * QUANTUM
    assert digest(dataclasses.replace(a, joint_pos=joints)) != digest(a)


def test_quantized_rounds_float32_values_to_the_quantum(g1):
    a = standing_motion(g1, num_frames=5)
    q = quantized(a)
    assert q.shape == (5, 7 + g1.num_joints) and q.dtype == np.int64
    expected = np.round(np.float32(a.joint_pos[3, 2]) / QUANTUM)
    assert q[3, 7 + 2] == expected
    # q and -q are one rotation: the digest does not see the sign.
    flipped = dataclasses.replace(a, root_quat_w=-a.root_quat_w)
    assert digest(flipped) == digest(a)


def test_a_file_round_trip_keeps_digest_and_windows(g1, g1_model, tmp_path):
    a = standing_motion(g1, num_frames=90)
    for suffix in (".npz", ".csv", ".pkl"):
        path = tmp_path / f"clip{suffix}"
        write_motion(path, a, g1_model)
        back = read_motion(path, g1.joint_names, fps=None, csv_fps=50.0)
        assert digest(back) == digest(a), suffix
        assert window_hashes(back, STRIDE_FRAMES) == window_hashes(a, STRIDE_FRAMES)


def test_a_crop_shares_a_window_and_the_mirror_is_found_by_its_own_mirror(g1):
    a = standing_motion(g1, num_frames=200)
    train = set(window_hashes(a, STRIDE_FRAMES))
    assert len(train) == len(range(0, 200 - WINDOW_FRAMES + 1, STRIDE_FRAMES))
    for start in (0, 5, 17, 101):  # any crop of window + stride - 1 frames
        crop = a.slice(start, start + WINDOW_FRAMES + STRIDE_FRAMES - 1)
        assert train & set(window_hashes(crop, 1)), start
        assert digest(crop) != digest(a)
    other = standing_motion(g1, num_frames=200, wiggle_rad=0.21)
    assert not train & set(window_hashes(other, 1))
    # Mirrored twice is the clip itself; mirrored once is another clip.
    assert digest(mirror(mirror(a))) == digest(a) != digest(mirror(a))


def test_still_windows_are_left_out(g1):
    a = standing_motion(g1, num_frames=2 * WINDOW_FRAMES, wiggle_rad=0.0, yaw_rate_rad_s=0.0)
    still = dataclasses.replace(a, root_pos_w=np.repeat(a.root_pos_w[:1], a.num_frames, 0))
    assert window_hashes(still, 1) == []
    assert len(window_hashes(a, 1)) == WINDOW_FRAMES + 1  # the root drifts: every window moves
