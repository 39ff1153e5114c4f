"""Climb captures: the 53-joint layout, the boxes climbed as bwm boxes, scaled as the human."""

from __future__ import annotations

import numpy as np
import pytest

from bwm.errors import BwmInputError
from bwm.retarget.captures import (
    MOCAP_53,
    MOCAP_53_JOINTS,
    box_from_vertices,
    capture_boxes,
    is_climb_capture,
    read_climb_capture,
    scaled_terrain,
)
from bwm.retarget.skeleton import ALL_KEYPOINTS
from bwm.terrain import Terrain


def _corners(center, yaw, half):
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    return np.asarray(center) + (signs * half) @ rot.T


def _obj(path, vertices):
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"v {x:.8f} {y:.8f} {z:.8f}" for x, y, z in vertices] + ["f 1 2 3"]
    path.write_text("\n".join(lines) + "\n")


def test_the_layout_has_53_joints_and_every_keypoint_with_hands():
    assert len(MOCAP_53_JOINTS) == 53 and len(set(MOCAP_53_JOINTS)) == 53
    assert MOCAP_53.has_hands
    assert MOCAP_53.keypoint_joints["left_hip"] == "LeftUpLeg"
    assert MOCAP_53.keypoint_joints["left_ankle"] == "LeftFoot"
    assert MOCAP_53.keypoint_joints["left_toe"] == "LeftToeBase"
    assert MOCAP_53.keypoint_joints["right_wrist"] == "RightHand"


def test_the_pelvis_frame_has_an_up_axis_although_hips_sit_between_the_legs():
    # In this layout Hips is the UpLegs' midpoint; the pelvis frame's up axis runs from that
    # midpoint to the pelvis keypoint, so the pelvis keypoint must lie above it.
    joints = np.zeros((53, 3))
    at = {n: i for i, n in enumerate(MOCAP_53_JOINTS)}
    joints[at["LeftUpLeg"]], joints[at["RightUpLeg"]] = [0, 0.1, 0.9], [0, -0.1, 0.9]
    joints[at["Hips"]], joints[at["Spine"]], joints[at["Spine1"]] = (
        [0, 0, 0.9],
        [0, 0, 0.98],
        [0, 0, 1.2],
    )
    kp = MOCAP_53.keypoints(joints)
    mid = (kp[ALL_KEYPOINTS.index("left_hip")] + kp[ALL_KEYPOINTS.index("right_hip")]) / 2
    np.testing.assert_allclose(kp[ALL_KEYPOINTS.index("pelvis")] - mid, [0, 0, 0.08], atol=1e-12)
    assert kp[ALL_KEYPOINTS.index("spine")][2] == pytest.approx(1.2)


@pytest.mark.parametrize("yaw", [0.0, 0.3, -1.2, np.pi / 2])
def test_a_box_is_recovered_from_its_corners(yaw):
    half = np.array([0.24, 0.8, 0.475])
    box = box_from_vertices(_corners([-0.3, -0.6, 0.475], yaw, half))
    np.testing.assert_allclose(box.center, [-0.3, -0.6, 0.475], atol=1e-9)
    np.testing.assert_allclose(box.top_center[2], 0.95, atol=1e-9)
    np.testing.assert_allclose(np.sort(box.half_extents[:2]), np.sort(half[:2]), atol=1e-9)
    # The box's own x axis lies along its recovered first side, whichever of the two it is.
    axis = box.rotation[:, 0] * box.half_extents[0]
    side = np.array([np.cos(yaw), np.sin(yaw)]) * half[0]
    other = np.array([-np.sin(yaw), np.cos(yaw)]) * half[1]
    assert (
        min(
            np.abs(np.abs(axis[:2] @ side) - half[0] ** 2),
            np.abs(np.abs(axis[:2] @ other) - half[1] ** 2),
        )
        < 1e-9
    )


def test_something_that_is_not_a_box_is_refused():
    v = _corners([0, 0, 0.5], 0.0, np.array([0.5, 0.3, 0.5]))
    v[0, 0] += 0.2  # a skewed corner
    with pytest.raises(BwmInputError, match="not a rectangular box"):
        box_from_vertices(v)
    with pytest.raises(BwmInputError, match="upright box"):
        box_from_vertices(v[:6])


