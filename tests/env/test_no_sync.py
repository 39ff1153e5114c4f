"""A training step never waits for the device: no data-dependent torch op in steady state.

Data-dependent ops (`.item()`, `nonzero`, boolean indexing, `unique`) make the host wait for a
GPU; counted with a dispatch mode over 50 steps in which pushes, wrenches, mask redraws, resets
(fallen and terrain ones included) all happen, on both backends (warp on its CPU device).
MuJoCo C may skip the work of a step where nothing is due, as it reads every mask on the host
anyway (`Sim.may_write`); Warp never does, so its run is the path a GPU step takes.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch
from tests.sync_count import CountSyncs

from bwm.env.config import EnvCfg, FallenCfg, ObservationCfg, RandomizationCfg, TerminationCfg
from bwm.env.env import TrackingEnv

CFG = EnvCfg(
    fallen=FallenCfg(fraction=0.5, bank_size=4),
    randomization=dataclasses.replace(
        RandomizationCfg(), push_interval_s=(0.06, 0.1), wrench_interval_s=(0.06, 0.1)
    ),
    observations=dataclasses.replace(ObservationCfg(), mask_interval_s=(0.06, 0.1)),
    terminations=TerminationCfg(max_episode_s=0.3),  # resets every 15 steps at the latest
)
N = 6


def test_counter_sees_a_sync():
    """The counter is not blind: `.item()` and boolean indexing are caught."""
    x = torch.arange(4.0)
    with CountSyncs() as c:
        x.sum().item()
        _ = x[x > 1]
    assert c.counts == {"_local_scalar_dense": 1, "bool_index": 1}


@pytest.mark.parametrize("backend", ["mujoco", "warp"])
def test_steady_state_step_has_no_data_dependent_op(backend, flat_motion, step_clip):
    if backend == "warp":
        pytest.importorskip("mujoco_warp")
    env = TrackingEnv(CFG, [flat_motion, step_clip], N, sim=backend, device="cpu", seed=3)
    env.reset()
    action = torch.zeros(N, env.robot.num_joints)
    for _ in range(5):
        env.step(action)
    pushes, wrenches, masks, dones, fallen, clips = [], [], [], [], [], []
    with CountSyncs() as counter:
        for _ in range(50):
            timers = [t.clone() for t in (env.events.push_timer, env.events.wrench_timer)]
            mask_timer = env.events.mask_timer.clone()
            _, _, done, _ = env.step(action)
            pushes.append(env.events.push_timer > timers[0])  # the timer was redrawn: it fired
            wrenches.append(env.events.wrench_timer > timers[1])
            masks.append(env.events.mask_timer > mask_timer)
            dones.append(done)
            fallen.append(env.fallen_start & env.episode_start)
            clips.append(env.clip.clone())
    assert counter.counts == {}, f"data-dependent ops in 50 steps: {counter.counts}"
    for name, fired in [("push", pushes), ("wrench", wrenches), ("mask", masks)]:
        assert torch.stack(fired).sum() >= N, f"too few {name} events to test"
    assert torch.stack(dones).sum() >= N and torch.stack(fallen).any()
    assert (torch.stack(clips) == 1).any()  # some episodes played the terrain clip
    env.close()
