"""The PPO runner on a cheap environment: exactness of the sequence update, masking, resume,
the NaN guard and two-process training."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from tests.conftest import standing_motion
from tests.small_model import SMALL as _SMALL
from tests.sync_count import CountSyncs
from tests.train.toy_env import CRITIC, ToyEnv

from bwm.env.config import EnvCfg, TerminationCfg
from bwm.env.env import TrackingEnv
from bwm.train.config import PPOCfg, TrainCfg
from bwm.train.factory import build_policy
from bwm.train.rollout import collect, value_segment
from bwm.train.run import build_runner
from bwm.train.runner import NonFiniteError, Runner

SMALL = dataclasses.replace(_SMALL, critic_hidden=(64, 64))


def _cfg(tmp_path, policy="bwm", **kw) -> TrainCfg:
    base = dict(
        policy=policy,
        num_envs=8,
        iterations=4,
        seed=3,
        out_dir=tmp_path / "run",
        save_interval=2,
        model=SMALL,
        mlp_hidden=(64, 64),
        ppo=PPOCfg(num_steps_per_env=12, num_epochs=2, num_minibatches=2),
    )
    base.update(kw)
    return TrainCfg(**base)


def _runner(cfg, env=None) -> Runner:
    torch.manual_seed(cfg.seed)
    return Runner(cfg, env or ToyEnv(cfg.num_envs, seed=cfg.seed), build_policy(cfg, CRITIC))


def _params(runner) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in runner.policy.parameters()])


@pytest.mark.parametrize("policy", ["bwm", "mlp"])
def test_first_epoch_ratio_is_one_even_with_a_stale_prefix(tmp_path, policy):
    runner = _runner(_cfg(tmp_path, policy))
    runner.iterate()  # parameters change: the next prefix was made by the old policy
    runner.iterate()
    seg, _ = collect(runner.env, runner.policy, runner.obs, 12, runner.generator)
    value_segment(runner.policy.critic, seg)
    data, prefix = seg.select(torch.arange(8))
    with torch.no_grad():
        ev = runner.policy.evaluate(data, prefix)
    torch.testing.assert_close(ev.log_prob, data["log_prob"], atol=1e-4, rtol=0)
    torch.testing.assert_close(ev.value, data["value"], atol=1e-5, rtol=0)


def test_aux_losses_ignore_transitions_across_episode_boundaries(tmp_path):
    runner = _runner(_cfg(tmp_path))
    seg, _ = collect(runner.env, runner.policy, runner.obs, 40, runner.generator)
    data, prefix = seg.select(torch.arange(8))
    assert data["done"].any()
    with torch.no_grad():
        before = runner.policy.evaluate(data, prefix).aux
        corrupt = dict(data)
        corrupt["next_state"] = torch.where(data["done"][..., None], 1e6, data["next_state"])
        corrupt["next_window"] = torch.where(data["done"][..., None], 1e6, data["next_window"])
        after = runner.policy.evaluate(corrupt, prefix).aux
    assert torch.equal(before["next_state"], after["next_state"])
    assert torch.equal(before["gmm_nll"], after["gmm_nll"])
    # ... while a corrupted transition inside an episode does change them.
    inside = dict(data)
    inside["next_state"] = torch.where(~data["done"][..., None], 1e6, data["next_state"])
    with torch.no_grad():
        assert runner.policy.evaluate(inside, prefix).aux["next_state"] > 1e6


@pytest.mark.parametrize("policy", ["bwm", "mlp"])
def test_resume_equals_an_uninterrupted_run(tmp_path, policy):
    straight = _runner(_cfg(tmp_path / "a", policy))
    straight.learn()
    half = _runner(_cfg(tmp_path / "b", policy, iterations=2))
    half.learn()
    resumed = _runner(_cfg(tmp_path / "c", policy))
    resumed.resume(tmp_path / "b" / "run" / "model_000002.pt")
    resumed.learn()
    assert resumed.iteration == straight.iteration == 4
    assert torch.equal(_params(resumed), _params(straight))


def test_nan_in_a_reward_stops_with_the_last_good_checkpoint(tmp_path):
    cfg = _cfg(tmp_path, iterations=6)
    runner = _runner(cfg, ToyEnv(cfg.num_envs, seed=cfg.seed, nan_at_step=12 * 3 + 5))
    with pytest.raises(NonFiniteError, match=r"reward.*model_000002\.pt"):
        runner.learn()
    assert runner.iteration == 3
    assert (tmp_path / "run" / "model_000002.pt").is_file()


def test_resume_with_the_tracking_env_equals_an_uninterrupted_run(tmp_path, g1):
    motion = standing_motion(g1, num_frames=120)
    ppo = PPOCfg(num_steps_per_env=8, num_epochs=1, num_minibatches=2)

    def run(name: str, resume=None):
        cfg = _cfg(tmp_path / name, num_envs=4, iterations=3, save_interval=1, ppo=ppo)
        runner = build_runner(cfg, env=TrackingEnv(EnvCfg(), [motion], 4, seed=5))
        if resume is not None:
            runner.resume(resume)
        runner.learn()
        runner.env.close()
        return runner

    straight = run("a")
    resumed = run("b", resume=tmp_path / "a" / "run" / "model_000001.pt")
    assert torch.equal(_params(resumed), _params(straight))
    logged = [{k: v for k, v in h.items() if not k.startswith("perf/")} for h in straight.history]
    assert [
        {k: v for k, v in h.items() if not k.startswith("perf/")} for h in resumed.history
    ] == logged


def test_rollout_logging_is_reduced_on_the_device(tmp_path, g1):
    """Per-step logging reads nothing back per step: no data-dependent op, one `tolist`."""
    motion = standing_motion(g1, num_frames=60)
    cfg = _cfg(tmp_path, num_envs=4, ppo=PPOCfg(num_steps_per_env=20, num_minibatches=2))
    env_cfg = EnvCfg(terminations=TerminationCfg(max_episode_s=0.2))  # 10-step episodes
    runner = build_runner(cfg, env=TrackingEnv(env_cfg, [motion], 4, seed=5))
    seg = runner.collect()
    done = seg.data["done"]
    with CountSyncs() as counter:
        stats = runner._rollout_stats(seg)
    assert counter.counts == {}
    assert done.any() and stats["episode/length"] > 0
    steps = torch.stack([i["episode_steps"] for i in seg.infos], 1)
    assert stats["episode/length"] == pytest.approx(steps[done].float().mean().item())
    runner.env.close()
