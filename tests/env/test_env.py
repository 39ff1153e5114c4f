"""TrackingEnv end to end: shapes, info keys, evaluation mode, resets, the warp backend."""

import pytest
import torch

from bwm.env.config import eval_cfg
from bwm.env.env import TrackingEnv
from bwm.observations import BLOCK_IV, FRAME_DIM

N_EVAL, J, B = 4, 29, 14


def _frames(window):
    return window.reshape(window.shape[0], -1, FRAME_DIM)


def test_shapes_and_info(eval_env):
    obs = eval_env.reset()
    assert obs.window.shape == (N_EVAL, 440) and obs.state.shape == (N_EVAL, 67)
    assert obs.prev_action.shape == (N_EVAL, J) and obs.critic.shape == (N_EVAL, 1542)
    assert obs.episode_start.all()
    obs, reward, done, info = eval_env.step(torch.zeros(N_EVAL, J))
    assert reward.shape == done.shape == (N_EVAL,) and not obs.episode_start.any()
    for key in ("robot_body_pos_w", "ref_body_pos_w"):
        assert info[key].shape == (N_EVAL, B, 3)
    for key in ("robot_root_pos_w", "ref_root_pos_w", "robot_root_lin_vel_w", "ref_root_lin_vel_w"):
        assert info[key].shape == (N_EVAL, 3)
    assert info["robot_joint_pos"].shape == (N_EVAL, J)
    assert set(info["reward_terms"]) == set(info["reward_raw"]) and len(info["reward_terms"]) == 14
    assert set(info["terminations"]) == {"anchor_height", "anchor_tilt", "end_effector_height"}
    assert info["fallen_start"].dtype == torch.bool
    torch.testing.assert_close(reward, torch.stack(list(info["reward_terms"].values())).sum(0))


def test_eval_mode_zeroes_block_iv_and_adds_no_noise(eval_env):
    eval_env.set_motion(
        torch.arange(N_EVAL), torch.tensor([0, 0, 1, 1]), torch.tensor([0, 30, 0, 50])
    )
    for _ in range(5):
        obs, *_ = eval_env.step(torch.zeros(N_EVAL, J))
        assert torch.all(_frames(obs.window)[:, :, BLOCK_IV] == 0)
    # Noise free: the window's joint block is the reference exactly.
    local = eval_env.frame[:, None] + 1 + torch.arange(10)
    ref = eval_env.lib.joint_pos[eval_env.lib.global_frames(eval_env.clip, local)]
    torch.testing.assert_close(_frames(obs.window)[:, :, :J], ref)


def test_eval_plays_to_the_end_without_resets(eval_env):
    clip = 0
    last = int(eval_env.lib.clip_len[clip]) - 1
    eval_env.set_motion(
        torch.arange(N_EVAL), torch.full((N_EVAL,), clip), torch.full((N_EVAL,), last - 3)
    )
    for _ in range(6):
        _, _, done, info = eval_env.step(torch.zeros(N_EVAL, J))
    assert done.all() and info["time_out"].all() and not info["terminated"].any()
    assert torch.all(eval_env.frame == last + 3)  # nothing reset the envs


def test_training_noise_mask_and_auto_reset(train_env):
    obs = train_env.reset()
    visible_seen, hidden_seen = False, False
    for _ in range(30):
        obs, _, done, _ = train_env.step(torch.zeros(6, J))
        block = _frames(obs.window)[:, :, BLOCK_IV]
        hidden = (block == 0).all(-1).all(-1)
        hidden_seen |= bool(hidden.any())
        visible_seen |= bool((~hidden).any())
        assert torch.all(obs.episode_start == done)
    assert hidden_seen
    local = train_env.frame[:, None] + 1 + torch.arange(10)
    ref = train_env.lib.joint_pos[train_env.lib.global_frames(train_env.clip, local)]
    noise = _frames(obs.window)[:, :, :J] - ref
    assert noise.abs().max() <= 0.05 + 1e-5 and noise.abs().max() > 0.01


def test_warp_backend_env(flat_motion):
    pytest.importorskip("mujoco_warp")
    env = TrackingEnv(eval_cfg(), [flat_motion], 2, sim="warp", device="cpu", seed=0)
    obs = env.reset()
    obs, reward, _done, info = env.step(torch.zeros(2, J))
    assert obs.window.shape == (2, 440) and torch.isfinite(reward).all()
    assert info["reward_raw"]["anchor_pos"].min() > 0.9


@pytest.mark.samples
def test_sample_corpus_runs(samples):
    with pytest.warns(UserWarning, match="non-box terrain"):
        env = TrackingEnv(eval_cfg(), samples, 2, sim="mujoco", seed=0)
    assert env.lib.num_clips == 20
    env.reset()
    for _ in range(3):
        obs, reward, _done, _info = env.step(torch.zeros(2, J))
    assert torch.isfinite(obs.critic).all() and torch.isfinite(reward).all()
    env.close()
