"""The expert's privileged input, path rewards and path termination, against hand values."""

from __future__ import annotations

import math

import pytest
import torch

from bwm.env.config import EnvCfg, FallenCfg
from bwm.env.expert_env import ExpertEnv, ExpertEnvCfg
from bwm.env.expert_obs import (
    PATH_FEATURES,
    heading_yaw,
    path_errors,
    path_features,
    path_rewards,
    push_history,
    world_to_heading,
)
from bwm.tmath import quat_to_mat, yaw_quat


def _yaw_mat(yaw: float) -> torch.Tensor:
    return quat_to_mat(yaw_quat(torch.tensor([yaw])))


def test_heading_of_a_turned_and_tilted_root():
    # Yawed 90 degrees, then pitched: the heading is still 90 degrees.
    c, s = math.cos(0.3), math.sin(0.3)
    pitch = torch.tensor([[[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]])
    m = _yaw_mat(math.pi / 2) @ pitch
    assert heading_yaw(m).item() == pytest.approx(math.pi / 2, abs=1e-6)


def test_path_features_by_hand():
    # The robot faces +y (yaw 90 deg) at the origin, walking +y at 1 m/s and turning at
    # 0.5 rad/s; the reference is 2 m ahead of it (+y) and 1 m to its right (+x), at 1.5 m/s +y.
    m = _yaw_mat(math.pi / 2)
    feat = path_features(
        torch.zeros(1, 3),
        m,
        torch.tensor([[0.0, 1.0, 0.0]]),
        torch.tensor([[0.0, 0.0, 0.5]]),
        torch.tensor([[1.0, 2.0, 0.1]]),
        torch.tensor([[0.0, 1.5, 0.0]]),
    )
    want = torch.tensor(
        [[1.0, 0.0, 0.0, 0.0, 0.0, 0.5, 2.0, -1.0, 0.1, 0.5, 0.0, 0.0]]  # ahead 2, right -1
    )
    assert feat.shape == (1, PATH_FEATURES)
    torch.testing.assert_close(feat, want, atol=1e-6, rtol=0)


def test_world_to_heading_is_batched_like_looped():
    g = torch.Generator().manual_seed(0)
    v, yaw = torch.randn(5, 3, generator=g), torch.randn(5, generator=g)
    looped = torch.cat([world_to_heading(v[i : i + 1], yaw[i : i + 1]) for i in range(5)])
    torch.testing.assert_close(world_to_heading(v, yaw), looped)
    # The inverse turn brings it back.
    back = world_to_heading(world_to_heading(v, yaw), -yaw)
    torch.testing.assert_close(back, v, atol=1e-6, rtol=0)


def test_push_history_newest_first():
    h = torch.arange(2 * 3 * 2, dtype=torch.float32).reshape(2, 3, 2)
    out = push_history(h, torch.full((2, 2), -1.0))
    assert out[:, 0].eq(-1).all()
    torch.testing.assert_close(out[:, 1:], h[:, :2])


def test_path_errors_and_rewards_by_hand():
    pos, vel = path_errors(
        torch.tensor([[0.0, 0.0, 0.8]]),
        torch.tensor([[0.2, 0.0, 0.3]]),
        torch.tensor([[3.0, 4.0, 0.7]]),  # 5 m away horizontally; z ignored
        torch.tensor([[1.0, 0.6, 0.0]]),  # velocity error (0.8, 0.6): 1 m/s
    )
    assert pos.item() == pytest.approx(5.0) and vel.item() == pytest.approx(1.0)
    r = path_rewards(pos, vel, pos_sigma_m=2.0, vel_sigma_m_s=0.5)
    assert r["path_pos"].item() == pytest.approx(math.exp(-25 / 4))
    assert r["path_vel"].item() == pytest.approx(math.exp(-4.0))
    assert r["path_pos_linear"].item() == pytest.approx(5.0)


def test_bad_expert_config():
    with pytest.raises(ValueError):
        ExpertEnvCfg(speeds=(0.5, 0.75))
    with pytest.raises(ValueError):
        ExpertEnvCfg(history_steps=0)


@pytest.fixture(scope="module")
def expert_env(flat_motion):
    cfg = EnvCfg(fallen=FallenCfg(fraction=0.0, bank_size=6))
    x = ExpertEnvCfg(path_limit_m=0.15)  # reset noise moves the root up to 7 cm
    env = ExpertEnv(cfg, x, [flat_motion, flat_motion], clip_speeds=[0.5, 1.0], num_envs=3, seed=0)
    yield env
    env.close()


def test_privileged_observation_and_path_termination(expert_env, g1):
    env = expert_env
    obs = env.reset()
    p = env.expert.privileged_dim
    assert obs["privileged"].shape == (3, p)
    # A fresh episode has only its first step in the history.
    assert obs["privileged"][:, PATH_FEATURES:].eq(0).all()
    assert obs["critic"].shape[-1] == env.reset()["critic"].shape[-1]
    torch.testing.assert_close(obs["critic"][:, -p:], obs["privileged"])
    # The robot is put 0.3 m beside the reference in env 0 (limit 0.15 m): the path term
    # ends its episode.
    ids = torch.arange(3)
    env.set_motion(ids, torch.zeros(3, dtype=torch.long), torch.zeros(3, dtype=torch.long))
    qpos, qvel = env.sim.qpos.clone(), env.sim.qvel.clone()
    qpos[0, 1] += 0.3
    env.sim.set_state(torch.tensor([True, False, False]), qpos, qvel)
    _, _, done, info = env.step(torch.zeros(3, g1.num_joints))
    assert info["terminations"]["path"].tolist() == [True, False, False]
    assert info["path_error_m"][0].item() == pytest.approx(0.3, abs=0.03)
    x, dt = env.expert, env.cfg.scene.control_dt_s
    want = x.path_linear_weight * dt * info["path_error_m"]
    torch.testing.assert_close(info["reward_terms"]["path_pos_linear"], want)
    assert done[0] and info["terminated"][0]
    # Widening the limit: no path termination.
    env.set_path_limit(10.0)
    env.set_motion(ids, torch.zeros(3, dtype=torch.long), torch.zeros(3, dtype=torch.long))
    qpos = env.sim.qpos.clone()
    qpos[0, 1] += 0.3
    env.sim.set_state(torch.tensor([True, False, False]), qpos, env.sim.qvel.clone())
    _, _, _, info = env.step(torch.zeros(3, g1.num_joints))
    assert not info["terminations"]["path"].any()
    env.set_path_limit(0.15)


def test_speed_ceiling_restricts_sampling(expert_env):
    env = expert_env
    env.set_max_speed(0.5)
    assert env.sampler.weights.tolist() == [1.0, 0.0]
    env.set_max_speed(1.0)
    assert env.sampler.weights.tolist() == [0.5, 0.5]


def test_cached_states_equal_fresh_ones(expert_env, g1):
    env = expert_env
    env.reset()
    for _ in range(3):  # auto-resets included: the path limit ends some episodes
        env.step(0.3 * torch.ones(3, g1.num_joints))
        fresh_robot, fresh_ref = env._robot_state(), _fresh_reference(env)
        torch.testing.assert_close(env.robot_state().body_pos_w, fresh_robot.body_pos_w)
        torch.testing.assert_close(env.robot_state().joint_vel, fresh_robot.joint_vel)
        torch.testing.assert_close(env.reference_state().body_pos_w, fresh_ref.body_pos_w)


def _fresh_reference(env):
    return env.lib.state(env.lib.global_frames(env.clip, env.frame))
