"""What `benchmarks/gpu_check.sh` checks on a GPU: graph capture, a step that never waits,
warp-vs-MuJoCo-C parity, two training iterations end to end and their resume.

The device is `cuda` unless `BWM_GPU_CHECK_DEVICE` names another (`gpu_check.sh --cpu` sets
`cpu`: Warp's CPU device at toy sizes, so the script's steps are tested without a GPU).
"""

from __future__ import annotations

import dataclasses
import os

import pytest
import torch
from tests.conftest import standing_motion
from tests.small_model import SMALL
from tests.sync_count import CountSyncs

from bwm.env.config import EnvCfg, FallenCfg, ObservationCfg, RandomizationCfg, eval_cfg
from bwm.env.env import TrackingEnv
from bwm.train.config import PPOCfg, TrainCfg
from bwm.train.run import build_runner

pytestmark = pytest.mark.gpu
DEVICE = os.environ.get("BWM_GPU_CHECK_DEVICE", "cuda")
CUDA = DEVICE.startswith("cuda")
N = 64 if CUDA else 4
EVENTS = EnvCfg(
    fallen=FallenCfg(fraction=0.5, bank_size=4),
    randomization=dataclasses.replace(
        RandomizationCfg(), push_interval_s=(0.06, 0.1), wrench_interval_s=(0.06, 0.1)
    ),
    observations=dataclasses.replace(ObservationCfg(), mask_interval_s=(0.06, 0.1)),
)


@pytest.fixture(scope="module", autouse=True)
def _device():
    pytest.importorskip("mujoco_warp")
    if CUDA and not torch.cuda.is_available():
        pytest.skip("no CUDA device")


@pytest.fixture(scope="module")
def motions(g1):
    return [standing_motion(g1, num_frames=150), standing_motion(g1, num_frames=80)]


def test_step_is_one_graph_launch_and_never_waits(motions):
    env = TrackingEnv(EVENTS, motions, N, sim="warp", device=DEVICE, seed=0)
    assert (env.sim._graph is not None) == CUDA
    env.reset()
    action = torch.zeros(N, 29, device=DEVICE)
    for _ in range(5):
        env.step(action)
    with CountSyncs() as counter:
        if CUDA:
            torch.cuda.set_sync_debug_mode("error")  # any host synchronisation raises
        try:
            for _ in range(30):
                obs, reward, *_ = env.step(action)
        finally:
            if CUDA:
                torch.cuda.set_sync_debug_mode(0)
    assert counter.counts == {}
    assert obs.window.device.type == torch.device(DEVICE).type and torch.isfinite(reward).all()
    env.close()


def test_warp_matches_mujoco_c(motions):
    """Both backends from the same reference start, same actions: the same bodies to 1 cm."""
    envs = [
        TrackingEnv(eval_cfg(), motions[:1], 2, sim=sim, device=dev, seed=0)
        for sim, dev in (("warp", DEVICE), ("mujoco", "cpu"))
    ]
    for env in envs:
        env.set_motion(torch.arange(2), torch.zeros(2, dtype=torch.long), torch.tensor([0, 20]))
    for _ in range(25):
        infos = [env.step(torch.zeros(2, 29, device=env.device))[3] for env in envs]
    warp, mj = (i["robot_body_pos_w"].cpu() for i in infos)
    assert (warp - mj).abs().max() < 1e-2
    for env in envs:
        env.close()


def test_two_iterations_end_to_end_and_resume(tmp_path, motions):
    cfg = TrainCfg(
        sim="warp",
        device=DEVICE,
        num_envs=N,
        iterations=2,
        save_interval=1,
        model=SMALL,
        out_dir=tmp_path / "run",
        progress=False,
        ppo=PPOCfg(num_steps_per_env=8, num_epochs=1, num_minibatches=2),
    )
    straight = build_runner(cfg, corpus=motions)
    history = straight.learn()
    straight.env.close()
    assert len(history) == 2 and all(
        torch.isfinite(torch.tensor(h["reward/total"])) for h in history
    )
    resumed_cfg = dataclasses.replace(
        cfg, out_dir=tmp_path / "again", resume=tmp_path / "run" / "model_000001.pt"
    )
    resumed = build_runner(resumed_cfg, corpus=motions)
    assert resumed.iteration == 1
    resumed.learn()
    resumed.env.close()
    a = torch.cat([p.detach().flatten() for p in straight.policy.parameters()])
    b = torch.cat([p.detach().flatten() for p in resumed.policy.parameters()])
    if CUDA:  # GPU kernels need not be bit-reproducible run to run
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-4)
    else:
        assert torch.equal(a, b)
