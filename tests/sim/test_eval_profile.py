"""The evaluation profile's floor friction reaches the contacts; its action latency delays targets.

MuJoCo takes the larger friction of two colliding geoms unless their contact priorities differ:
each test sets the robot's friction on the other side of the floor's, so a max would fail it.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest
import torch
from tests.sim.helpers import BOX_TOP_M, box_arrays, standing_qpos

from bwm.sim import make_sim
from bwm.sim.scene import SceneCfg, eval_physics, on_profile, training_physics


def _stand(sim, box_env: int | None = None) -> torch.Tensor:
    """Both envs standing in the default pose, env `box_env` on a 30 cm box; the PD targets."""
    scene, n = sim.scene, sim.num_envs
    if box_env is not None:
        sim.set_boxes(torch.arange(n), *box_arrays(n, scene.cfg.num_box_slots, box_env))
    q = standing_qpos(scene).repeat(n, 1)
    if box_env is not None:
        q[box_env, 2] += BOX_TOP_M
    sim.set_state(torch.arange(n), q, torch.zeros(n, scene.model.nv))
    return torch.tensor(scene.robot.default_joint_pos_rad, dtype=torch.float32).repeat(n, 1)


def _ground_contacts(sim, i: int, ground: set[int]) -> list:
    """The live contacts of env `i` between a robot geom and a geom of `ground`."""
    robot = set(sim.scene.robot_geom_ids.tolist())
    d = sim.datas[i]
    return [
        c
        for c in d.contact[: d.ncon]
        if {int(c.geom1), int(c.geom2)} & robot and {int(c.geom1), int(c.geom2)} & ground
    ]


@pytest.mark.parametrize(
    ("cfg", "robot_mu", "expected_mu"),
    [
        (training_physics(), 0.5, 0.5),  # the robot's (randomized) friction, below the floor's
        (eval_physics(), 1.3, 0.7),  # the floor's, below the robot's
    ],
    ids=["training", "eval"],
)
def test_robot_ground_contacts_slide_at_the_profiles_friction(g1, cfg, robot_mu, expected_mu):
    sim = make_sim(g1, 2, scene_cfg=cfg, num_threads=1)
    m = sim.scene.model
    geoms = torch.as_tensor(sim.scene.robot_geom_ids)
    friction = torch.as_tensor(m.geom_friction[geoms.numpy()]).repeat(2, 1, 1)
    friction[..., 0] = robot_mu
    sim.set_model_field(torch.arange(2), "geom_friction", geoms, friction)
    targets = _stand(sim, box_env=1)
    for _ in range(5):
        sim.step(targets)
    floor, boxes = m.geom("floor").id, set(sim.scene.box_geom_ids.tolist())
    for i, ground in ((0, {floor}), (1, boxes)):
        contacts = _ground_contacts(sim, i, ground)
        assert len(contacts) >= 2  # both feet
        mu = np.array([c.friction for c in contacts])
        np.testing.assert_allclose(mu[:, :2], expected_mu)  # both sliding directions
        np.testing.assert_allclose(mu[:, 2:], [[0.005, 0.0001, 0.0001]] * len(mu))
        np.testing.assert_allclose([c.solref for c in contacts], [[0.02, 1.0]] * len(mu))
    assert cfg.floor_friction != robot_mu
    sim.close()


def _reference_steps(sim, m, d, targets: list[np.ndarray], counts: list[int]) -> None:
    """Each target of `targets` (J,) for its count of physics steps, with the sim's actuation."""
    for target, n in zip(targets, counts, strict=True):
        sim._hold_steps(m, d, target, n)


