"""bwm's criterion beside SONIC's and Humanoid-GPT's, and the absolute fall, with known verdicts.

Trajectories of real clips are made by forward kinematics (`tests.eval.trajectories`), so
each verdict is known by construction; each published threshold is checked on hand-made
states just below and just above it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from tests.eval.trajectories import CFG, DT, clip, concat, data, fallen, still, track, verdict

from bwm.eval import criteria as cr
from bwm.eval import metrics as mt
from bwm.eval.config import CRITERIA, HumanoidGptCfg, SonicCfg, success_key
from bwm.eval.rollout import judge
from bwm.state import BodyIndex

WALK, JOG = "walk_forward_loop_002__A022", "arc_jog_left_loop_002__A029"
TURN = "idle_turn_270_001__A048"


def _verdicts(row: dict) -> dict[str, float]:
    return {c: row[success_key(c)] for c in CRITERIA}


@pytest.mark.parametrize("name", [WALK, TURN])
def test_a_perfect_track_passes_every_criterion(samples, g1, g1_model, name):
    ref = track(g1, g1_model, clip(samples, g1, name))
    row = verdict(g1, ref, ref)
    assert _verdicts(row) == {c: 1.0 for c in CRITERIA} and row["fell"] == 0.0


def test_standing_through_a_turn_fails_on_heading(samples, g1, g1_model):
    turn = clip(samples, g1, TURN)
    ref = track(g1, g1_model, turn)
    row = verdict(g1, track(g1, g1_model, still(g1, turn, turn.num_frames)), ref)
    assert row["success"] == 0.0 and row["failed_term"] == "heading"
    assert row["fell"] == 0.0
    # SONIC's anchor orientation is the full world rotation: it fails the stand too, once the
    # turn passes 1 rad. Humanoid-GPT compares each side in its own heading frame: it passes.
    assert row["success_sonic"] == 0.0 and row["success_humanoid_gpt"] == 1.0


def test_a_0_3_m_sink_fails_every_criterion(samples, g1, g1_model):
    walk = clip(samples, g1, WALK)
    sunk = replace(walk, root_pos_w=walk.root_pos_w - np.array([0.0, 0.0, 0.3]))
    row = verdict(g1, track(g1, g1_model, sunk), track(g1, g1_model, walk))
    assert _verdicts(row) == {c: 0.0 for c in CRITERIA}
    assert row["failed_term"] == "fall_height" and row["failed_at_s"] == DT
    assert row["fell"] == 0.0  # sunk, not down: the body is upright on its feet


def test_marking_time_on_the_spot_fails_bwm_on_path_and_passes_sonic(samples, g1, g1_model):
    walk = clip(samples, g1, WALK)
    root = walk.root_pos_w.copy()
    root[:, :2] = root[0, :2]  # the right pose and heading, the pelvis never leaves the spot
    row = verdict(
        g1, track(g1, g1_model, replace(walk, root_pos_w=root)), track(g1, g1_model, walk)
    )
    assert row["success"] == 0.0 and row["failed_term"] == "displacement"
    assert row["success_sonic"] == 1.0 and row["success_humanoid_gpt"] == 1.0


def test_fell_is_absolute_a_lagging_jog_has_not_fallen_a_lying_robot_has(samples, g1, g1_model):
    jog = clip(samples, g1, JOG)
    ref = track(g1, g1_model, jog)
    lag = 10  # 0.2 s behind, upright throughout
    late = {k: torch.cat([v[:1].expand(lag, *v.shape[1:]), v[:-lag]]) for k, v in ref.items()}
    terms = mt.frame_failures(data(late, ref), CFG, BodyIndex.of(g1), False, DT)
    assert terms["fall_end_effector"].any()  # a relative fall term fires: feet out of phase
    assert verdict(g1, late, ref)["fell"] == 0.0
    lying = verdict(g1, track(g1, g1_model, fallen(g1, jog, jog.num_frames)), ref)
    assert lying["fell"] == 1.0 and lying["failed_term"] == "down" and lying["failed_at_s"] == DT


def test_being_down_with_the_reference_is_excused_within_the_grace(samples, g1, g1_model):
    getup = clip(samples, g1, "fallAndGetUp1_subject1").slice(0, 400)
    ref = track(g1, g1_model, getup)
    lag = 10  # 0.2 s behind the reference's fall and its getting up
    late = {k: torch.cat([v[:1].expand(lag, *v.shape[1:]), v[:-lag]]) for k, v in ref.items()}
    d = data(late, ref)
    body = BodyIndex.of(g1)
    assert cr.down(d["robot_body_pos_w"], d["robot_torso_mat_w"], body, CFG).any()
    assert verdict(g1, late, ref)["fell"] == 0.0
    strict = replace(CFG, down_grace_s=0.0)
    assert verdict(g1, late, ref, cfg=strict)["fell"] == 1.0
    # Lying on while the reference is back up is a fall.
    lying = verdict(g1, track(g1, g1_model, fallen(g1, getup, getup.num_frames)), ref)
    assert lying["fell"] == 1.0


def _rot(axis: str, angle: float) -> torch.Tensor:
    c, s = np.cos(angle), np.sin(angle)
    m = {
        "x": [[1, 0, 0], [0, c, -s], [0, s, c]],
        "y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
        "z": [[c, -s, 0], [s, c, 0], [0, 0, 1]],
    }[axis]
    return torch.tensor(m, dtype=torch.float32)


def _standing(g1, frames: int = 1) -> dict[str, torch.Tensor]:
    """Hand-made upright states (1, frames): every link 0.1 m apart in height, no rotation."""
    k = len(g1.tracked_bodies)
    pos = torch.zeros(1, frames, k, 3)
    pos[..., 2] = 0.1 * torch.arange(k, dtype=torch.float32) + 0.05
    body = BodyIndex.of(g1)
    pos[:, :, body.root, 2] = 0.75
    pos[:, :, body.feet, 2] = 0.04
    eye = torch.eye(3).expand(1, frames, 3, 3)
    side = {"body_pos_w": pos, "root_mat_w": eye.clone(), "torso_mat_w": eye.clone()}
    return {f"{p}_{k}": v.clone() for p in ("robot", "ref") for k, v in side.items()}


@pytest.mark.parametrize("below", [True, False])
def test_sonic_thresholds_by_hand(g1, below):
    body, eps = BodyIndex.of(g1), -0.01 if below else 0.01
    cases = {}
    d = _standing(g1)
    d["robot_body_pos_w"][0, 0, body.root, 2] += 0.25 + eps
    cases["anchor_height"] = d
    d = _standing(g1)
    d["robot_root_mat_w"][0, 0] = _rot("z", 1.0 + eps)  # the heading counts: 1 rad^2 squared
    cases["anchor_ori"] = d
    d = _standing(g1)
    d["robot_body_pos_w"][0, 0, body.end_effectors[3], 2] -= 0.25 + eps  # a wrist
    cases["end_effector_height"] = d
    for term, d in cases.items():
        fired = {n: bool(v[0, 0]) for n, v in cr.sonic_failures(d, body, SonicCfg()).items()}
        assert fired == {n: n == term and not below for n in cr.SONIC_TERMS}, term


@pytest.mark.parametrize("below", [True, False])
def test_humanoid_gpt_thresholds_by_hand(g1, below):
    body, eps = BodyIndex.of(g1), -0.01 if below else 0.01
    cases = {}
    for link in (body.root, body.torso):
        d = _standing(g1)
        d["robot_body_pos_w"][0, 0, link, 2] += 0.25 + eps
        cases[("height", link)] = d
    d = _standing(g1)
    d["robot_torso_mat_w"][0, 0] = _rot("y", 1.0 + eps)
    cases[("rotation", body.torso)] = d
    d = _standing(g1)
    d["robot_root_mat_w"][0, 0] = _rot("x", 1.0 + eps)
    d["robot_torso_mat_w"][0, 0] = _rot("x", 1.0 + eps)  # the torso rides on the pelvis
    cases[("rotation", body.root)] = d
    for (term, _), d in cases.items():
        out = cr.humanoid_gpt_failures(d, body, HumanoidGptCfg())
        fired = {n: bool(v[0, 0]) for n, v in out.items()}
        assert fired == {n: n == term and not below for n in cr.HUMANOID_GPT_TERMS}, term


def test_humanoid_gpt_ignores_heading_and_where_the_robot_stands(g1):
    d = _standing(g1)
    turn = _rot("z", 2.5)
    d["robot_root_mat_w"][0, 0] = turn
    d["robot_torso_mat_w"][0, 0] = turn
    d["robot_body_pos_w"][0, 0] = d["robot_body_pos_w"][0, 0] @ turn.T + torch.tensor([3.0, -2, 0])
    body = BodyIndex.of(g1)
    assert not any(v.any() for v in cr.humanoid_gpt_failures(d, body, HumanoidGptCfg()).values())
    assert cr.sonic_failures(d, body, SonicCfg())["anchor_ori"].all()


def test_down_and_heading_thresholds_by_hand(g1):
    body = BodyIndex.of(g1)
    d = _standing(g1, frames=4)
    pos, torso = d["robot_body_pos_w"], d["robot_torso_mat_w"]
    pos[0, 0, body.root, 2] = 0.04 + 0.29  # 0.29 m above the lower foot: down
    pos[0, 1, body.root, 2] = 0.04 + 0.31
    torso[0, 2] = _rot("y", 0.99)
    torso[0, 3] = _rot("x", -1.01)  # tilted past 1 rad: down
    assert cr.down(pos, torso, body, CFG)[0].tolist() == [True, False, False, True]
    yaw = torch.tensor([[0.49, 0.51, 3.1, 3.1]])
    ref = torch.tensor([[0.0, 0.0, -3.1, 2.5]])
    err = mt.heading_error_rad(
        torch.stack([_rot("z", float(a)) for a in yaw[0]])[None],
        torch.stack([_rot("z", float(a)) for a in ref[0]])[None],
    )
    torch.testing.assert_close(err, torch.tensor([[0.49, 0.51, 2 * np.pi - 6.2, 0.6]]))
    assert (err > CFG.heading_error_rad).tolist() == [[False, True, False, True]]


def test_rotation_angle_dilate_and_path_length_by_hand():
    angles = torch.tensor([1e-4, 0.5, 3.0])
    mats = torch.stack([_rot("x", float(a)) @ _rot("z", 0.0) for a in angles])
    eye = torch.eye(3).expand(3, 3, 3)
    torch.testing.assert_close(cr.rotation_angle_rad(eye, mats), angles, atol=1e-6, rtol=1e-5)
    mask = torch.tensor([[False, False, False, True, False, False, False, False]])
    assert cr.dilate(mask, 2)[0].tolist() == [False, True, True, True, True, True, False, False]
    t = torch.arange(60.0)
    pos = torch.zeros(1, 60, 1, 3)
    pos[0, :, 0, 0] = 0.01 * t  # 1 cm per frame
    pos[0, :, 0, 1] = 0.001 * (-1.0) ** t  # and +-1 mm jitter on every frame
    path = cr.path_length_m(pos, window=50, step=5)
    # A hop of 5 frames moves 5 cm along x and sees the jitter as 2 mm along y: ten hops of
    # |(0.05, 0.002)| m over a full window (one per frame would add 50 x 2 mm instead).
    torch.testing.assert_close(path[0, 59], torch.tensor(10 * np.hypot(0.05, 0.002)).float())
    torch.testing.assert_close(path[0, 12], torch.tensor(2 * np.hypot(0.05, 0.002)).float())
    still_pos = pos.clone()
    still_pos[..., 0] = 0.0
    frozen = cr.frozen_frames(still_pos, pos, CFG, DT)[0]
    assert not frozen[:50].any() and frozen[50:].all()  # full windows only


def test_the_fall_split_judges_each_criterion_on_the_final_window(samples, g1, g1_model):
    walk = clip(samples, g1, WALK)
    ref = track(g1, g1_model, walk)
    down = walk.num_frames - 125
    got_up = concat(fallen(g1, walk, down), walk.slice(down, walk.num_frames))
    row = verdict(g1, track(g1, g1_model, got_up), ref, "fall")
    assert _verdicts(row) == {c: 1.0 for c in CRITERIA} and row["fell"] == 1.0
    standard = verdict(g1, track(g1, g1_model, got_up), ref)
    assert _verdicts(standard) == {c: 0.0 for c in CRITERIA}
    d = data(track(g1, g1_model, got_up), ref)
    assert set(judge(d, "fall", CFG, BodyIndex.of(g1), DT)) == set(CRITERIA)
