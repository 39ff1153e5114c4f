"""`stand`: holosoma's walker commanded to stand balances on the spot where `hold` falls.

Played for 20 s on a walk clip's environment, in the evaluation and the training physics, from
the clip's first frame; the clip's motion does not reach the peer (its command is zero).
Skipped when the networks or the sample clips are absent.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from tests.eval.peer_nets import loco_stand_in
from tests.eval.test_peers import observation, track_state

from bwm.cli.eval_setup import policy_env_factory
from bwm.errors import BwmInputError
from bwm.eval.peers import PEERS, get_peer
from bwm.eval.peers.holosoma_loco import HolosomaLoco, HolosomaStand
from bwm.tmath import mat_down

WALK = "walk_forward_loop_002__A022"


@pytest.fixture(scope="module")
def stand_ready():
    try:
        get_peer("stand", 1)
    except BwmInputError as exc:
        pytest.skip(f"peer networks unavailable ({exc})")


@pytest.fixture(scope="module")
def walk(samples):
    from bwm.motion.io import read_motion
    from bwm.robots import get_robot

    entry = next(c for c in samples.clips if c.name == WALK)
    return read_motion(samples.path(entry.motion), get_robot("g1").joint_names)


def play(name: str, profile: str, motion, seconds: float) -> dict[str, float]:
    """Peer `name` for `seconds` from the clip's frame 0: lowest pelvis, largest tilt, drift."""
    torch.set_num_threads(1)
    factory, scene = policy_env_factory(name, profile, seed=0)
    env = factory([motion], 1)
    peer = get_peer(name, 1)
    zero = torch.zeros(1, dtype=torch.long)
    obs = env.set_motion(zero, zero, zero)
    peer.reset(torch.ones(1, dtype=torch.bool))
    start = env.robot_state().root_pos_w[0, :2].clone()
    lowest_m, tilt_rad, fell_s = math.inf, 0.0, None
    for k in range(round(seconds / scene.control_dt_s)):
        obs, *_ = env.step(peer.act(obs, env.robot_state(), env.reference_state()))
        robot = env.robot_state()
        height = float(robot.root_pos_w[0, 2])
        up = -float(mat_down(robot.body_mat_w[:, robot.root_index])[0, 2])
        lowest_m, tilt_rad = min(lowest_m, height), max(tilt_rad, math.acos(min(1.0, up)))
        if fell_s is None and height < 0.6:
            fell_s = (k + 1) * scene.control_dt_s
    drift_m = float((env.robot_state().root_pos_w[0, :2] - start).norm())
    env.close()
    result = {"lowest_m": lowest_m, "tilt_deg": math.degrees(tilt_rad), "drift_m": drift_m}
    print(name, profile, result, "fell at", fell_s)
    return result | {"fell_s": fell_s}


def test_stand_is_a_registered_peer():
    assert "stand" in PEERS and "hold" in PEERS


def test_stand_is_the_walker_told_to_stand_whatever_the_reference_does(g1, tmp_path):
    """Zero command and phases pinned at pi, as the walker on a still reference."""
    path = loco_stand_in(tmp_path / "loco.onnx", list(g1.joint_names), np.ones(g1.num_joints))
    stand, walker = HolosomaStand(g1, 2, path), HolosomaLoco(g1, 2, path)
    assert stand.name == "stand"
    robot, moving = track_state(g1, 2, 0), track_state(g1, 2, 1)
    still = dataclasses.replace(
        moving,
        body_lin_vel_w=torch.zeros_like(moving.body_lin_vel_w),
        body_ang_vel_w=torch.zeros_like(moving.body_ang_vel_w),
    )
    for step in range(3):
        x = stand.observation(observation(2, start=step == 0), robot, moving)
        torch.testing.assert_close(
            x, walker.observation(observation(2, start=step == 0), robot, still)
        )
        torch.testing.assert_close(x[:, 32:35], torch.zeros(2, 3))  # yaw rate, vx, vy
        torch.testing.assert_close(x[:, 35:37], torch.full((2, 2), -1.0))  # cos(pi)
        torch.testing.assert_close(x[:, 98:100], torch.zeros(2, 2), atol=1e-6, rtol=0)  # sin
    assert stand.act(observation(2), robot, moving).shape == (2, g1.num_joints)


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["eval", "training"])
def test_stand_stays_upright_on_the_spot_for_20_s(profile, walk, stand_ready):
    r = play("stand", profile, walk, 20.0)
    assert r["lowest_m"] > 0.6  # measured 0.75 in both profiles
    assert r["tilt_deg"] < 10.0  # measured 3.4 (eval), 3.7 (training)
    assert r["drift_m"] < 0.2  # measured 0.075 (eval), 0.080 (training), the clip walks 5.8 m


@pytest.mark.slow
def test_hold_falls_within_a_second_in_the_eval_physics(walk):
    r = play("hold", "eval", walk, 2.0)
    assert r["fell_s"] is not None and r["fell_s"] < 1.2  # measured 0.84 s
