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
from tests.eval.trajectories import CFG, DT, clip, concat, data, fallen, still, track, verdict

from bwm.eval import metrics as mt
from bwm.motion.quat import rotation
from bwm.motion.resample import resample
from bwm.state import BodyIndex


@pytest.mark.parametrize("name", ["walk_forward_loop_002__A022", "jog_forward_loop_003__A021"])
def test_holding_the_default_pose_fails_within_2_5_s(samples, g1, g1_model, name):
    ref = clip(samples, g1, name)
    row = verdict(g1, track(g1, g1_model, still(g1, ref, ref.num_frames)), track(g1, g1_model, ref))
    assert row["success"] == 0.0 and row["failed_at_s"] <= 2.5


def test_replaying_the_reference_succeeds(samples, g1, g1_model):
    ref = track(g1, g1_model, clip(samples, g1, "walk_forward_loop_002__A022"))
    row = verdict(g1, ref, ref)
    assert row["success"] == 1.0 and row["failed_term"] is None and row["failed_at_s"] is None
    assert row["mpkpe_mm"] == pytest.approx(0.0, abs=1e-3)


def test_a_15_percent_slower_walk_passes_a_walk_that_stops_halfway_fails(samples, g1, g1_model):
    walk = clip(samples, g1, "walk_forward_loop_002__A022")
    ref = track(g1, g1_model, walk)
    # The clip starts and ends standing; its steady walk (1-7 s, 0.73-0.93 m/s) replayed 15 %
    # slower falls 0.9 s behind by the end, and passes. (Over the whole clip the slow replay
    # is still walking 1.4 s after the reference has stopped, and that fails.)
    steady = walk.slice(50, 350)
    slow = resample(replace(steady, fps=steady.fps * 0.85), steady.fps).slice(0, 300)
    row = verdict(g1, track(g1, g1_model, slow), track(g1, g1_model, steady))
    assert row["success"] == 1.0 and row["failed_term"] is None
    half = walk.num_frames // 2
    stopped = concat(walk.slice(0, half), still(g1, walk, walk.num_frames - half, half - 1))
    row = verdict(g1, track(g1, g1_model, stopped), ref)
    assert row["success"] == 0.0 and row["failed_term"] == "displacement"
    assert half * DT < row["failed_at_s"] <= half * DT + CFG.displacement_window_s


def test_a_90_degree_heading_error_fails(samples, g1, g1_model):
    walk = clip(samples, g1, "walk_forward_loop_002__A022")
    turn = rotation(np.array([[np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]]))  # wxyz
    start = walk.root_pos_w[0]
    turned = replace(
        walk,
        root_pos_w=start + turn.apply(walk.root_pos_w - start),
        root_quat_w=(turn * rotation(walk.root_quat_w)).as_quat(scalar_first=True),
    )
    robot, ref = track(g1, g1_model, turned), track(g1, g1_model, walk)
    row = verdict(g1, robot, ref)
    # Facing 90 degrees off fails on heading at once; where it goes fails within 2.5 s.
    assert row["success"] == 0.0 and row["failed_term"] == "heading" and row["failed_at_s"] == DT
    d = data(robot, ref)
    terms = mt.frame_failures(d, CFG, BodyIndex.of(g1), False, DT)
    assert terms["displacement"][0, : round(2.5 / DT)].any()
    # The body about its heading is the reference's exactly: only where it goes is wrong.
    pose = mt.pose_error_m(
        d["robot_body_pos_w"], d["robot_root_mat_w"], d["ref_body_pos_w"], d["ref_root_mat_w"]
    )
    assert pose.max() < 1e-3


def test_fall_split_recovery_needs_tracking_not_standing(samples, g1, g1_model):
    walk = clip(samples, g1, "walk_forward_loop_002__A022")
    ref = track(g1, g1_model, walk)
    down = walk.num_frames - 125  # 2.5 s left after getting up
    # Up 0.8 m behind where the reference is by then, and tracking it from there.
    tail = walk.slice(down, walk.num_frames)
    tail = replace(tail, root_pos_w=tail.root_pos_w - np.array([0.8, 0.0, 0.0]))
    tracked = concat(fallen(g1, walk, down), tail)
    row = verdict(g1, track(g1, g1_model, tracked), ref, "fall")
    assert row["success"] == 1.0 and row["failed_term"] is None
    # The same clip on the Standard split fails at once: a fall always fails there.
    standard = verdict(g1, track(g1, g1_model, tracked), ref)
    assert standard["success"] == 0.0 and standard["failed_at_s"] == DT and standard["fell"] == 1.0
    standing = concat(fallen(g1, walk, down), still(g1, walk, 125, down))
    row = verdict(g1, track(g1, g1_model, standing), ref, "fall")
    assert row["success"] == 0.0 and row["failed_term"] in ("pose", "displacement")


def test_terrain_scores_absolute_root_position(samples, g1, g1_model):
    walk = clip(samples, g1, "walk_forward_loop_002__A022")
    shifted = replace(walk, root_pos_w=walk.root_pos_w + np.array([0.3, 0.0, 0.0]))
    robot, ref = track(g1, g1_model, shifted), track(g1, g1_model, walk)
    assert verdict(g1, robot, ref)["success"] == 1.0  # flat ground: a constant offset is fine
    row = verdict(g1, robot, ref, "terrain")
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
