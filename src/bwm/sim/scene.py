"""The simulated scene: the robot of `bwm.robots`, a floor, and K terrain box slots.

Both backends compile this one spec, so gains, armature, solver options, contacts and sensors
cannot differ between training and evaluation. Each box slot is its own mocap body holding one
box geom: its pose lives in the per-environment data (`mocap_pos`/`mocap_quat`) and its size in
per-environment model fields (`geom_size`, `geom_rbound`, `geom_aabb`). Geoms on the world body
would not do: MuJoCo Warp computes static geom poses once and never again, so re-posing a
world-attached geom silently does nothing. A mocap body is welded to the world, so boxes never
collide with the floor or each other.
Unused slots are parked far below the floor.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from typing import Literal

import mujoco
import numpy as np

from bwm.robots.base import Robot
from bwm.robots.model import ROOT_GYRO_SENSOR, TORSO_ACC_SENSOR, build_spec

SELF_CONTACT_SENSOR = "self_contact_count"
ROOT_IMU_QUAT_SENSOR = "imu_quat"
PARK_Z_M = -10.0
"""Height of a parked (unused) box slot's centre, far below anything the robot can reach."""
PARK_HALF_EXTENT_M = 0.05
"""Half size of a parked box."""


@dataclass(frozen=True, kw_only=True)
class SceneCfg:
    """Physics and scene options shared by both backends."""

    timestep_s: float = 0.005
    """Physics step (dt 0.005 s, 200 Hz, mjlab's G1 tracking setting)."""
    decimation: int = 4
    """Physics steps per control step (50 Hz control, paper 3.1)."""
    solver_iterations: int = 10
    """Newton iterations (mjlab tracking task)."""
    ls_iterations: int = 20
    """Line-search iterations (mjlab tracking task)."""
    num_box_slots: int = 16
    """K terrain box slots per environment."""
    nconmax: int = 96
    """Contacts allocated per world on the warp backend (mjlab's 35 is too few on boxes)."""
    njmax: int = 512
    """Constraint rows per world on the warp backend (4 per pyramidal contact plus limits)."""
    floor_friction: float = 1.0
    """Sliding friction of the floor and the boxes (the ground); a robot-ground contact uses
    it only where `contact_friction` is "ground"."""
    contact_friction: Literal["robot", "ground"] = "robot"
    """Whose friction a robot-ground contact uses. MuJoCo takes the larger of two geoms'
    frictions unless their contact priorities differ, then the higher-priority geom's. "robot":
    the robot's geoms take priority, so the per-environment randomization of the robot's
    friction (paper Table 2) is the contact's; "ground": the floor and boxes take priority, so
    every robot-ground contact slides at `floor_friction`. Only friction differs between the
    two: condim, solref and solimp are MuJoCo's defaults on the robot and the ground alike
    (the robot's solref written by `restitution_as_damping` reaches a contact only with
    "robot")."""
    action_latency_s: float = 0.0
    """Time from a control step's start (the state its observation reads) to the motors'
    use of the PD target computed from it; until then the previous target holds. A whole
    number of physics steps, shorter than the control period (MuJoCo C backend only)."""
    actuation: Literal["position", "torque"] = "position"
    """"position": MuJoCo position actuators (PD inside the solver, damping implicit);
    "torque": motor actuators fed tau = clip(kp (q* - q) - kd qdot, +-effort) computed
    explicitly before every physics step, as a motor driver does (MuJoCo C backend only)."""
    cone: Literal["pyramidal", "elliptic"] = "pyramidal"
    """Friction cone of the contact solver."""
    profile: str = "training"
    """Name of this physics profile in reports ("training", "eval" or a user's own)."""

    def __post_init__(self) -> None:
        if self.timestep_s <= 0 or self.decimation < 1 or self.num_box_slots < 0:
            raise ValueError(f"bad scene config: {self}")
        if self.actuation not in ("position", "torque") or self.cone not in (
            "pyramidal",
            "elliptic",
        ):
            raise ValueError(f"bad actuation or cone in scene config: {self}")
        if self.floor_friction <= 0 or self.contact_friction not in ("robot", "ground"):
            raise ValueError(
                f"floor_friction must be > 0 and contact_friction 'robot' or 'ground': {self}"
            )
        steps = self.action_latency_s / self.timestep_s
        if not 0.0 <= self.action_latency_s < self.control_dt_s or abs(steps - round(steps)) > 1e-6:
            raise ValueError(
                f"action_latency_s must be a whole number of {self.timestep_s} s physics steps "
                f"in [0, {self.control_dt_s}) s (the control period), got {self.action_latency_s}"
            )

    @property
    def control_dt_s(self) -> float:
        """Control period in seconds."""
        return self.timestep_s * self.decimation

    @property
    def latency_steps(self) -> int:
        """Physics steps of each control step that still apply the previous PD target."""
        return round(self.action_latency_s / self.timestep_s)


