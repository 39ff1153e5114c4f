"""Fixtures for the environment tests: small clips (one on a hand-made box) and envs."""

from __future__ import annotations

import numpy as np
import pytest
from tests.conftest import standing_motion

from bwm.env.config import EnvCfg, FallenCfg, eval_cfg
from bwm.env.env import TrackingEnv
from bwm.env.sampling import ClipSpec
from bwm.terrain.box import Box, Terrain


@pytest.fixture(scope="session")
def flat_motion(g1):
    return standing_motion(g1, num_frames=150)


@pytest.fixture(scope="session")
def step_clip(g1):
    """A clip standing still on a 30 cm box (its terrain) with the root lifted accordingly."""
    m = standing_motion(g1, num_frames=100, wiggle_rad=0.05, yaw_rate_rad_s=0.0)
    root = np.array(m.root_pos_w)
    root[:, 2] += 0.30
    root[:, :2] = 0.0
    moved = type(m)(
        name="on_box",
        fps=m.fps,
        root_pos_w=root,
        root_quat_w=m.root_quat_w,
        joint_pos=m.joint_pos,
        joint_names=m.joint_names,
        source="test",
    )
    box = Box(np.array([0.0, 0.0, 0.15]), np.array([1.0, 0, 0, 0]), np.array([0.5, 0.5, 0.15]))
    return ClipSpec(moved, Terrain((box,)), "platform")


@pytest.fixture(scope="module")
def eval_env(flat_motion, step_clip):
    cfg = eval_cfg(EnvCfg(fallen=FallenCfg(bank_size=6)))
    env = TrackingEnv(cfg, [flat_motion, step_clip], 4, sim="mujoco", seed=0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def train_env(flat_motion, step_clip):
    cfg = EnvCfg(fallen=FallenCfg(fraction=0.5, bank_size=6))
    env = TrackingEnv(cfg, [flat_motion, step_clip], 6, sim="mujoco", seed=1)
    yield env
    env.close()
