"""A saved environment continues bit for bit: physics, events, resets and observations."""

from __future__ import annotations

import dataclasses
import io

import pytest
import torch

from bwm.env.config import EnvCfg, FallenCfg, ObservationCfg, RandomizationCfg
from bwm.env.env import TrackingEnv

# Events every few steps, so pushes, wrenches and mask redraws happen after the save.
CFG = EnvCfg(
    fallen=FallenCfg(fraction=0.5, bank_size=6),
    randomization=dataclasses.replace(
        RandomizationCfg(), push_interval_s=(0.1, 0.2), wrench_interval_s=(0.1, 0.2)
    ),
    observations=dataclasses.replace(ObservationCfg(), mask_interval_s=(0.1, 0.2)),
)


def _run(env: TrackingEnv, actions: list[torch.Tensor]) -> list[tuple]:
    out = []
    for a in actions:
        obs, reward, done, info = env.step(a)
        out.append((*dataclasses.astuple(obs), reward, done, info["episode_steps"]))
    return out


def test_saved_state_continues_bit_for_bit(flat_motion, step_clip):
    gen = torch.Generator().manual_seed(0)
    actions = [0.5 * torch.randn(4, 29, generator=gen) for _ in range(50)]
    first = TrackingEnv(CFG, [flat_motion, step_clip], 4, seed=2)
    first.reset()
    # Two envs stand on the clip's box: its slot sizes are part of the state.
    first.set_motion(torch.tensor([0, 1]), torch.tensor([1, 1]), torch.tensor([0, 0]))
    _run(first, actions[:10])
    buffer = io.BytesIO()
    torch.save(first.state_dict(), buffer)  # through serialization, as in a checkpoint
    expected = _run(first, actions[10:])
    second = TrackingEnv(CFG, [flat_motion, step_clip], 4, seed=2)
    buffer.seek(0)
    second.load_state_dict(torch.load(buffer, weights_only=False))
    got = _run(second, actions[10:])
    assert any(bool(step[-2].any()) for step in expected)  # episodes ended and were re-drawn
    for e, g in zip(expected, got, strict=True):
        for x, y in zip(e, g, strict=True):
            assert torch.equal(x, y)
    first.close()
    second.close()


def test_loading_into_a_different_env_says_what_differs(flat_motion, step_clip):
    env = TrackingEnv(CFG, [flat_motion], 2, seed=2)
    state = env.state_dict()
    other = TrackingEnv(CFG, [flat_motion], 3, seed=2)
    with pytest.raises(ValueError, match="--num-envs"):
        other.load_state_dict(state)
    env.close()
    other.close()
