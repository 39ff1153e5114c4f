import mujoco
import numpy as np

from bwm.sim.kinematics import SceneKinematics
from bwm.sim.protocol import scene_info
from bwm.sim.scene import PARK_Z_M


def test_scene_options_and_slots(scene):
    m = scene.model
    assert m.opt.timestep == 0.005
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert (m.opt.iterations, m.opt.ls_iterations) == (10, 20)
    assert len(scene.box_geom_ids) == 16 == len(set(scene.box_mocap_ids))
    assert np.all(m.body_pos[m.geom_bodyid[scene.box_geom_ids], 2] == PARK_Z_M)
    # Box slots are welded to the world: no box-floor or box-box contacts.
    assert np.all(m.body_weldid[m.geom_bodyid[scene.box_geom_ids]] == 0)
    assert len(scene.robot_geom_ids) == 33
    assert np.all(m.geom_priority[scene.robot_geom_ids] == 1)


def test_scene_info_indices_match_names(scene, g1):
    info = scene_info(scene)
    m = scene.model
    for name, adr in zip(g1.joint_names, info.joint_qpos_adr, strict=True):
        assert m.jnt_qposadr[m.joint(name).id] == adr
    assert info.body_names[info.root_body_id] == g1.root_body
    assert info.sensor_slices["torso_acc"].stop - info.sensor_slices["torso_acc"].start == 3


def test_place_on_ground_touches_without_penetration(scene, g1, rng):
    kin = SceneKinematics(scene)
    q = scene.qpos(
        np.array([[0, 0, 2.0]]), np.array([[1.0, 0, 0, 0]]), g1.default_joint_pos_rad[None]
    )[0]
    placed = kin.place_on_ground(q)
    assert abs(kin.lowest_point_z(placed)) < 1e-9
    assert kin.max_penetration_m(placed) < 1e-6


def test_make_sim_backends_follow_the_protocol(scene):
    import pytest

    from bwm.sim import Sim, make_sim

    sim = make_sim(scene.robot, 2, backend="mujoco", scene=scene)
    assert isinstance(sim, Sim)
    assert sim.xmat.shape == (2, scene.model.nbody, 3, 3) and sim.qpos.dtype.is_floating_point
    sim.close()
    with pytest.raises(ValueError, match="unknown sim backend"):
        make_sim(scene.robot, 1, backend="bullet", scene=scene)
