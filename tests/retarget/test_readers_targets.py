"""Readers of human captures (tensors only for .pt), skeleton matching and the link triads."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from bwm.errors import BwmInputError
from bwm.retarget.config import default_config
from bwm.retarget.ik import Retargeter, robot_keypoints
from bwm.retarget.readers import OMOMO_JOINT_COLUMNS, read_human
from bwm.retarget.skeleton import ALL_KEYPOINTS, SMPLH_52, skeleton_from_names
from bwm.retarget.targets import ORIENTED_LINKS, frame_from_y_z, triads


def test_omomo_tensor_file_gives_the_smplh_joint_columns(tmp_path, rng):
    rows = rng.normal(size=(5, 400)).astype(np.float32)
    torch.save(torch.from_numpy(rows), tmp_path / "take.pt")
    human = read_human(tmp_path / "take.pt")
    joints = rows[:, OMOMO_JOINT_COLUMNS].reshape(5, 52, 3)
    wrist = SMPLH_52.joint_names.index("R_Wrist")
    np.testing.assert_allclose(
        human.keypoints_w[:, ALL_KEYPOINTS.index("right_wrist")], joints[:, wrist], rtol=1e-6
    )
    assert human.fps == 30.0 and human.height_m is None


class _NotATensor:
    pass


def test_pt_with_python_objects_is_refused_without_running_them(tmp_path):
    torch.save({"x": _NotATensor()}, tmp_path / "evil.pt")
    with pytest.raises(BwmInputError, match="plain tensor"):
        read_human(tmp_path / "evil.pt")


def test_joint_npz_with_names_and_height(tmp_path, rng):
    names = np.array(
        [
            *SMPLH_52.joint_names[:18],
            "L_Index1",
            "L_Pinky1",
            "R_Thorax",
            "R_Shoulder",
            "R_Elbow",
            "R_Wrist",
        ]
    )
    pos = rng.normal(size=(4, len(names), 3))
    np.savez(tmp_path / "c.npz", global_joint_positions=pos, height=1.7, joint_names=names)
    human = read_human(tmp_path / "c.npz")
    assert human.height_m == pytest.approx(1.7)
    np.testing.assert_array_equal(
        human.keypoints_w[:, ALL_KEYPOINTS.index("left_index")], pos[:, 18]
    )
    assert np.isnan(human.keypoints_w[:, ALL_KEYPOINTS.index("right_index")]).all()


def test_joint_npz_without_positions_names_the_field(tmp_path):
    np.savez(tmp_path / "c.npz", height=1.7)
    with pytest.raises(BwmInputError, match="global_joint_positions"):
        read_human(tmp_path / "c.npz")


def test_skeleton_from_bvh_style_names():
    names = (
        "Hips",
        "LeftUpLeg",
        "LeftLeg",
        "LeftFoot",
        "LeftToeBase",
        "RightUpLeg",
        "RightLeg",
        "RightFoot",
        "RightToeBase",
        "Spine",
        "Spine1",
        "Spine2",
        "Neck",
        "Head",
        "LeftArm",
        "LeftForeArm",
        "LeftHand",
        "RightArm",
        "RightForeArm",
        "RightHand",
    )
    skel = skeleton_from_names("x.bvh", names)
    assert skel.keypoint_joints["left_ankle"] == "LeftFoot"
    assert skel.keypoint_joints["left_toe"] == "LeftToeBase"
    assert skel.keypoint_joints["spine"] == "Spine2"
    with pytest.raises(BwmInputError, match="left_wrist"):
        skeleton_from_names("x.bvh", names[:-4])


def test_frame_from_y_z_is_a_rotation(rng):
    rot = frame_from_y_z(rng.normal(size=(50, 3)), rng.normal(size=(50, 3)))
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, 1, 2), np.tile(np.eye(3), (50, 1, 1)), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0)


def test_rigid_triads_give_the_link_orientation_at_any_pose(g1, rng):
    """Pelvis and hand points sit on one link each: calibrated triads are exact."""
    rt = Retargeter(g1, default_config(), human_height_m=1.32, fps=50.0)
    q = rt.q_default.copy()
    q[3:7] = rng.normal(size=4) / 2 + [1, 0, 0, 0]
    q[3:7] /= np.linalg.norm(q[3:7])
    q[rt.rm.joint_qpos_adr] += rng.uniform(-0.3, 0.3, size=g1.num_joints)
    kp = robot_keypoints(rt.rm, q[None])[0]
    data = mujoco.MjData(rt.model)
    data.qpos[:] = q
    mujoco.mj_kinematics(rt.model, data)
    tri = triads(kp)
    for name in ("pelvis", "left_hand", "right_hand"):
        body = rt.model.body(ORIENTED_LINKS[name]).id
        np.testing.assert_allclose(
            tri[name] @ rt.calib[name], data.xmat[body].reshape(3, 3), atol=1e-9
        )
