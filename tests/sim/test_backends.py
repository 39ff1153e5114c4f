"""Both backends: a box slot holds a standing G1, other envs' boxes are invisible, parity."""

import numpy as np
import pytest
import torch
from tests.sim.helpers import BOX_TOP_M, box_arrays, standing_qpos

from bwm.sim import make_sim
from bwm.sim.kinematics import SceneKinematics

STEPS_2S = 100
STEPS_HALF_S = 25


def _start(sim, scene, box_env=0):
    n = sim.num_envs
    sim.set_boxes(torch.arange(n), *box_arrays(n, scene.cfg.num_box_slots, box_env))
    q = standing_qpos(scene).repeat(n, 1)
    q[box_env, 2] += BOX_TOP_M
    sim.set_state(torch.arange(n), q, torch.zeros(n, scene.model.nv))
    return torch.tensor(scene.robot.default_joint_pos_rad).repeat(n, 1)


def _run(sim, targets, steps):
    for _ in range(steps):
        sim.step(targets)
        yield sim.qpos.double().numpy()


@pytest.fixture(scope="module")
def warp_sim(scene):
    pytest.importorskip("mujoco_warp")
    sim = make_sim(scene.robot, 2, backend="warp", device="cpu", scene=scene)
    yield sim
    sim.close()


@pytest.fixture
def mujoco_sim(scene):
    sim = make_sim(scene.robot, 2, backend="mujoco", scene=scene)
    yield sim
    sim.close()


def _check_box_holds(sim, scene):
    kin = SceneKinematics(scene)
    targets = _start(sim, scene, box_env=0)
    feet = scene.body_ids(scene.robot.foot_bodies)
    lowest = [kin.lowest_point_z(q[0], feet) for q in _run(sim, targets, STEPS_2S)]
    assert min(lowest) > BOX_TOP_M - 0.01


def test_box_slot_holds_standing_robot_mujoco(mujoco_sim, scene):
    _check_box_holds(mujoco_sim, scene)


def test_box_slot_holds_standing_robot_warp(warp_sim, scene):
    _check_box_holds(warp_sim, scene)


def test_other_envs_box_has_no_effect(mujoco_sim, scene):
    """Env 1 stands on the floor where env 0 has its box: it moves exactly like a lone robot."""
    targets = _start(mujoco_sim, scene, box_env=0)
    batch = list(_run(mujoco_sim, targets, STEPS_HALF_S))
    lone = make_sim(scene.robot, 1, backend="mujoco", scene=scene)
    lone.set_state(torch.arange(1), standing_qpos(scene)[None], torch.zeros(1, scene.model.nv))
    alone = list(_run(lone, targets[:1], STEPS_HALF_S))
    np.testing.assert_array_equal(batch[-1][1], alone[-1][0])
    assert batch[-1][0, 2] > batch[-1][1, 2] + 0.25  # env 0 really is up on its box


def test_warp_matches_mujoco_after_half_second(warp_sim, mujoco_sim, scene):
    for sim in (warp_sim, mujoco_sim):
        targets = _start(sim, scene, box_env=1)
        for _ in range(STEPS_HALF_S):
            sim.step(targets)
    diff = (warp_sim.xpos - mujoco_sim.xpos)[:, 1:31].abs().max()
    assert diff < 1e-3


def test_external_wrench_and_model_fields(mujoco_sim, scene):
    targets = _start(mujoco_sim, scene, box_env=0)
    pelvis = torch.tensor([scene.root_body_id])
    force = torch.zeros(2, 1, 3)
    force[1, 0, 0] = 200.0
    mujoco_sim.set_external_wrench(torch.arange(2), pelvis, force, torch.zeros(2, 1, 3))
    mujoco_sim.step(targets)
    assert mujoco_sim.qvel[1, 0] > mujoco_sim.qvel[0, 0] + 0.05
    mujoco_sim.set_model_field(torch.tensor([1]), "body_mass", pelvis, torch.tensor([[7.0]]))
    assert mujoco_sim.models[1].body_mass[scene.root_body_id] == 7.0
    assert mujoco_sim.models[0].body_mass[scene.root_body_id] != 7.0
    with pytest.raises(ValueError):
        mujoco_sim.set_model_field(torch.tensor([0]), "geom_size", pelvis, torch.zeros(1, 1, 3))


