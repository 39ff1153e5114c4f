"""Fixtures of the live-control tests: a small untrained BWM, a plant, a checkpoint, a clip."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from tests.conftest import standing_motion
from tests.small_model import SMALL as _SMALL

from bwm.model import BehaviorWorldModel, ModelCfg

SMALL = dataclasses.replace(
    _SMALL, num_layers=1, attn_window=ModelCfg().attn_window, critic_hidden=(32,)
)
"""Timing and plumbing need no skill: the smallest network keeps the tests fast."""


@pytest.fixture(scope="session")
def small_model() -> BehaviorWorldModel:
    torch.manual_seed(0)
    return BehaviorWorldModel(SMALL).eval()


@pytest.fixture
def plant(g1):
    from bwm.deploy.plant import SimPlant

    p = SimPlant(g1)
    yield p
    p.close()


@pytest.fixture(scope="session")
def checkpoint_path(tmp_path_factory, small_model):
    """A checkpoint in `bwm train`'s layout: the actor-critic's state, the train config."""
    from bwm.checkpoint import save_checkpoint
    from bwm.train.config import TrainCfg
    from bwm.train.factory import build_policy

    path = tmp_path_factory.mktemp("ckpt") / "small.pt"
    cfg = TrainCfg(policy="bwm", num_envs=4, model=small_model.cfg)
    policy = build_policy(cfg, critic_dim=16)
    policy.model.load_state_dict(small_model.state_dict())
    save_checkpoint(path, {"policy": policy.state_dict(), "train_cfg": cfg})
    return path


@pytest.fixture(scope="session")
def standing_file(tmp_path_factory, g1, g1_model):
    """A 2 s kinematic clip written as a bwm .npz."""
    from bwm.motion.io import write_motion

    path = tmp_path_factory.mktemp("motion") / "standing.npz"
    write_motion(path, standing_motion(g1, num_frames=100), g1_model)
    return path


@pytest.fixture
def one_thread():
    """Torch on one thread, as the deployed loop runs (batch 1 gains nothing from more)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def connect_when_listening():
    """`connect(port, timeout_s)`: a WebSocket client once a server started elsewhere listens."""
    import time

    from websockets.sync.client import connect

    def wait(port: int, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                return connect(f"ws://127.0.0.1:{port}")
            except OSError:
                assert time.monotonic() < deadline, "serve did not listen"
                time.sleep(0.05)

    return wait
