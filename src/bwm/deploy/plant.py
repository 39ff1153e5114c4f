"""What the live loop drives: the `Plant` interface, and `SimPlant`, one MuJoCo C world.

A hardware plant (a G1 over the Unitree SDK) implements the same five members; `SimPlant` is
the sim-to-sim one.

The scene, gains, solver and sensors are `bwm.sim`'s, and `SimPlant.trained` builds the scene
a checkpoint trained in (its stored run configuration: physics step, decimation, friction, box
slots; the defaults, 200 Hz physics and decimation 4, for a checkpoint that stores none). s_t is
computed by `bwm.observations.proprioception` from the same simulator fields
`TrackingEnv` reads, so sim-to-sim sees exactly the observation training saw. The PD
convention is training's: target = default pose + action_scale * action.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from bwm.errors import BwmInputError
from bwm.observations import proprioception
from bwm.robots.base import Robot
from bwm.sim.mujoco_backend import MujocoSim
from bwm.sim.scene import SceneCfg, SceneModel
from bwm.terrain.box import Terrain
from bwm.tmath import body_velocity_w, quat_to_mat


@runtime_checkable
class Plant(Protocol):
    """A robot the loop can drive at the control rate."""

    robot: Robot
    terrain: Terrain | None
    scene: SceneModel
    """The compiled scene the plant simulates or mirrors (qpos layout, joint addresses)."""

    def observe(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(root_pos_w (1, 3), root_mat_w (1, 3, 3), s_t (1, 67))."""

    def pd_targets(self, action: torch.Tensor) -> torch.Tensor:
        """Joint targets (1, J) for an action (1, J)."""

    def step(self, targets: torch.Tensor) -> None:
        """Apply the targets for one control period (hardware: send them and return)."""

    def qpos_of(self, root_pos: np.ndarray, root_quat: np.ndarray, joints: np.ndarray):
        """A qpos row (nq,) for a root pose and joints (for the viewer's ghost)."""

    @property
    def qpos(self) -> np.ndarray:
        """The robot's current qpos (nq,), estimated on hardware."""


class SimPlant:
    """One simulated G1 (or other `Robot`): observe, apply PD targets, step the physics."""

    def __init__(self, robot: Robot, scene: SceneModel | None = None) -> None:
        """Compile the training scene (unless given) and one world of it."""
        self.robot = robot
        self.scene = scene or SceneModel.build(robot, SceneCfg())
        self.sim = MujocoSim(self.scene, 1, num_threads=1)
        info = self.sim.info
        self._root = info.root_body_id
        self._jq = torch.as_tensor(info.joint_qpos_adr)
        self._jd = torch.as_tensor(info.joint_dof_adr)
        self._acc = info.sensor_slices["torso_acc"]
        self._imu_mat_b = quat_to_mat(torch.as_tensor(info.root_imu_quat_b, dtype=torch.float32))
        self.default_joint_pos = torch.tensor(robot.default_joint_pos_rad, dtype=torch.float32)
        self.action_scale = torch.tensor(robot.action_scale, dtype=torch.float32)
        self.control_dt_s = self.scene.cfg.control_dt_s
        self.terrain: Terrain | None = None

    @classmethod
    def trained(cls, checkpoint: str | Path, robot: str | None = None) -> SimPlant:
        """The robot and scene checkpoint `checkpoint` trained in (`bwm.run_config`).

        Raises:
            BwmInputError: When `robot` is given and is not the checkpoint's robot.
        """
        from bwm.robots import get_robot
        from bwm.run_config import trained_setup

        setup = trained_setup(checkpoint)
        if robot is not None and robot != setup.robot:
            raise BwmInputError(
                checkpoint,
                f"its policy drives {setup.robot!r}, not {robot!r}",
                f"drop --robot or pass --robot {setup.robot}",
            )
        body = get_robot(setup.robot)
        return cls(body, SceneModel.build(body, setup.scene))

    def qpos_of(self, root_pos: np.ndarray, root_quat: np.ndarray, joints: np.ndarray):
        """A qpos row (nq,) from a root pose and joint angles."""
        return self.scene.qpos(root_pos[None], root_quat[None], joints[None])[0]

    def set_pose(self, qpos: np.ndarray, qvel: np.ndarray | None = None) -> None:
        """Teleport the robot to qpos (nq,) with qvel (nv,), at rest by default (sim only)."""
        q = torch.as_tensor(qpos, dtype=torch.float64)[None]
        v = torch.zeros(1, self.sim.info.nv) if qvel is None else torch.as_tensor(qvel)[None]
        self.sim.set_state(torch.tensor([0]), q, v.to(torch.float64))

    def start_on(self, motion) -> None:
        """Place the robot on a clip's first frame with its velocity, as training resets do.

        Starting at rest under a moving reference is the classic sim-to-sim startup fault; the
        velocities are the motion library's own (`bwm.env.sampling`), so they match training.
        """
        from bwm.sim.reference import reference_qvel

        qvel = reference_qvel(motion, self.scene)[0]
        qpos = self.qpos_of(motion.root_pos_w[0], motion.root_quat_w[0], motion.joint_pos[0])
        self.set_pose(qpos, qvel)

    def stand_qpos(self, xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """The default pose standing on flat ground at `xy`, facing +x."""
        pos = np.array([xy[0], xy[1], self.robot.default_root_height_m])
        return self.qpos_of(pos, np.array([1.0, 0.0, 0.0, 0.0]), self.robot.default_joint_pos_rad)

    def set_terrain(self, terrain: Terrain | None) -> None:
        """Place a clip's terrain boxes in the slots (None parks them all)."""
        from bwm.sim.reference import box_slot_arrays

        k = self.scene.cfg.num_box_slots
        c, q, h = (
            torch.as_tensor(a, dtype=torch.float32)[None] for a in box_slot_arrays(terrain, k, "")
        )
        self.sim.set_boxes(torch.tensor([0]), c, q, h)
        self.terrain = terrain

    def observe(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(root_pos_w (1, 3), root_mat_w (1, 3, 3), s_t (1, 67)) of the current state."""
        s, r = self.sim, self._root
        xpos, cvel = s.xpos[:, r : r + 1], s.cvel[:, r : r + 1]
        _, ang = body_velocity_w(xpos, cvel, s.subtree_com[:, r : r + 1])
        root_mat = s.xmat[:, r]
        qpos, qvel = s.qpos, s.qvel
        state = proprioception(
            root_mat,
            self._imu_mat_b,
            ang[:, 0],
            s.sensordata[:, self._acc],
            qpos[:, self._jq] - self.default_joint_pos,
            qvel[:, self._jd],
        )
        return xpos[:, 0], root_mat, state

    def pd_targets(self, action: torch.Tensor) -> torch.Tensor:
        """Joint targets (1, J) for an action (1, J): default + scale * action."""
        return self.default_joint_pos + self.action_scale * action

    def step(self, targets: torch.Tensor) -> None:
        """Hold the PD targets for one control period (decimation physics steps)."""
        self.sim.step(targets)

    @property
    def qpos(self) -> np.ndarray:
        """The current qpos (nq,) as a copy."""
        return self.sim.datas[0].qpos.copy()

    def close(self) -> None:
        """Release the simulator."""
        self.sim.close()
