"""Table 2 rewards: maximal on the reference, hand-computed penalties, the recovery gate."""

import math

import pytest
import torch

from bwm.env import rewards as rw
from bwm.env.config import RewardCfg


def _on_reference(env, clip, frames):
    n = len(frames)
    assert n == env.num_envs
    env.set_motion(torch.arange(n), torch.full((n,), clip), frames)
    return env.robot_state(), env.reference_state()


@pytest.mark.parametrize("clip", [0, 1])
def test_initialised_on_reference_gets_max_tracking_reward(eval_env, clip):
    """Simulator state set from the reference at any frame: zero errors, every term at 1."""
    last = int(eval_env.lib.clip_len[clip]) - 1
    robot, ref = _on_reference(eval_env, clip, torch.tensor([0, 7, last // 2, last]))
    errors = rw.tracking_errors(robot, ref, eval_env.idx)
    for name, value in rw.tracking_rewards(errors, eval_env.cfg.rewards).items():
        assert torch.all(value > 1.0 - 1e-4), name
    for name in ("anchor_pos", "body_pos", "local_points", "local_feet"):
        assert torch.all(errors[name] < 1e-10), name
    torch.testing.assert_close(robot.body_pos_w, ref.body_pos_w, atol=1e-5, rtol=0)


def test_kernel_values():
    cfg = RewardCfg()
    err = {k: torch.tensor([s**2]) for k, s in rw.sigmas(cfg).items()}
    for value in rw.tracking_rewards(err, cfg).values():
        torch.testing.assert_close(value, torch.tensor([math.exp(-1.0)]))
    assert rw.sigmas(cfg)["anchor_pos"] == 0.30 and rw.weights(cfg)["local_points"] == 2.0


def test_penalties_hand_computed():
    a, b = torch.tensor([[1.0, 2.0]]), torch.tensor([[0.0, 0.0]])
    assert rw.action_rate(a, b).item() == 5.0
    limits = torch.tensor([[-1.0, 1.0], [0.0, 2.0]])
    assert rw.joint_limit(torch.tensor([[1.5, -0.25]]), limits).item() == pytest.approx(0.75)
    torch.testing.assert_close(rw.soft_limits(limits, 0.5), torch.tensor([[-0.5, 0.5], [0.5, 1.5]]))
    assert rw.ankle_acc(torch.tensor([[0.1]]), torch.tensor([[0.0]]), 0.02).item() == pytest.approx(
        25.0
    )
    assert rw.anti_shake(torch.tensor([[1.0, 2.0, 2.0]])).item() == 9.0


def test_recovery_gate_is_smooth_and_target_relative():
    ref_z = torch.full((5,), 0.8)
    robot_z = torch.tensor([0.1, 0.4, 0.56, 0.72, 0.8])
    g = rw.recovery_gate(robot_z, ref_z, 0.5, 0.9)
    torch.testing.assert_close(g, torch.tensor([0.0, 0.0, 0.5, 1.0, 1.0]))
    # Relative to the target: the same height counts as recovered under a low reference.
    assert rw.recovery_gate(torch.tensor([0.4]), torch.tensor([0.42]), 0.5, 0.9).item() == 1.0


def test_combine_gates_only_precise_terms():
    cfg = RewardCfg()
    terms = {k: torch.ones(2) for k in (*rw.TRACKING_TERMS, *rw.PENALTY_TERMS)}
    gate = torch.tensor([0.0, 1.0])
    total, weighted = rw.combine(terms, cfg, gate, scale=1.0)
    assert weighted["body_pos"][0] == 0 and weighted["body_pos"][1] == 1.0
    assert weighted["anchor_pos"][0] == 1.0 and weighted["action_rate"][0] == -0.1
    torch.testing.assert_close(total[1], torch.stack(list(weighted.values()))[:, 1].sum())


def test_a_typo_in_a_gated_term_fails_at_construction():
    import pytest

    from bwm.env.config import RewardCfg

    with pytest.raises(ValueError, match="body_poss"):
        RewardCfg(gated_terms=("body_poss",))
    with pytest.raises(ValueError, match="not tracking terms"):
        RewardCfg(gated_terms=("action_rate",))


def test_sigmas_come_from_the_named_fields():
    from bwm.env.config import TRACKING_TERMS, RewardCfg

    sig = rw.sigmas(RewardCfg(body_pos_sigma_m=0.7))
    assert tuple(sig) == TRACKING_TERMS
    assert sig["body_pos"] == 0.7 and sig["anchor_ori"] == 0.40 and sig["body_ang_vel"] == 3.14
