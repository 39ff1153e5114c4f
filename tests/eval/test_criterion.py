"""The deviation criterion on hand-made trajectories of real clips, with known verdicts.

The robot's trajectory is made kinematically (forward kinematics of a hand-made motion on the
G1), so each case has an answer by construction: holding still, replaying the reference, a
slower replay, a replay that stops, a wrong heading, a fall followed by tracking or standing.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from bwm.eval import metrics as mt
from bwm.eval.config import EvalCfg
from bwm.eval.rollout import end_effector_ids, score
from bwm.motion.io import read_motion
from bwm.motion.kinematics import forward_kinematics
from bwm.motion.motion import Motion
from bwm.motion.quat import rotation
from bwm.motion.resample import resample

CFG = EvalCfg()
DT = 0.02


def _clip(samples, g1, name: str) -> Motion:
    m = read_motion(samples.path(samples.clip(name).motion), g1.joint_names)
    assert m.fps == pytest.approx(50.0)
    return m


def _track(g1, g1_model, m: Motion) -> dict[str, torch.Tensor]:
    """Tracked-body trajectory of `m` (T, ...) as the rollout records it."""
    kin = forward_kinematics(g1_model, m)
    ids = [kin.body_names.index(b) for b in g1.tracked_bodies]
    root = list(g1.tracked_bodies).index(g1.root_body)
    quat = kin.body_quat_w[:, ids[root]]
    f32 = lambda x: torch.tensor(np.array(x), dtype=torch.float32)  # noqa: E731
    return {
        "body_pos_w": f32(kin.body_pos_w[:, ids]),
        "root_mat_w": f32(rotation(quat).as_matrix()),
        "root_lin_vel_w": f32(kin.body_lin_vel_w[:, ids[root]]),
        "joint_pos": f32(m.joint_pos),
    }


def _data(robot: dict, ref: dict) -> dict[str, torch.Tensor]:
    t = min(len(robot["body_pos_w"]), len(ref["body_pos_w"]))
    d = {f"robot_{k}": v[None, :t] for k, v in robot.items()}
    d |= {f"ref_{k}": v[None, :t] for k, v in ref.items()}
    d["robot_joint_pos"] = robot["joint_pos"][None, :t]
    d["fired"], d["m2"] = torch.zeros(1, t, dtype=torch.bool), torch.zeros(1, t)
    d["valid"] = torch.ones(1, t, dtype=torch.bool)
    return d


def _verdict(g1, robot: dict, ref: dict, split: str = "standard") -> dict:
    return score(_data(robot, ref), split, CFG, end_effector_ids(g1), DT)[0]


def _still(g1, m: Motion, frames: int, at: int = 0) -> Motion:
    """The default pose standing where `m` is at frame `at`, facing its heading there."""
    yaw = float(rotation(m.root_quat_w[at : at + 1]).as_euler("ZYX")[0, 0])
    quat = np.tile([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)], (frames, 1))
    root = np.tile([*m.root_pos_w[at, :2], g1.default_root_height_m], (frames, 1))
    return Motion(
        name="still",
        fps=m.fps,
        root_pos_w=root,
        root_quat_w=quat,
        joint_pos=np.tile(g1.default_joint_pos_rad, (frames, 1)),
        joint_names=m.joint_names,
    )


def _concat(a: Motion, b: Motion) -> Motion:
    return replace(
        a,
        root_pos_w=np.concatenate([a.root_pos_w, b.root_pos_w]),
        root_quat_w=np.concatenate([a.root_quat_w, b.root_quat_w]),
        joint_pos=np.concatenate([a.joint_pos, b.joint_pos]),
    )


@pytest.mark.parametrize("name", ["walk_forward_loop_002__A022", "jog_forward_loop_003__A021"])
def test_holding_the_default_pose_fails_within_2_5_s(samples, g1, g1_model, name):
    ref = _clip(samples, g1, name)
    row = _verdict(
        g1, _track(g1, g1_model, _still(g1, ref, ref.num_frames)), _track(g1, g1_model, ref)
    )
    assert row["success"] == 0.0 and row["failed_at_s"] <= 2.5


def test_replaying_the_reference_succeeds(samples, g1, g1_model):
    ref = _track(g1, g1_model, _clip(samples, g1, "walk_forward_loop_002__A022"))
    row = _verdict(g1, ref, ref)
    assert row["success"] == 1.0 and row["failed_term"] is None and row["failed_at_s"] is None
    assert row["mpkpe_mm"] == pytest.approx(0.0, abs=1e-3)


def test_a_15_percent_slower_walk_passes_a_walk_that_stops_halfway_fails(samples, g1, g1_model):
    walk = _clip(samples, g1, "walk_forward_loop_002__A022")
    ref = _track(g1, g1_model, walk)
    # The clip starts and ends standing; its steady walk (1-7 s, 0.73-0.93 m/s) replayed 15 %
    # slower falls 0.9 s behind by the end, and passes. (Over the whole clip the slow replay
    # is still walking 1.4 s after the reference has stopped, and that fails.)
    steady = walk.slice(50, 350)
    slow = resample(replace(steady, fps=steady.fps * 0.85), steady.fps).slice(0, 300)
    row = _verdict(g1, _track(g1, g1_model, slow), _track(g1, g1_model, steady))
    assert row["success"] == 1.0 and row["failed_term"] is None
    half = walk.num_frames // 2
    stopped = _concat(walk.slice(0, half), _still(g1, walk, walk.num_frames - half, half - 1))
    row = _verdict(g1, _track(g1, g1_model, stopped), ref)
    assert row["success"] == 0.0 and row["failed_term"] == "displacement"
    assert half * DT < row["failed_at_s"] <= half * DT + CFG.displacement_window_s


def test_a_90_degree_heading_error_fails(samples, g1, g1_model):
    walk = _clip(samples, g1, "walk_forward_loop_002__A022")
    turn = rotation(np.array([[np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]]))  # wxyz
    start = walk.root_pos_w[0]
    turned = replace(
        walk,
        root_pos_w=start + turn.apply(walk.root_pos_w - start),
        root_quat_w=(turn * rotation(walk.root_quat_w)).as_quat(scalar_first=True),
    )
    robot, ref = _track(g1, g1_model, turned), _track(g1, g1_model, walk)
    row = _verdict(g1, robot, ref)
    assert row["success"] == 0.0 and row["failed_term"] == "displacement"
    assert row["failed_at_s"] <= 2.5
    # The body about its heading is the reference's exactly: only where it goes is wrong.
    d = _data(robot, ref)
    pose = mt.pose_error_m(
        d["robot_body_pos_w"], d["robot_root_mat_w"], d["ref_body_pos_w"], d["ref_root_mat_w"]
    )
    assert pose.max() < 1e-3


def _fallen(g1, m: Motion, frames: int) -> Motion:
    """Lying on the back where the clip starts: pelvis 0.15 m high, pitched 90 degrees."""
    quat = rotation(np.array([[np.cos(np.pi / 4), 0.0, -np.sin(np.pi / 4), 0.0]]))  # wxyz
    down = _still(g1, m, frames)
    root = down.root_pos_w.copy()
    root[:, 2] = 0.15
    return replace(
        down, root_pos_w=root, root_quat_w=np.tile(quat.as_quat(scalar_first=True), (frames, 1))
    )


def test_fall_split_recovery_needs_tracking_not_standing(samples, g1, g1_model):
    walk = _clip(samples, g1, "walk_forward_loop_002__A022")
    ref = _track(g1, g1_model, walk)
    down = walk.num_frames - 125  # 2.5 s left after getting up
    # Up 0.8 m behind where the reference is by then, and tracking it from there.
    tail = walk.slice(down, walk.num_frames)
    tail = replace(tail, root_pos_w=tail.root_pos_w - np.array([0.8, 0.0, 0.0]))
    tracked = _concat(_fallen(g1, walk, down), tail)
    row = _verdict(g1, _track(g1, g1_model, tracked), ref, "fall")
    assert row["success"] == 1.0 and row["failed_term"] is None
    # The same clip on the Standard split fails at once: a fall always fails there.
    standard = _verdict(g1, _track(g1, g1_model, tracked), ref)
    assert standard["success"] == 0.0 and standard["failed_at_s"] == DT and standard["fell"] == 1.0
    standing = _concat(_fallen(g1, walk, down), _still(g1, walk, 125, down))
    row = _verdict(g1, _track(g1, g1_model, standing), ref, "fall")
    assert row["success"] == 0.0 and row["failed_term"] in ("pose", "displacement")


def test_terrain_scores_absolute_root_position(samples, g1, g1_model):
    walk = _clip(samples, g1, "walk_forward_loop_002__A022")
    shifted = replace(walk, root_pos_w=walk.root_pos_w + np.array([0.3, 0.0, 0.0]))
    robot, ref = _track(g1, g1_model, shifted), _track(g1, g1_model, walk)
    assert _verdict(g1, robot, ref)["success"] == 1.0  # flat ground: a constant offset is fine
    row = _verdict(g1, robot, ref, "terrain")
    assert row["success"] == 0.0 and row["failed_term"] == "terrain_root"


def test_displacement_error_by_hand():
    ref = torch.zeros(1, 6, 3)
    ref[0, :, 0] = torch.arange(6.0)  # 1 m per frame along x
    robot = torch.zeros(1, 6, 3)  # standing still
    err = mt.displacement_error_m(robot, ref, window=2)
    torch.testing.assert_close(err[0], torch.tensor([0.0, 1.0, 2.0, 2.0, 2.0, 2.0]))
    since = mt.displacement_error_m(robot, ref, window=2, since=torch.tensor([4]))
    torch.testing.assert_close(since[0], torch.tensor([0.0, 0.0, 0.0, 0.0, 0.0, 1.0]))


def test_first_failure_names_the_earliest_term():
    terms = {n: torch.zeros(2, 5, dtype=torch.bool) for n in mt.FAILURE_TERMS}
    terms["pose"][0, 3:] = True
    terms["fall_height"][0, 4] = True
    valid = torch.ones(2, 5, dtype=torch.bool)
    term, frame = mt.first_failure(terms, valid)
    assert [mt.FAILURE_TERMS[int(term[0])], int(frame[0])] == ["pose", 3]
    assert [int(term[1]), int(frame[1])] == [-1, -1]
