"""Readers and writers: round trips, the variants real files use, and every bad input."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from tests.conftest import standing_motion

from bwm.errors import BwmInputError
from bwm.motion.io import read_motion, write_csv, write_motion, write_npz
from bwm.motion.resample import resample


def _same(a, b, atol=0.0):
    np.testing.assert_allclose(a.root_pos_w, b.root_pos_w, atol=atol)
    # q and -q are the same rotation; compare up to sign.
    sign = np.sign(np.einsum("ti,ti->t", a.root_quat_w, b.root_quat_w))[:, None]
    np.testing.assert_allclose(a.root_quat_w, sign * b.root_quat_w, atol=max(atol, 1e-15))
    np.testing.assert_allclose(a.joint_pos, b.joint_pos, atol=atol)
    assert a.fps == b.fps and a.joint_names == b.joint_names


@pytest.mark.parametrize("suffix", [".npz", ".csv", ".pkl"])
def test_round_trip(g1, g1_model, tmp_path, suffix):
    motion = standing_motion(g1)
    path = tmp_path / f"clip{suffix}"
    write_motion(path, motion, g1_model)
    back = read_motion(path, g1.joint_names, fps=None, csv_fps=motion.fps)
    _same(motion, back)
    assert not list(tmp_path.glob(".*")), "a temporary file was left behind"


def test_npz_writer_has_beyondmimic_fields(g1, g1_model, tmp_path):
    motion = standing_motion(g1, num_frames=20)
    write_npz(tmp_path / "c.npz", motion, g1_model)
    with np.load(tmp_path / "c.npz") as f:
        assert {
            "fps",
            "joint_pos",
            "joint_vel",
            "body_pos_w",
            "body_quat_w",
            "body_lin_vel_w",
            "body_ang_vel_w",
            "joint_names",
            "body_names",
        } <= set(f.files)
        assert f["joint_pos"].shape == (20, 29) and f["body_pos_w"].shape == (20, 30, 3)
        assert f["body_names"][0] == "pelvis"


def test_qpos_variant_maps_joints_by_name(g1, tmp_path, rng):
    """holosoma / BeyondMimic qpos layout: 7 root values first, joints in the file's order."""
    motion = standing_motion(g1)
    order = rng.permutation(g1.num_joints)
    qpos = np.concatenate([motion.root_pos_w, motion.root_quat_w, motion.joint_pos[:, order]], 1)
    names = np.array(g1.joint_names)[order]
    np.savez(tmp_path / "h.npz", fps=np.array([50]), joint_pos=qpos, joint_names=names)
    _same(motion, read_motion(tmp_path / "h.npz", g1.joint_names, fps=None))


def test_lafan_csv_written_from_a_real_clip(g1, samples, tmp_path):
    """50 Hz -> LAFAN1 CSV at 30 fps -> read -> 50 Hz: frames every 0.1 s coincide exactly."""
    clip = samples.clip("walk_forward_loop_002__A022")
    motion = read_motion(samples.path(clip.motion), g1.joint_names)
    write_csv(tmp_path / "walk.csv", resample(motion, 30.0))
    back = read_motion(tmp_path / "walk.csv", g1.joint_names)  # 30 fps by convention, to 50 Hz
    assert back.fps == 50.0
    n = min(back.num_frames, motion.num_frames)
    _same(motion.slice(0, n).slice(0, n), back.slice(0, n), atol=0.05)
    every = slice(0, n, 5)  # t = 0, 0.1, 0.2 ... are samples of both rates
    np.testing.assert_allclose(back.joint_pos[every], motion.joint_pos[:n][every], atol=1e-12)
    np.testing.assert_allclose(back.root_pos_w[every], motion.root_pos_w[:n][every], atol=1e-12)


def _npz(tmp_path, **arrays):
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    return path


def test_bad_shape(g1, tmp_path):
    path = _npz(tmp_path, fps=np.array([50]), joint_pos=np.zeros((10, 12)))
    with pytest.raises(BwmInputError, match=r"bad\.npz.*joint_pos.*12 columns"):
        read_motion(path, g1.joint_names)


def test_nan(g1, tmp_path):
    motion = standing_motion(g1)
    qpos = np.concatenate([motion.root_pos_w, motion.root_quat_w, motion.joint_pos], 1)
    qpos[7, 12] = np.nan
    path = _npz(tmp_path, fps=np.array([50]), joint_pos=qpos)
    with pytest.raises(BwmInputError, match=r"bad\.npz.*NaN or inf \(first at frame 7\)"):
        read_motion(path, g1.joint_names)


def test_unknown_joint_names(g1, tmp_path):
    names = list(g1.joint_names)
    names[3] = "left_knee_pitch"
    path = _npz(
        tmp_path, fps=np.array([50]), joint_pos=np.zeros((5, 36)), joint_names=np.array(names)
    )
    with pytest.raises(
        BwmInputError,
        match=r"unknown: \['left_knee_pitch'\].*missing: "
        r"\['left_knee_joint'\]",
    ):
        read_motion(path, g1.joint_names)


def test_non_unit_quaternion(g1, tmp_path):
    qpos = np.zeros((5, 36))
    qpos[:, 3] = 1.0
    qpos[2, 3:7] = [0.5, 0.0, 0.0, 0.0]
    path = _npz(tmp_path, fps=np.array([50]), joint_pos=qpos)
    with pytest.raises(BwmInputError, match=r"frame 2 has norm 0\.5.*w,x,y,z vs x,y,z,w"):
        read_motion(path, g1.joint_names)


def test_fps_missing(g1, tmp_path):
    path = _npz(tmp_path, joint_pos=np.zeros((5, 36)))
    with pytest.raises(BwmInputError, match=r"no `fps` field"):
        read_motion(path, g1.joint_names)
    with open(tmp_path / "g.pkl", "wb") as f:
        pickle.dump(
            {
                "root_pos": np.zeros((3, 3)),
                "root_rot": np.tile([0, 0, 0, 1.0], (3, 1)),
                "dof_pos": np.zeros((3, 29)),
            },
            f,
        )
    with pytest.raises(BwmInputError, match=r"g\.pkl.*no `fps` field"):
        read_motion(tmp_path / "g.pkl", g1.joint_names)


def test_csv_garbage_and_wrong_width(g1, tmp_path):
    (tmp_path / "a.csv").write_text("root_x,root_y\n1,2\n")
    with pytest.raises(BwmInputError, match=r"a\.csv.*not a numeric CSV.*no header"):
        read_motion(tmp_path / "a.csv", g1.joint_names)
    (tmp_path / "b.csv").write_text("1,2,3\n4,5,6\n")
    with pytest.raises(BwmInputError, match=r"b\.csv.*3 columns per row"):
        read_motion(tmp_path / "b.csv", g1.joint_names)


def test_missing_file_and_unknown_suffix(g1, tmp_path):
    with pytest.raises(BwmInputError, match="no such file"):
        read_motion(tmp_path / "nope.npz", g1.joint_names)
    (tmp_path / "x.bvh").write_text("HIERARCHY")
    with pytest.raises(BwmInputError, match=r"unknown motion format '\.bvh'"):
        read_motion(tmp_path / "x.bvh", g1.joint_names)


def test_too_short(g1, tmp_path):
    qpos = np.zeros((1, 36))
    qpos[:, 3] = 1
    with pytest.raises(BwmInputError, match="at least 2 frames"):
        read_motion(_npz(tmp_path, fps=np.array([50]), joint_pos=qpos), g1.joint_names)
