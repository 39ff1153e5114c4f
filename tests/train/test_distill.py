"""DAgger distillation: it learns a scripted teacher, its schedules, resume, teacher choice,
and its checkpoints load wherever a `bwm train` checkpoint does."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch
from tests.conftest import standing_motion
from tests.small_model import SMALL as _SMALL
from tests.train.toy_env import ACTION, ToyEnv

from bwm.env.config import EnvCfg
from bwm.env.env import TrackingEnv
from bwm.filter import retract
from bwm.train.distill import DistillRunner, as_observation, imitation_losses, score_teachers
from bwm.train.distill_config import DistillCfg, beta_at, learning_rate_at
from bwm.train.distill_run import build_distill_runner, ship_checkpoint
from bwm.train.policies import filter_as_affine, filtered_command

SMALL = dataclasses.replace(_SMALL, critic_hidden=(64, 64))


class CopyTarget:
    """Scripted teacher of the toy task: the target hidden in the clean window."""

    name = "copy"

    def reset(self, mask):
        pass

    def act(self, obs, robot, ref):
        return obs.window_clean[:, :ACTION].clone()

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        pass


class Constant:
    """Scripted teacher that always outputs one action (zero: hold the default pose)."""

    def __init__(self, name: str, value: float) -> None:
        self.name, self.value = name, value

    def reset(self, mask):
        pass

    def act(self, obs, robot, ref):
        return torch.full((obs.state.shape[0], ACTION), self.value)


def _cfg(tmp_path, **kw) -> DistillCfg:
    base = dict(
        teachers=("copy",),
        num_envs=8,
        iterations=4,
        steps_per_env=12,
        num_epochs=2,
        num_minibatches=2,
        learning_rate=3e-3,
        final_learning_rate=3e-4,
        beta_decay=0.8,
        seed=3,
        out_dir=tmp_path / "run",
        save_interval=2,
        model=SMALL,
        mlp_hidden=(64, 64),
        progress=False,
        num_threads=1,
    )
    base.update(kw)
    return DistillCfg(**base)


def _runner(cfg, env=None) -> DistillRunner:
    return build_distill_runner(cfg, env or ToyEnv(cfg.num_envs, seed=cfg.seed), [CopyTarget()])


def _params(runner) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in runner.policy.parameters()])


def test_beta_follows_ross_et_al_p_to_the_i(tmp_path):
    cfg = _cfg(tmp_path, beta_start=1.0, beta_decay=0.5, beta_min=0.1)
    assert [beta_at(cfg, i) for i in range(5)] == [1.0, 0.5, 0.25, 0.125, 0.1]
    assert beta_at(_cfg(tmp_path, beta_start=0.0), 0) == 0.0


def test_learning_rate_decays_by_a_cosine_to_its_final_value(tmp_path):
    cfg = _cfg(tmp_path, iterations=5, learning_rate=1e-3, final_learning_rate=1e-4)
    lrs = [learning_rate_at(cfg, i) for i in range(5)]
    mid = 1e-4 + 0.9e-3 * 0.5 * (1 + math.cos(math.pi / 4))
    assert lrs[0] == pytest.approx(1e-3) and lrs[4] == pytest.approx(1e-4)
    assert lrs[1] == pytest.approx(mid) and lrs[2] == pytest.approx(5.5e-4)


def test_imitation_losses_are_the_mse_and_the_detached_gaussian_nll():
    mean = torch.tensor([[0.0, 1.0]], requires_grad=True)
    log_std = torch.tensor([[0.0, math.log(2.0)]], requires_grad=True)
    target = torch.tensor([[1.0, 3.0]])
    mse, nll = imitation_losses(mean, log_std, target)
    assert float(mse.detach()) == pytest.approx(1.0 + 4.0)
    want = 0.5 * 1.0 + (0.5 * 1.0 + math.log(2.0)) + math.log(2 * math.pi)
    assert float(nll.detach()) == pytest.approx(want)
    nll.backward()
    assert mean.grad is None or torch.all(mean.grad == 0)
    assert log_std.grad is not None


@pytest.mark.parametrize(
    ("policy", "ratio"), [("mlp", 0.5), pytest.param("bwm", 0.8, marks=pytest.mark.slow)]
)
def test_dagger_learns_a_scripted_teacher(tmp_path, policy, ratio):
    cfg = _cfg(
        tmp_path,
        policy=policy,
        num_envs=32,
        iterations=30,
        save_interval=30,
        num_epochs=8,
        num_minibatches=1,
        learning_rate=2e-3,
        final_learning_rate=2e-3,
        beta_start=0.5,
    )
    history = _runner(cfg).learn()
    mse = [h["loss/action_mse"] for h in history]
    assert sum(mse[-5:]) < ratio * sum(mse[:5])
    # beta fell to 0.5 * 0.8^29: the student drives, and its own states are labelled.
    assert history[-1]["distill/teacher_share"] < 0.05
    assert history[-1]["distill/on_policy_mse"] < ratio * mse[0]


def test_world_model_terms_are_trained_only_when_on(tmp_path):
    on = _runner(_cfg(tmp_path / "on")).learn()
    off = _runner(_cfg(tmp_path / "off", world_model_losses=False)).learn()
    assert all(h["loss/aux_total"] > 0 for h in on)
    assert all(h["loss/aux_total"] == 0 for h in off)
    assert all(h["loss/next_state"] > 0 for h in off)  # still measured, with weight 0


def test_resume_equals_an_uninterrupted_run(tmp_path):
    straight = _runner(_cfg(tmp_path / "a"))
    straight.learn()
    resumed = _runner(_cfg(tmp_path / "b", resume=tmp_path / "a" / "run" / "model_000002.pt"))
    assert resumed.iteration == 2 and resumed.samples == 2 * 8 * 12
    resumed.learn()
    assert resumed.iteration == 4
    assert torch.equal(_params(resumed), _params(straight))


def test_checkpoint_loads_in_eval_deploy_and_train(tmp_path):
    from bwm.deploy.checkpoint import load_bwm
    from bwm.eval.policy import load_eval_policy
    from bwm.train.config import TrainCfg
    from bwm.train.run import build_runner

    runner = _runner(_cfg(tmp_path, iterations=2))
    runner.learn()
    path = tmp_path / "run" / "latest.pt"
    policy = load_eval_policy(path, 8)
    obs = ToyEnv(8, seed=1).reset()
    action, _, _ = policy.act(as_observation(obs))
    with torch.no_grad():
        expected = runner.policy.model.step(
            obs["state"], obs["prev_action"], runner.policy.model.encode(obs["window"])
        )[0].action_mean
    torch.testing.assert_close(action, expected)
    assert isinstance(load_bwm(path), torch.nn.Module)
    shipped = ship_checkpoint(path, tmp_path / "shipped.pt")
    assert shipped.stat().st_size < path.stat().st_size
    torch.testing.assert_close(load_eval_policy(shipped, 8).act(as_observation(obs))[0], action)
    path = shipped  # fine-tuning starts from the shipped file
    # Fine-tuning takes the network from the checkpoint; the warm-up moves the critic only.
    cfg = TrainCfg(
        num_envs=8,
        iterations=2,
        out_dir=tmp_path / "ft",
        init_from=path,
        critic_warmup_iterations=2,
        num_threads=1,
        progress=False,
    )
    ft = build_runner(cfg, env=ToyEnv(8, seed=0))
    assert ft.cfg.model == SMALL
    assert torch.equal(_params(ft), _params(runner))
    ft.learn()
    for name, p in ft.policy.named_parameters():
        before = dict(runner.policy.named_parameters())[name]
        assert torch.equal(p, before) != name.startswith("critic."), name


def test_a_half_precision_shipped_student_acts_as_the_float32_one(tmp_path):
    from bwm.checkpoint import load_checkpoint, load_network
    from bwm.eval.policy import load_eval_policy

    runner = _runner(_cfg(tmp_path, iterations=1))
    runner.learn()
    path = tmp_path / "run" / "latest.pt"
    full = ship_checkpoint(path, tmp_path / "full.pt")
    half = ship_checkpoint(path, tmp_path / "half.pt", half=True)
    assert half.stat().st_size < 0.6 * full.stat().st_size
    weights, stored = load_checkpoint(full)["policy"], load_checkpoint(half)["policy"]
    for name, value in stored.items():
        is_stat = name.rsplit(".", 2)[-2].endswith("normalizer")
        if is_stat or weights[name].dtype != torch.float32:
            assert torch.equal(value, weights[name]), name  # statistics keep their precision
        else:
            assert value.dtype == torch.float16, name
            torch.testing.assert_close(value.float(), weights[name], rtol=1e-3, atol=1e-4)
    assert any(n.endswith("state_normalizer.count") for n in stored)
    obs = as_observation(ToyEnv(8, seed=1).reset())
    assert {p.dtype for p in load_network(half)[1].parameters()} == {torch.float32}
    policy = load_eval_policy(half, 8)
    expected = load_eval_policy(full, 8).act(obs)[0]
    torch.testing.assert_close(policy.act(obs)[0], expected, rtol=0, atol=2e-2)


def test_fine_tuning_can_restart_the_action_noise(tmp_path):
    from bwm.train.config import TrainCfg
    from bwm.train.run import build_runner

    runner = _runner(_cfg(tmp_path, iterations=1))
    runner.learn()
    path = tmp_path / "run" / "latest.pt"
    kw = dict(num_envs=8, iterations=1, init_from=path, num_threads=1, progress=False)
    kept = build_runner(TrainCfg(out_dir=tmp_path / "a", **kw), env=ToyEnv(8, seed=0))
    assert torch.equal(kept.policy.action_log_std, runner.policy.action_log_std)
    cfg = TrainCfg(out_dir=tmp_path / "b", init_action_std=0.2, **kw)
    ft = build_runner(cfg, env=ToyEnv(8, seed=0))
    torch.testing.assert_close(ft.policy.action_log_std.exp(), torch.full((ACTION,), 0.2))
    with pytest.raises(ValueError, match="init_action_std"):
        TrainCfg(init_action_std=0.0)


def test_per_clip_teacher_is_the_one_with_the_higher_tracking_reward(g1):
    clip = standing_motion(g1, num_frames=80, wiggle_rad=0.0, yaw_rate_rad_s=0.0)
    env = TrackingEnv(EnvCfg(), [clip, clip], 2, seed=0)
    scores = score_teachers(env, [Constant("flail", 4.0), Constant("hold", 0.0)], 60)
    env.close()
    assert scores.shape == (2, 2)
    assert torch.all(scores[:, 1] > scores[:, 0])


def test_the_filter_as_an_affine_map_is_eq_4():
    gen = torch.Generator().manual_seed(0)
    z = torch.randn(6, 4, generator=gen)
    weights = torch.softmax(torch.randn(6, 3, generator=gen), -1)
    mu = torch.randn(6, 3, 4, generator=gen)
    log_sigma = 0.3 * torch.randn(6, 3, 4, generator=gen)
    z[0] = mu[0, 0]  # on a mode: inside every radius, passes unchanged
    res = retract(z, weights, mu, log_sigma, 1.5)
    assert res.fired.any() and not res.fired.all()
    ratio, offset = filter_as_affine(z, res.z, res.m2, res.fired, 1.5)
    torch.testing.assert_close(filtered_command(z, ratio, offset), res.z)
    assert torch.all(ratio[~res.fired] == 1) and torch.all(offset[~res.fired] == 0)
    i = int(res.fired.nonzero()[0])
    mu_k = mu[i, res.k[i]]
    want = mu_k + 1.5 / math.sqrt(float(res.m2[i])) * (z[i] - mu_k)  # Eq. (4) by hand
    torch.testing.assert_close(filtered_command(z[i], ratio[i], offset[i]), want)


def test_a_filtered_student_learns_the_commands_it_committed(tmp_path):
    runner = _runner(_cfg(tmp_path, filter_r_safe=0.5, beta_start=0.0))
    seg = runner.collect()
    fired = seg.data["fired"]
    assert fired.any() and torch.all(seg.data["filter_ratio"][fired] < 1)
    data, prefix = seg.select(torch.arange(runner.cfg.num_envs))
    with torch.no_grad():
        ev = runner.policy.evaluate(data, prefix)
    # The update recomputes the controller that acted: the retracted commands, not the raw.
    torch.testing.assert_close(ev.mean, data["mean"], atol=1e-5, rtol=1e-5)
    data.pop("filter_ratio"), data.pop("filter_offset")
    with torch.no_grad():
        raw = runner.policy.evaluate(data, prefix)
    assert not torch.allclose(raw.mean, data["mean"], atol=1e-4)
    runner.update(seg)  # and learns from them


def test_unfiltered_students_store_no_filter_and_mlps_cannot_filter(tmp_path):
    assert "filter_ratio" not in _runner(_cfg(tmp_path)).collect().data
    with pytest.raises(ValueError, match="MLP"):
        _cfg(tmp_path, policy="mlp", filter_r_safe=3.0)
    with pytest.raises(ValueError, match="filter_r_safe"):
        _cfg(tmp_path, filter_r_safe=-1.0)