def training_physics() -> SceneCfg:
    """The physics every policy here trains in: position actuators at 200 Hz."""
    return SceneCfg()


def eval_physics() -> SceneCfg:
    """A physics the policy did not train in, differing the way the robot differs.

    Explicit PD torques at 1 kHz (the motor drivers close the loop at that rate, and the
    sim-to-sim bridges of holosoma and BeyondMimic do the same) instead of position actuators
    at 200 Hz, elliptic friction cones, a converged solver, and a floor whose friction 0.7 is
    every robot-floor contact's (the ground takes contact priority; training's contacts use the
    robot's randomized friction, nominally 1.0).
    The control rate stays 50 Hz (20 physics steps per control step).

    A 5 ms action latency: each PD target reaches the motors 5 ms after the state its
    observation read (a quarter of the control period), as on the robot, where the state comes
    from the low-level board, the policy runs and the command goes back, each over the network,
    before the drivers apply it. Training applies every target at once and randomizes no delay
    (paper Table 2's randomization has none), so no policy here has seen one. The profile
    evaluation used before both is
    `replace(eval_physics(), contact_friction="robot", action_latency_s=0.0)`.
    """
    return SceneCfg(
        timestep_s=0.001,
        decimation=20,
        solver_iterations=50,
        ls_iterations=50,
        floor_friction=0.7,
        contact_friction="ground",
        action_latency_s=0.005,
        actuation="torque",
        cone="elliptic",
        profile="eval",
    )


PHYSICS_PROFILES = {"training": training_physics, "eval": eval_physics}
"""Named physics profiles (`bwm eval --physics NAME`)."""


def on_profile(trained: SceneCfg, profile: str) -> SceneCfg:
    """The scene a policy trained in (`trained`), under physics profile `profile`.

    "training" is the trained scene itself. Any other profile replaces the physics (step,
    solver, actuation, cones, friction) and keeps what belongs to the policy and the scene
    rather than to the physics: the control period (the decimation is recomputed for the
    profile's physics step), the box slots and the contact buffers.

    Raises:
        ValueError: On an unknown profile, or a control period that is no whole number of
            the profile's physics steps.
    """
    if profile == "training":
        return trained
    if profile not in PHYSICS_PROFILES:
        raise ValueError(
            f"unknown physics profile {profile!r}; use one of {list(PHYSICS_PROFILES)}"
        )
    physics = PHYSICS_PROFILES[profile]()
    decimation = round(trained.control_dt_s / physics.timestep_s)
    if decimation < 1 or abs(decimation * physics.timestep_s - trained.control_dt_s) > 1e-9:
        raise ValueError(
            f"a control period of {trained.control_dt_s} s is no whole number of the "
            f"{profile!r} profile's {physics.timestep_s} s physics steps"
        )
    return replace(
        physics,
        decimation=decimation,
        num_box_slots=trained.num_box_slots,
        nconmax=trained.nconmax,
        njmax=trained.njmax,
    )


def _torque_actuators(spec: mujoco.MjSpec, robot: Robot) -> None:
    """Turn the robot's position actuators into motors limited to the effort limits."""
    for i, name in enumerate(robot.joint_names):
        act = spec.actuator(name)
        act.set_to_motor()
        act.biasprm = np.zeros(len(act.biasprm))  # unused (no bias), but no stale PD gains
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = np.array([-1.0, 1.0]) * robot.effort_limit_nm[i]


def build_scene_spec(robot: Robot, cfg: SceneCfg) -> mujoco.MjSpec:
    """The robot spec plus floor, box slots, solver options and extra sensors."""
    spec = build_spec(robot, visual_meshes=False)
    if cfg.actuation == "torque":
        _torque_actuators(spec, robot)
    spec.option.timestep = cfg.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = (
        mujoco.mjtCone.mjCONE_ELLIPTIC
        if cfg.cone == "elliptic"
        else mujoco.mjtCone.mjCONE_PYRAMIDAL
    )
    spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
    spec.option.iterations = cfg.solver_iterations
    spec.option.ls_iterations = cfg.ls_iterations
    # The side with the higher priority gives a robot-ground contact its parameters (MuJoCo
    # otherwise takes the larger friction): `cfg.contact_friction` says which side that is.
    robot_priority, ground_priority = (1, 0) if cfg.contact_friction == "robot" else (1, 2)
    for geom in spec.geoms:
        if geom.contype or geom.conaffinity:
            geom.priority = robot_priority
    world = spec.worldbody
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.0, 0.0, 0.05],
        friction=[cfg.floor_friction, 0.005, 0.0001],
        priority=ground_priority,
    )
    for k in range(cfg.num_box_slots):
        body = world.add_body(name=f"box_slot_{k}", mocap=True, pos=[0.0, 0.0, PARK_Z_M])
        body.add_geom(
            name=f"box_{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[PARK_HALF_EXTENT_M] * 3,
            friction=[cfg.floor_friction, 0.005, 0.0001],
            priority=ground_priority,
            rgba=[0.6, 0.5, 0.4, 1.0],
        )
    spec.add_sensor(
        name=ROOT_IMU_QUAT_SENSOR,
        type=mujoco.mjtSensor.mjSENS_FRAMEQUAT,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=robot.root_imu_site,
    )
    # Count of robot-robot contacts ("found" field, no reduction, one slot) as mjlab's
    # self-collision sensor: the subtree of the root against itself.
    spec.add_sensor(
        name=SELF_CONTACT_SENSOR,
        type=mujoco.mjtSensor.mjSENS_CONTACT,
        objtype=mujoco.mjtObj.mjOBJ_XBODY,
        objname=robot.root_body,
        reftype=mujoco.mjtObj.mjOBJ_XBODY,
        refname=robot.root_body,
        intprm=[1, 0, 1],
    )
    return spec


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        raise KeyError(f"{name!r} is not in the scene model")
    return i


