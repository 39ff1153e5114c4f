"""The G1 record against mjlab's own constants and the compiled model."""

from __future__ import annotations

import dataclasses
import re

import mujoco
import numpy as np
import pytest

from bwm.errors import BwmInputError
from bwm.robots import get_robot, list_robots, register_robot
from bwm.robots.model import TORSO_ACC_SENSOR, RobotModel, build_spec


@pytest.fixture(scope="module")
def mjlab_g1():
    from mjlab.asset_zoo.robots.unitree_g1 import g1_constants

    return g1_constants


def _mjlab_value(mjlab_g1, joint: str, attr: str) -> float:
    hits = [
        getattr(a, attr)
        for a in mjlab_g1.G1_ARTICULATION.actuators
        if any(re.fullmatch(p, joint) for p in a.target_names_expr)
    ]
    assert len(hits) == 1, joint
    return hits[0]


@pytest.mark.parametrize(
    "attr,ours",
    [
        ("stiffness", "stiffness_nm_per_rad"),
        ("damping", "damping_nms_per_rad"),
        ("effort_limit", "effort_limit_nm"),
        ("armature", "armature_kgm2"),
    ],
)
def test_motor_constants_match_mjlab(g1, mjlab_g1, attr, ours):
    expected = [_mjlab_value(mjlab_g1, j, attr) for j in g1.joint_names]
    # mjlab writes pi as 3.1415926535; we use math.pi, a 3e-11 relative difference.
    np.testing.assert_allclose(getattr(g1, ours), expected, rtol=1e-9)


def test_action_scale_matches_mjlab(g1, mjlab_g1):
    expected = [
        next(v for p, v in mjlab_g1.G1_ACTION_SCALE.items() if re.fullmatch(p, j))
        for j in g1.joint_names
    ]
    np.testing.assert_allclose(g1.action_scale, expected, rtol=1e-9)
    np.testing.assert_allclose(g1.action_scale, 0.25 * g1.effort_limit_nm / g1.stiffness_nm_per_rad)


def test_gains_follow_10hz_and_damping_ratio_2(g1):
    omega = 2 * np.pi * 10.0
    np.testing.assert_allclose(g1.stiffness_nm_per_rad, g1.armature_kgm2 * omega**2)
    np.testing.assert_allclose(g1.damping_nms_per_rad, 2 * 2.0 * g1.armature_kgm2 * omega)


def test_default_pose_is_mjlab_knees_bent(g1, mjlab_g1):
    pose = mjlab_g1.KNEES_BENT_KEYFRAME.joint_pos
    for j, value in zip(g1.joint_names, g1.default_joint_pos_rad, strict=True):
        expected = next((v for p, v in pose.items() if re.fullmatch(p, j)), 0.0)
        assert value == pytest.approx(expected), j


def test_compiled_model_carries_the_record(g1, g1_model):
    m = g1_model.model
    assert m.nu == g1.num_joints == 29
    ids = g1_model.actuator_ids
    np.testing.assert_allclose(m.actuator_gainprm[ids, 0], g1.stiffness_nm_per_rad)
    np.testing.assert_allclose(-m.actuator_biasprm[ids, 1], g1.stiffness_nm_per_rad)
    np.testing.assert_allclose(-m.actuator_biasprm[ids, 2], g1.damping_nms_per_rad)
    np.testing.assert_allclose(m.actuator_forcerange[ids, 1], g1.effort_limit_nm)
    np.testing.assert_allclose(m.dof_armature[g1_model.joint_dof_adr], g1.armature_kgm2)
    assert m.sensor(TORSO_ACC_SENSOR).type == mujoco.mjtSensor.mjSENS_ACCELEROMETER
    # The actuator on joint i drives joint i (looked up by name, not by position).
    np.testing.assert_array_equal(m.actuator_trnid[ids, 0], [m.joint(j).id for j in g1.joint_names])


def test_links_exist_and_are_looked_up_by_name(g1, g1_model):
    assert len(g1.tracked_bodies) == 14
    ids = g1_model.tracked_body_ids
    assert [g1_model.model.body(int(i)).name for i in ids] == list(g1.tracked_bodies)
    g1_model.body_ids(g1.end_effector_bodies + g1.contact_links_all)
    for site in (g1.root_imu_site, g1.torso_imu_site):
        assert mujoco.mj_name2id(g1_model.model, mujoco.mjtObj.mjOBJ_SITE, site) >= 0
    assert g1_model.root_qpos_adr == 0


def test_collision_is_primitives_only(g1_model):
    types = g1_model.model.geom_type[g1_model.collision_geom_ids]
    assert len(types) == 33
    assert set(types) <= {mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_SPHERE}


def test_missing_asset_says_how_to_install(g1, tmp_path):
    broken = dataclasses.replace(g1, mjcf_path=tmp_path / "nope.xml")
    with pytest.raises(BwmInputError, match="pip install mjlab"):
        build_spec(broken)


def test_registry_rejects_duplicates_and_unknown_names():
    assert "g1" in list_robots()
    with pytest.raises(ValueError, match="already registered"):
        register_robot("g1", lambda: get_robot("g1"))
    with pytest.raises(KeyError, match="unknown robot"):
        get_robot("h1")
    assert get_robot("g1") is not get_robot("g1")


def test_meshes_can_be_dropped_without_changing_physics(g1):
    full = RobotModel.build(g1, visual_meshes=True).model
    light = RobotModel.build(g1, visual_meshes=False).model
    assert full.nmesh > 0 and light.nmesh == 0
    np.testing.assert_allclose(full.body_mass, light.body_mass)
    assert full.nq == light.nq and full.nu == light.nu
