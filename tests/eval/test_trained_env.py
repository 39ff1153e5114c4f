"""`bwm eval` plays each checkpoint in the scene it trained in, under the physics profile."""

from __future__ import annotations

import mujoco
import pytest
import torch
from tests.env import conftest as env_fixtures
from tests.run_checkpoint import run_cfg, write_checkpoint

from bwm.cli.eval_setup import policy_env_factory
from bwm.sim.scene import SceneCfg, eval_physics, training_physics

flat_motion = env_fixtures.flat_motion


def _played(make_env, motion):
    """Scene, physics step, floor friction, one control step's seconds, window shape."""
    env = make_env([motion], 1)
    obs = env.reset()
    m, d = env.sim.models[0], env.sim.datas[0]
    floor = m.geom_friction[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor"), 0]
    before = d.time
    env.step(torch.zeros(1, 29))
    seconds = pytest.approx(d.time - before)
    out = env.scene.cfg, m.opt.timestep, pytest.approx(float(floor)), seconds, obs.window.shape
    env.close()
    return out


def test_checkpoint_scene_under_both_profiles(tmp_path, flat_motion):
    # 8 steps of 2.5 ms: the corpus's 50 Hz, with a decimation and a friction of its own.
    trained = SceneCfg(timestep_s=0.0025, decimation=8, floor_friction=0.8, num_box_slots=8)
    path = str(write_checkpoint(tmp_path / "c.pt", run_cfg(trained, window_frames=9)))
    make, scene = policy_env_factory(path, "training", 0)
    assert scene == trained
    assert _played(make, flat_motion) == (trained, 0.0025, 0.8, 0.02, (1, 9 * 44))
    make, scene = policy_env_factory(path, "eval", 0)
    # The eval physics (1 ms steps, its own friction) at the trained 50 Hz, with 8 slots.
    assert (scene.timestep_s, scene.decimation, scene.num_box_slots) == (0.001, 20, 8)
    assert _played(make, flat_motion) == (scene, 0.001, 0.7, 0.02, (1, 9 * 44))


def test_peers_without_a_run_configuration_get_the_default_scene():
    assert policy_env_factory("hold", "eval", 0)[1] == eval_physics()
    assert policy_env_factory("hold", "training", 0)[1] == training_physics()
