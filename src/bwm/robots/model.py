"""Compile a `Robot` into MuJoCo and look its names up once.

`build_spec` adds what the bare MJCF lacks: one position actuator per joint with the robot's
PD gains and torque limits, the joint armature, and the torso accelerometer. The simulator
(`bwm.sim`) adds the floor and the terrain slots on top of this spec; forward kinematics and
annotation use the robot alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np

from bwm.errors import BwmInputError
from bwm.robots.base import Robot

TORSO_ACC_SENSOR = "torso_lin_acc"
ROOT_GYRO_SENSOR = "imu_ang_vel"


def build_spec(robot: Robot, *, visual_meshes: bool = True) -> mujoco.MjSpec:
    """The robot's MjSpec with PD position actuators, armature and the IMU sensors.

    Args:
        robot: The embodiment.
        visual_meshes: Keep the mesh geoms used only for looks. Kinematics and physics do not
            need them (collision is on primitives), and dropping them makes compiling ~10x
            faster.
    """
    if not robot.mjcf_path.is_file():
        raise BwmInputError(robot.mjcf_path, "robot MJCF not found", "pip install mjlab==1.6.0")
    spec = mujoco.MjSpec.from_file(str(robot.mjcf_path))
    if not visual_meshes:
        for geom in [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH]:
            spec.delete(geom)
        for mesh in list(spec.meshes):
            spec.delete(mesh)
    for i, name in enumerate(robot.joint_names):
        joint = spec.joint(name)
        if joint is None:
            raise BwmInputError(
                robot.mjcf_path,
                f"joint {name!r} is not in the MJCF",
                "use the MJCF the robot record was written for",
            )
        joint.armature = float(robot.armature_kgm2[i])
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(
            kp=float(robot.stiffness_nm_per_rad[i]), kv=float(robot.damping_nms_per_rad[i])
        )
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = np.array([-1.0, 1.0]) * robot.effort_limit_nm[i]
    if not any(s.name == TORSO_ACC_SENSOR for s in spec.sensors):
        spec.add_sensor(
            name=TORSO_ACC_SENSOR,
            type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=robot.torso_imu_site,
        )
    return spec


def _ids(model: mujoco.MjModel, obj: mujoco.mjtObj, names: tuple[str, ...]) -> np.ndarray:
    ids = np.array([mujoco.mj_name2id(model, obj, n) for n in names], dtype=np.int64)
    missing = [n for n, i in zip(names, ids, strict=True) if i < 0]
    if missing:
        raise KeyError(f"not in the model: {', '.join(missing)}")
    return ids


@dataclass(frozen=True)
class RobotModel:
    """A compiled robot plus every index bwm needs, looked up by name once."""

    robot: Robot
    model: mujoco.MjModel

    @classmethod
    def build(cls, robot: Robot, *, visual_meshes: bool = False) -> RobotModel:
        """Compile `robot` alone (no floor)."""
        return cls(robot, build_spec(robot, visual_meshes=visual_meshes).compile())

    @cached_property
    def joint_qpos_adr(self) -> np.ndarray:
        """Qpos address of each joint in control order, shape (num_joints,)."""
        ids = _ids(self.model, mujoco.mjtObj.mjOBJ_JOINT, self.robot.joint_names)
        return self.model.jnt_qposadr[ids].copy()

    @cached_property
    def joint_dof_adr(self) -> np.ndarray:
        """Qvel address of each joint in control order, shape (num_joints,)."""
        ids = _ids(self.model, mujoco.mjtObj.mjOBJ_JOINT, self.robot.joint_names)
        return self.model.jnt_dofadr[ids].copy()

    @cached_property
    def joint_range_rad(self) -> np.ndarray:
        """Joint limits in control order, shape (num_joints, 2)."""
        ids = _ids(self.model, mujoco.mjtObj.mjOBJ_JOINT, self.robot.joint_names)
        return self.model.jnt_range[ids].copy()

    @cached_property
    def body_names(self) -> tuple[str, ...]:
        """All bodies but the world, in model order (body 0 of motion files is the root)."""
        return tuple(self.model.body(i).name for i in range(1, self.model.nbody))

    def body_ids(self, names: tuple[str, ...]) -> np.ndarray:
        """Model body ids of `names`."""
        return _ids(self.model, mujoco.mjtObj.mjOBJ_BODY, names)

    @cached_property
    def root_body_id(self) -> int:
        """Body id of the floating base."""
        return int(self.body_ids((self.robot.root_body,))[0])

    @cached_property
    def tracked_body_ids(self) -> np.ndarray:
        """Body ids of the tracked links, shape (num_tracked,)."""
        return self.body_ids(self.robot.tracked_bodies)

    @cached_property
    def actuator_ids(self) -> np.ndarray:
        """Actuator id per joint in control order (actuators are named after joints)."""
        return _ids(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, self.robot.joint_names)

    @cached_property
    def collision_geom_ids(self) -> np.ndarray:
        """Geoms that collide (the primitives; meshes are visual only)."""
        m = self.model
        mask = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        return np.flatnonzero(mask & (m.geom_bodyid > 0))

    @cached_property
    def root_qpos_adr(self) -> int:
        """Qpos address of the root's free joint (3 position then 4 quaternion values)."""
        return int(self.model.jnt_qposadr[self.model.body_jntadr[self.root_body_id]])

    def qpos(
        self, root_pos: np.ndarray, root_quat: np.ndarray, joint_pos: np.ndarray
    ) -> np.ndarray:
        """Full qpos rows from root pose and joints, shapes (T, 3), (T, 4) wxyz, (T, J)."""
        qpos = np.tile(self.model.qpos0, (len(root_pos), 1))
        a = self.root_qpos_adr
        qpos[:, a : a + 3] = root_pos
        qpos[:, a + 3 : a + 7] = root_quat
        qpos[:, self.joint_qpos_adr] = joint_pos
        return qpos