@dataclass(frozen=True)
class SceneModel:
    """The compiled scene and every index the backends and the environment need."""

    robot: Robot
    cfg: SceneCfg
    model: mujoco.MjModel

    @classmethod
    def build(cls, robot: Robot, cfg: SceneCfg | None = None) -> SceneModel:
        """Compile the scene of `robot`."""
        cfg = cfg or SceneCfg()
        return cls(robot, cfg, build_scene_spec(robot, cfg).compile())

    def body_ids(self, names: tuple[str, ...]) -> np.ndarray:
        """Body ids by name, shape (len(names),)."""
        return np.array([_id(self.model, mujoco.mjtObj.mjOBJ_BODY, n) for n in names])

    @cached_property
    def joint_qpos_adr(self) -> np.ndarray:
        """Qpos address per joint in control order, shape (num_joints,)."""
        ids = [_id(self.model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in self.robot.joint_names]
        return self.model.jnt_qposadr[ids].copy()

    @cached_property
    def joint_dof_adr(self) -> np.ndarray:
        """Qvel address per joint in control order, shape (num_joints,)."""
        ids = [_id(self.model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in self.robot.joint_names]
        return self.model.jnt_dofadr[ids].copy()

    @cached_property
    def joint_range_rad(self) -> np.ndarray:
        """Joint limits in control order, shape (num_joints, 2)."""
        ids = [_id(self.model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in self.robot.joint_names]
        return self.model.jnt_range[ids].copy()

    @cached_property
    def actuator_ids(self) -> np.ndarray:
        """Actuator per joint in control order, shape (num_joints,)."""
        names = self.robot.joint_names
        return np.array([_id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in names])

    @cached_property
    def root_body_id(self) -> int:
        """Body id of the floating base."""
        return int(self.body_ids((self.robot.root_body,))[0])

    @cached_property
    def box_geom_ids(self) -> np.ndarray:
        """Geom id of each box slot, shape (K,)."""
        k = self.cfg.num_box_slots
        return np.array([_id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"box_{i}") for i in range(k)])

    @cached_property
    def box_mocap_ids(self) -> np.ndarray:
        """Mocap index of each box slot, shape (K,)."""
        return self.model.body_mocapid[self.model.geom_bodyid[self.box_geom_ids]].copy()

    @cached_property
    def robot_geom_ids(self) -> np.ndarray:
        """Colliding geoms of the robot (capsules and spheres), shape (G,)."""
        m = self.model
        colliding = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        on_robot = m.body_rootid[m.geom_bodyid] == self.root_body_id
        return np.flatnonzero(colliding & on_robot)

    def sensor_slice(self, name: str) -> slice:
        """Where sensor `name` lives in `sensordata`."""
        i = _id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, name)
        adr, dim = int(self.model.sensor_adr[i]), int(self.model.sensor_dim[i])
        return slice(adr, adr + dim)

    @cached_property
    def sensor_slices(self) -> dict[str, slice]:
        """The sensors the environment reads, by role."""
        return {
            "gyro": self.sensor_slice(ROOT_GYRO_SENSOR),
            "torso_acc": self.sensor_slice(TORSO_ACC_SENSOR),
            "imu_quat": self.sensor_slice(ROOT_IMU_QUAT_SENSOR),
            "self_contacts": self.sensor_slice(SELF_CONTACT_SENSOR),
        }

    def qpos(
        self, root_pos: np.ndarray, root_quat: np.ndarray, joint_pos: np.ndarray
    ) -> np.ndarray:
        """Qpos rows from root pose and joints, shapes (B, 3), (B, 4) wxyz, (B, J) -> (B, nq)."""
        qpos = np.tile(self.model.qpos0, (len(root_pos), 1))
        qpos[:, 0:3] = root_pos
        qpos[:, 3:7] = root_quat
        qpos[:, self.joint_qpos_adr] = joint_pos
        return qpos
