"""The evaluation physics profile: explicit PD torques at 1 kHz, elliptic cones, other friction."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
import torch

from bwm.sim import make_sim
from bwm.sim.scene import (
    PHYSICS_PROFILES,
    SceneCfg,
    SceneModel,
    eval_physics,
    on_profile,
    training_physics,
)


def test_profiles_differ_where_the_robot_differs_from_the_simulator():
    train, ev = training_physics(), eval_physics()
    assert ev.control_dt_s == pytest.approx(train.control_dt_s)  # 50 Hz control both
    assert 1.0 / ev.timestep_s >= 1000.0
    assert (ev.actuation, ev.cone) == ("torque", "elliptic")
    assert (train.actuation, train.cone) == ("position", "pyramidal")
    assert ev.floor_friction != train.floor_friction
    assert ev.solver_iterations > train.solver_iterations
    assert set(PHYSICS_PROFILES) == {"training", "eval"}
    with pytest.raises(ValueError, match="actuation or cone"):
        SceneCfg(cone="round")


def test_torque_scene_has_motors_limited_to_the_effort(g1):
    scene = SceneModel.build(g1, eval_physics())
    m, ids = scene.model, scene.actuator_ids
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    np.testing.assert_allclose(m.actuator_gainprm[ids, 0], 1.0)
    assert (m.actuator_biastype[ids] == mujoco.mjtBias.mjBIAS_NONE).all()
    np.testing.assert_allclose(m.actuator_biasprm[ids, :3], 0.0)
    np.testing.assert_allclose(m.actuator_ctrlrange[ids, 1], g1.effort_limit_nm)
    floor = m.geom("floor").id
    assert m.geom_friction[floor, 0] == pytest.approx(0.7)


def test_each_physics_step_applies_the_pd_law_of_its_own_state(g1):
    sim = make_sim(g1, 1, scene_cfg=eval_physics(), num_threads=1)
    m, d = sim.models[0], sim.datas[0]
    rng = np.random.default_rng(0)
    d.qvel[sim._jd] = rng.uniform(-2.0, 2.0, g1.num_joints)
    target = np.asarray(g1.default_joint_pos_rad) + rng.uniform(-0.5, 0.5, g1.num_joints)
    q0, qd0 = d.qpos[sim._jq].copy(), d.qvel[sim._jd].copy()
    sim._pd_steps(m, d, target, 1)
    expected = np.clip(
        g1.stiffness_nm_per_rad * (target - q0) - g1.damping_nms_per_rad * qd0,
        -g1.effort_limit_nm,
        g1.effort_limit_nm,
    )
    np.testing.assert_allclose(d.ctrl[sim._act], expected)
    np.testing.assert_allclose(d.actuator_force[sim._act], expected)  # the motor applies it
    assert (np.abs(expected) >= g1.effort_limit_nm - 1e-9).any()  # the clip was exercised
    sim.close()


def test_standing_on_both_profiles_is_alike_and_warp_refuses_torques(g1):
    """The default pose under either physics: the same slow fall forward (soft PD gains)."""
    heights = []
    for cfg in (training_physics(), eval_physics()):
        sim = make_sim(g1, 1, scene_cfg=cfg, num_threads=1)
        qpos = torch.as_tensor(sim.scene.model.qpos0.copy())[None]
        qpos[0, 2] = g1.default_root_height_m
        qpos[0, torch.as_tensor(sim.scene.joint_qpos_adr)] = torch.tensor(
            np.array(g1.default_joint_pos_rad)
        )
        sim.set_state(torch.tensor([0]), qpos, torch.zeros(1, sim.scene.model.nv))
        target = torch.tensor(np.array(g1.default_joint_pos_rad), dtype=torch.float32)[None]
        for _ in range(25):
            sim.step(target)
        heights.append(float(sim.qpos[0, 2]))
        sim.close()
    assert heights[0] == pytest.approx(heights[1], abs=0.02)
    with pytest.raises(ValueError, match="position actuators only"):
        make_sim(g1, 1, backend="warp", scene_cfg=eval_physics())


def test_a_profile_on_a_trained_scene_keeps_its_control_period_and_slots():
    trained = SceneCfg(decimation=2, floor_friction=0.8, num_box_slots=8, nconmax=120)
    assert on_profile(trained, "training") is trained
    ev = on_profile(trained, "eval")
    assert ev.decimation == 10 and ev.control_dt_s == pytest.approx(0.01)  # 10 x 1 ms
    assert (ev.num_box_slots, ev.nconmax, ev.njmax) == (8, 120, trained.njmax)
    # The physics is the profile's, friction included.
    assert dataclasses.replace(ev, decimation=20, num_box_slots=16, nconmax=96) == eval_physics()
    assert on_profile(SceneCfg(), "eval") == eval_physics()
    with pytest.raises(ValueError, match="whole number"):
        on_profile(SceneCfg(timestep_s=0.0015, decimation=1), "eval")
    with pytest.raises(ValueError, match="unknown physics profile"):
        on_profile(trained, "moon")
