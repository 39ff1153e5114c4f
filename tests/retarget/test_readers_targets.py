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


_BVH_JOINTS = (
    ("Hips", None, (0, 0, 0)),
    ("LeftUpLeg", "Hips", (10, -5, 0)),
    ("LeftLeg", "LeftUpLeg", (0, -42, 0)),
    ("LeftFoot", "LeftLeg", (0, -42, 0)),
    ("LeftToeBase", "LeftFoot", (0, -8, 12)),
    ("RightUpLeg", "Hips", (-10, -5, 0)),
    ("RightLeg", "RightUpLeg", (0, -42, 0)),
    ("RightFoot", "RightLeg", (0, -42, 0)),
    ("RightToeBase", "RightFoot", (0, -8, 12)),
    ("Spine", "Hips", (0, 10, 0)),
    ("Spine1", "Spine", (0, 12, 0)),
    ("Neck", "Spine1", (0, 14, 0)),
    ("LeftShoulder", "Spine1", (6, 10, 0)),
    ("LeftArm", "LeftShoulder", (12, 0, 0)),
    ("LeftForeArm", "LeftArm", (0, -28, 0)),
    ("LeftHand", "LeftForeArm", (0, -25, 0)),
    ("RightArm", "Spine1", (-18, 10, 0)),
    ("RightForeArm", "RightArm", (0, -28, 0)),
    ("RightHand", "RightForeArm", (0, -25, 0)),
)
"""A Mixamo-named skeleton in centimetres, y up (offsets from the parent)."""


def _bvh_text(root_x_cm: list[float]) -> str:
    def emit(name: str, parent: str | None, off, depth: int) -> str:
        pad = "  " * depth
        head = "ROOT" if parent is None else "JOINT"
        chans = "6 Xposition Yposition Zposition" if parent is None else "3"
        out = f"{pad}{head} {name}\n{pad}{{\n{pad}  OFFSET {off[0]} {off[1]} {off[2]}\n"
        out += f"{pad}  CHANNELS {chans} Zrotation Xrotation Yrotation\n"
        kids = [j for j in _BVH_JOINTS if j[1] == name]
        for k in kids:
            out += emit(*k, depth + 1)
        if not kids:
            out += f"{pad}  End Site\n{pad}  {{\n{pad}    OFFSET 0 -5 0\n{pad}  }}\n"
        return out + f"{pad}}}\n"

    channels = 6 + 3 * (len(_BVH_JOINTS) - 1)
    rows = [" ".join([f"{x:g}", "100", "0"] + ["0"] * (channels - 3)) for x in root_x_cm]
    head = f"MOTION\nFrames: {len(rows)}\nFrame Time: 0.02\n"
    return "HIERARCHY\n" + emit(*_BVH_JOINTS[0], 0) + head + "\n".join(rows) + "\n"


def test_bvh_joint_positions_in_metres_z_up(tmp_path):
    (tmp_path / "take.bvh").write_text(_bvh_text([0.0, 2.0, 4.0]))
    human = read_human(tmp_path / "take.bvh")
    assert human.fps == pytest.approx(50.0) and human.keypoints_w.shape[0] == 3
    kp = {k: human.keypoints_w[:, i] for i, k in enumerate(ALL_KEYPOINTS)}
    # y up (x left, z forward) -> z up (x forward, y left), centimetres -> metres.
    np.testing.assert_allclose(kp["pelvis"][:, 1], [0.0, 0.02, 0.04], atol=1e-6)
    np.testing.assert_allclose(kp["pelvis"][0], [0.0, 0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(kp["left_toe"][0], [0.12, 0.10, 1.0 - 0.97], atol=1e-6)
    # Mixamo's LeftShoulder is the clavicle: the shoulder keypoint is LeftArm.
    np.testing.assert_allclose(kp["left_shoulder"][0], [0.0, 0.18, 1.0 + 0.32], atol=1e-6)
