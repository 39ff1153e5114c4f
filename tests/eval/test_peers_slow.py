"""holosoma's released tracker in bwm's training physics reproduces its measured behaviour.

Measured before the adapter existed, by a separate re-implementation of holosoma's inference
code on the same G1 model (docs/peers.md): its own 131.5 s dance to the end without a fall
(joint RMSE 7.96 deg), and `walk_forward_loop_002__A022` without a fall (RMSE 11.0 deg,
3.44 m travelled of the reference's 5.82 m); the velocity-command walker, driven by the walk's
root velocity, walks it without a fall too. Skipped when the networks or samples are absent.
"""

from __future__ import annotations

import math

import pytest
import torch

from bwm.env.config import eval_cfg
from bwm.env.env import TrackingEnv
from bwm.env.terminations import deviation_terms
from bwm.errors import BwmInputError
from bwm.eval.peers import get_peer
from bwm.eval.peers.holosoma_wbt import embedded_motion

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def wbt_ready():
    try:
        get_peer("holosoma-wbt", 1)
    except BwmInputError as exc:
        pytest.skip(f"peer networks unavailable ({exc})")


def play(motion, name: str = "holosoma-wbt") -> dict[str, float]:
    """Play peer `name` on `motion` from its frame 0 to its end in one environment."""
    torch.set_num_threads(1)
    env = TrackingEnv(eval_cfg(), [motion], 1)
    peer = get_peer(name, 1)
    zero = torch.zeros(1, dtype=torch.long)
    obs = env.set_motion(zero, zero, zero)
    peer.reset(torch.ones(1, dtype=torch.bool))
    start_robot, start_ref = env.robot_state().root_pos_w, env.reference_state().root_pos_w
    sq_err, fell_at = [], None
    no_gate = torch.zeros(1, dtype=torch.bool)
    for k in range(motion.num_frames - 1):
        obs, *_ = env.step(peer.act(obs, env.robot_state(), env.reference_state()))
        robot, ref = env.robot_state(), env.reference_state()
        sq_err.append((robot.joint_pos - ref.joint_pos).square())
        terms = deviation_terms(robot, ref, env.idx, env.cfg.terminations, no_gate)
        if fell_at is None and torch.stack(list(terms.values())).any():
            fell_at = (k + 1) * env.cfg.scene.control_dt_s
    robot, ref = env.robot_state(), env.reference_state()
    env.close()
    result = {
        "joint_rmse_deg": math.degrees(torch.cat(sq_err).mean().sqrt()),
        "travel_m": float((robot.root_pos_w - start_robot)[0, :2].norm()),
        "ref_travel_m": float((ref.root_pos_w - start_ref)[0, :2].norm()),
        "fell_at_s": fell_at,
    }
    print(name, motion.name, result)
    return result


def test_its_own_dance_to_the_end(g1, wbt_ready):
    r = play(embedded_motion(g1))
    assert r["fell_at_s"] is None
    assert r["joint_rmse_deg"] < 9.0  # measured 7.96


def sample(samples, name: str):
    from bwm.motion.io import read_motion
    from bwm.robots import get_robot

    entry = next(c for c in samples.clips if c.name == name)
    return read_motion(samples.path(entry.motion), get_robot("g1").joint_names)


def test_walk_clip_without_a_fall(samples, wbt_ready):
    r = play(sample(samples, "walk_forward_loop_002__A022"))
    assert r["fell_at_s"] is None
    assert r["joint_rmse_deg"] < 13.0  # measured 11.0
    assert 2.5 < r["travel_m"] < r["ref_travel_m"]  # measured 3.44 of 5.82 m


def test_the_walker_follows_the_walk_clips_velocity(samples, wbt_ready):
    r = play(sample(samples, "walk_forward_loop_002__A022"), "holosoma-loco")
    assert r["fell_at_s"] is None
    assert 2.5 < r["travel_m"] < r["ref_travel_m"]  # about 25 % under its command