def test_warp_other_envs_box_has_no_effect(warp_sim, mujoco_sim, scene):
    """On warp too, env 1 beside env 0's box moves like the boxless mujoco robot."""
    for sim in (warp_sim, mujoco_sim):
        sim.set_boxes(torch.arange(2), *box_arrays(2, scene.cfg.num_box_slots, 0))
        q = standing_qpos(scene).repeat(2, 1)
        sim.set_state(torch.arange(2), q, torch.zeros(2, scene.model.nv))
    lone_targets = torch.tensor(scene.robot.default_joint_pos_rad).repeat(2, 1)
    for _ in range(STEPS_HALF_S):
        for sim in (warp_sim, mujoco_sim):
            sim.step(lone_targets)
    # Env 0 starts inside its box and is thrown; env 1 must not notice.
    assert (warp_sim.xpos[1] - mujoco_sim.xpos[1]).abs().max() < 1e-3
    assert (warp_sim.xpos[0] - warp_sim.xpos[1]).abs().max() > 0.05


def test_warp_model_fields_per_world(warp_sim, scene):
    """Per-world mass and friction land in one world only and survive set_const."""
    pelvis = torch.tensor([scene.root_body_id])
    geoms = torch.as_tensor(scene.robot_geom_ids[:2])
    warp_sim.set_model_field(torch.tensor([1]), "body_mass", pelvis, torch.tensor([[7.5]]))
    friction = torch.tensor([[[0.4, 0.005, 0.0001]] * 2])
    warp_sim.set_model_field(torch.tensor([0]), "geom_friction", geoms, friction)
    warp_sim.recompute_constants()
    mass = torch.as_tensor(warp_sim._m.body_mass)[:, scene.root_body_id]
    assert mass[1].item() == pytest.approx(7.5) and mass[0].item() != pytest.approx(7.5)
    fr = torch.as_tensor(warp_sim._m.geom_friction)[:, geoms, 0]
    assert torch.allclose(fr[0], torch.tensor(0.4)) and not torch.allclose(fr[1], torch.tensor(0.4))


@pytest.mark.gpu
def test_cuda_graph_matches_mujoco(scene, mujoco_sim):
    """On a GPU the captured-graph step agrees with MuJoCo C like the Warp CPU path does."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    sim = make_sim(scene.robot, 2, backend="warp", device="cuda:0", scene=scene)
    assert sim._graph is not None
    for s in (sim, mujoco_sim):
        targets = _start(s, scene, box_env=1)
        for _ in range(STEPS_HALF_S):
            s.step(targets.to(s.device))
    diff = (sim.xpos.cpu() - mujoco_sim.xpos)[:, 1:31].abs().max()
    assert diff < 1e-3


@pytest.mark.parametrize("backend", ["mujoco", "warp"])
def test_saved_state_continues_bit_for_bit(scene, backend):
    if backend == "warp":
        pytest.importorskip("mujoco_warp")
    first, second = (make_sim(scene.robot, 2, backend=backend, scene=scene) for _ in range(2))
    targets = _start(first, scene, box_env=0)  # env 0 stands on a resized box slot
    gen = torch.Generator().manual_seed(0)
    moves = [targets + 0.2 * torch.randn(targets.shape, generator=gen) for _ in range(20)]
    for m in moves[:10]:
        first.step(m)
    second.load_state_dict(first.state_dict())
    for m in moves[10:]:
        first.step(m)
        second.step(m)
        for name in ("qpos", "qvel", "xpos", "xquat", "cvel", "sensordata"):
            assert torch.equal(getattr(first, name), getattr(second, name)), name
    first.close()
    second.close()


def test_may_write_reads_the_mask_only_on_mujoco(mujoco_sim, warp_sim):
    """MuJoCo C answers from the mask (read on the host); Warp never reads it."""
    none, one = torch.zeros(2, dtype=torch.bool), torch.tensor([False, True])
    assert mujoco_sim.may_write(none) is False and mujoco_sim.may_write(one) is True
    assert warp_sim.may_write(none) is True and warp_sim.may_write(one) is True