def test_boxes_scale_about_the_world_origin_as_the_human_does():
    half = np.array([0.5, 0.5, 0.09])
    floor_box = box_from_vertices(_corners([0.0, -1.4, 0.09], 0.0, half))
    terrain = scaled_terrain(Terrain(boxes=(floor_box,)), 0.75)
    (box,) = terrain.boxes
    np.testing.assert_allclose(box.center, [0.0, -1.05, 0.0675])
    np.testing.assert_allclose(box.half_extents, half * 0.75)
    assert box.center[2] - box.half_extents[2] == pytest.approx(0.0)  # still on the floor


def _capture(folder, frames=5):
    rng = np.random.default_rng(0)
    np.save(folder / "cap_joint_positions_f0-5.npy", rng.normal(size=(frames, 53, 3)))
    _obj(folder / "box_models" / "box1.obj", _corners([0, 0, 0.2], 0.1, np.array([0.4, 0.3, 0.2])))


def test_a_capture_folder_reads_into_keypoints_and_boxes(tmp_path):
    _capture(tmp_path)
    assert is_climb_capture(tmp_path) and not is_climb_capture(tmp_path / "box_models")
    human = read_climb_capture(tmp_path)
    assert human.keypoints_w.shape == (5, len(ALL_KEYPOINTS), 3)
    assert human.fps == 120.0 and human.height_m is None  # the format's height is a default
    raw = np.load(tmp_path / "cap_joint_positions_f0-5.npy")
    np.testing.assert_array_equal(
        human.keypoints_w[:, ALL_KEYPOINTS.index("pelvis")], raw[:, MOCAP_53_JOINTS.index("Spine")]
    )
    (box,) = capture_boxes(tmp_path).boxes
    assert box.top_center[2] == pytest.approx(0.4)


def test_bad_capture_folders_give_one_clear_error(tmp_path):
    with pytest.raises(BwmInputError, match="0 joint-position"):
        read_climb_capture(tmp_path)
    np.save(tmp_path / "x_joint_positions.npy", np.zeros((5, 52, 3)))
    with pytest.raises(BwmInputError, match="store \\(T, 53, 3\\)"):
        read_climb_capture(tmp_path)
    with pytest.raises(BwmInputError, match="no box_models"):
        capture_boxes(tmp_path)


@pytest.mark.parametrize("lift_m", [0.0, 0.03, 0.2])
def test_a_foot_locked_on_a_box_is_anchored_on_it_not_at_floor_height(g1, rt_model, lift_m):
    from tests.conftest import standing_motion
    from tests.retarget.human import as_human

    from bwm.retarget.config import ContactConfig, RetargetConfig
    from bwm.retarget.ik import Retargeter

    human = as_human(rt_model, standing_motion(g1, num_frames=10))
    kp = human.keypoints_w + np.array([0.0, 0.0, lift_m])
    ankle_z = float(kp[-1, ALL_KEYPOINTS.index("left_ankle"), 2])

    def anchor_z(cfg: RetargetConfig) -> float:
        rt = Retargeter(g1, cfg, human_height_m=1.32, fps=human.fps)
        for t, frame in enumerate(kp):
            rt.step(frame, t / human.fps)
        assert rt.feet.locked[0]  # standing still: the foot is locked
        return float(rt._anchor[0][0][2])

    flat_z = float(kp[-1, ALL_KEYPOINTS.index("left_ankle"), 2]) - lift_m
    # On the floor, and a few centimetres off it, a lock snaps the foot flat onto z = 0 ...
    if lift_m < 0.08:
        assert anchor_z(RetargetConfig()) == pytest.approx(flat_z, abs=2e-3)
    else:  # ... but a foot on a box keeps its own height (the old rule sank it into the box)
        assert anchor_z(RetargetConfig()) == pytest.approx(ankle_z, abs=0.01)
        snap_all = RetargetConfig(contact=ContactConfig(floor_snap_max_m=10.0))
        assert anchor_z(snap_all) == pytest.approx(flat_z, abs=2e-3)
