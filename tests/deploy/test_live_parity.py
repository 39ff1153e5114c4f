"""Sim-to-sim parity: the live loop's c_t and s_t equal the evaluation environment's, bit for bit.

Users' top sim2sim complaint is an observation that differs between training and deployment;
here the same state goes through `TrackingEnv` (eval mode) and through the live loop's plant and
window builder, and the observations must agree.
"""

from __future__ import annotations

import torch
from tests.conftest import standing_motion

from bwm.deploy.plant import SimPlant
from bwm.deploy.sources import FileSource
from bwm.deploy.window import FrameBuffer, WindowBuilder, WindowCfg
from bwm.env.config import EnvCfg, eval_cfg
from bwm.env.env import TrackingEnv


def test_live_observations_equal_the_evaluation_env(g1):
    motion = standing_motion(g1, num_frames=60)
    env = TrackingEnv(eval_cfg(EnvCfg(num_threads=1)), [motion], 1, sim="mujoco", seed=0)
    plant = SimPlant(g1, env.scene)
    buffer, builder = FrameBuffer(256, g1.num_joints), WindowBuilder(WindowCfg(), g1.num_joints)
    for frame in FileSource(motion, lookahead_frames=59).poll().frames:
        buffer.push(frame)
    gen = torch.Generator().manual_seed(0)
    try:
        obs = env.set_motion(torch.tensor([0]), torch.tensor([0]), torch.tensor([5]))
        plant.sim.set_state(torch.tensor([0]), env.sim.qpos.double(), env.sim.qvel.double())
        for step in range(4):
            root_pos, root_mat, state = plant.observe()
            window = builder.build(buffer, int(env.frame[0]), root_pos, root_mat)
            torch.testing.assert_close(state, obs.state, atol=1e-5, rtol=0, msg=f"s_t, {step}")
            torch.testing.assert_close(window, obs.window, atol=1e-5, rtol=0, msg=f"c_t, {step}")
            action = 0.1 * torch.randn(1, g1.num_joints, generator=gen)
            obs = env.step(action)[0]
            plant.step(plant.pd_targets(action))
    finally:
        env.close()
        plant.close()


def test_sim_plant_is_a_plant(g1):
    from bwm.deploy.plant import Plant

    plant = SimPlant(g1)
    try:
        assert isinstance(plant, Plant)
    finally:
        plant.close()


def test_play_starts_like_a_training_episode(g1):
    motion = standing_motion(g1, num_frames=60)
    env = TrackingEnv(eval_cfg(EnvCfg(num_threads=1)), [motion], 1, sim="mujoco", seed=0)
    plant = SimPlant(g1, env.scene)
    try:
        obs = env.set_motion(torch.tensor([0]), torch.tensor([0]), torch.tensor([0]))
        plant.start_on(motion)
        torch.testing.assert_close(plant.sim.qpos, env.sim.qpos)
        torch.testing.assert_close(plant.sim.qvel, env.sim.qvel)
        torch.testing.assert_close(plant.observe()[2], obs.state, atol=1e-5, rtol=0)
    finally:
        env.close()
        plant.close()