@pytest.mark.parametrize(
    "cfg",
    [eval_physics(), replace(training_physics(), action_latency_s=0.01)],
    ids=["eval-torque", "training-position"],
)
def test_a_target_reaches_the_motors_after_the_latency(g1, cfg):
    """Targets a then b: a at once (just after a teleport), then a for k steps, then b."""
    sim = make_sim(g1, 1, scene_cfg=cfg, num_threads=1)
    k, n = cfg.latency_steps, cfg.decimation
    assert 0 < k < n
    a = _stand(sim)
    b = a + 0.3 * torch.sin(torch.arange(g1.num_joints, dtype=torch.float32))
    m, d = copy.copy(sim.models[0]), copy.copy(sim.datas[0])  # the same state, stepped by hand
    sim.step(a)
    m_now, d_now = copy.copy(m), copy.copy(sim.datas[0])  # after a, for the undelayed b
    sim.step(b)
    ta, tb = a[0].double().numpy(), b[0].double().numpy()
    _reference_steps(sim, m, d, [ta, ta, tb], [n, k, n - k])
    np.testing.assert_array_equal(sim.datas[0].qpos, d.qpos)
    _reference_steps(sim, m_now, d_now, [tb], [n])
    assert np.abs(d_now.qpos - d.qpos).max() > 1e-4  # b at once would have moved it otherwise
    _stand(sim)  # a teleport: the next target applies at once
    m2, d2 = copy.copy(sim.models[0]), copy.copy(sim.datas[0])
    sim.step(b)
    _reference_steps(sim, m2, d2, [tb], [n])
    np.testing.assert_array_equal(sim.datas[0].qpos, d2.qpos)
    sim.close()


def test_the_held_target_survives_a_saved_state(g1):
    cfg = eval_physics()
    first = make_sim(g1, 1, scene_cfg=cfg, num_threads=1)
    second = make_sim(g1, 1, scene_cfg=cfg, num_threads=1)
    a = _stand(first)
    b = a + 0.2
    first.step(a)
    second.load_state_dict(first.state_dict())
    first.step(b)
    second.step(b)  # holds a for 5 ms, as `first` did, not b at once
    np.testing.assert_array_equal(first.datas[0].qpos, second.datas[0].qpos)
    first.close()
    second.close()


def test_the_eval_profile_leaves_the_training_range():
    train, ev = training_physics(), eval_physics()
    assert (train.contact_friction, train.action_latency_s) == ("robot", 0.0)
    assert (ev.contact_friction, ev.floor_friction) == ("ground", 0.7)
    assert ev.action_latency_s == pytest.approx(0.005) and ev.latency_steps == 5
    # The profile as it was before both fields, for older results.
    old = replace(ev, contact_friction="robot", action_latency_s=0.0)
    assert old.latency_steps == 0 and old.floor_friction == 0.7
    # A trained control period of 10 ms keeps the 5 ms latency (10 steps of 1 ms).
    assert on_profile(SceneCfg(decimation=2), "eval").latency_steps == 5


@pytest.mark.parametrize(
    ("fields", "match"),
    [
        ({"floor_friction": 0.0}, "floor_friction"),
        ({"floor_friction": -0.5}, "floor_friction"),
        ({"contact_friction": "floor"}, "contact_friction"),
        ({"action_latency_s": -0.005}, "action_latency_s"),
        ({"action_latency_s": 0.02}, "action_latency_s"),  # a whole control period
        ({"action_latency_s": 0.0075}, "action_latency_s"),  # 1.5 physics steps of 5 ms
    ],
)
def test_bad_profile_fields_are_refused(fields, match):
    with pytest.raises(ValueError, match=match):
        SceneCfg(**fields)


def test_a_latency_longer_than_a_trained_control_period_is_refused():
    with pytest.raises(ValueError, match="action_latency_s"):
        on_profile(SceneCfg(timestep_s=0.001, decimation=4), "eval")  # 4 ms control period


def test_warp_refuses_a_latency(g1):
    with pytest.raises(ValueError, match="no action latency"):
        make_sim(
            g1, 1, backend="warp", scene_cfg=replace(training_physics(), action_latency_s=0.01)
        )
