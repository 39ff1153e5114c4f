"""bwm's MuJoCo G1 as the motor drivers and IMUs of a real one: PD per physics step, raw state.

`SimRobot` steps one `bwm.sim` world under a `MotorCommand` the way the G1's motor drivers
do: every physics step, tau = kp (q* - q) + kd (dq* - dq) + tau_ff per enabled motor, limited
to the effort limits (a motor whose mode is 0 gives no torque). Under the training physics
(position actuators at 200 Hz) the command's gains are written into the actuators, so a command
with the robot's own gains steps exactly as `bwm play`'s `SimPlant` does; under the evaluation
physics (torque actuators at 1 kHz) the torque is computed before each step, as
`bwm.sim.mujoco_backend` does.

`RobotReading` is what the robot reports: joints, the pelvis IMU (orientation w, x, y, z, gyro
in the IMU frame) and the torso accelerometer, computed from the same simulator fields
`SimPlant.observe` reads, so s_t rebuilt from them is the one `bwm play` sees.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from bwm.deploy.plant import SimPlant


@dataclass
class MotorCommand:
    """Per-joint command (J,) arrays, in the robot's joint order."""

    enabled: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    tau: np.ndarray

    @classmethod
    def off(cls, num_joints: int) -> MotorCommand:
        """Every motor disabled."""
        z = np.zeros(num_joints)
        return cls(np.zeros(num_joints, bool), z, z, z, z, z)


@dataclass
class RobotReading:
    """What the robot's sensors report at one instant."""

    q: np.ndarray
    """Joint angles (J,), rad."""
    dq: np.ndarray
    """Joint velocities (J,), rad/s."""
    tau_est: np.ndarray
    """Actuator torques (J,), N m."""
    imu_quat: np.ndarray
    """Pelvis IMU orientation in the world, w, x, y, z (4,)."""
    imu_gyro: np.ndarray
    """Pelvis angular velocity in the IMU frame (3,), rad/s."""
    torso_acc: np.ndarray
    """Torso accelerometer (3,), m/s^2, gravity included."""


class SimRobot:
    """One simulated G1 driven by motor commands, one physics step at a time (module docstring)."""

    def __init__(self, plant: SimPlant) -> None:
        """Drive `plant`'s world directly (its scene, pose and terrain as set up)."""
        self.plant = plant
        self.model, self.data = plant.sim.models[0], plant.sim.datas[0]
        m, robot = self.model, plant.robot
        self._act = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in robot.joint_names]
        )
        self._jq = np.asarray(plant.sim.info.joint_qpos_adr)
        self._jd = np.asarray(plant.sim.info.joint_dof_adr)
        self._root = plant.sim.info.root_body_id
        self._acc = plant.sim.info.sensor_slices["torso_acc"]
        quat_b = np.asarray(plant.sim.info.root_imu_quat_b, dtype=np.float64)
        self._imu_mat_b = np.zeros(9)
        mujoco.mju_quat2Mat(self._imu_mat_b, quat_b)
        self._imu_mat_b = self._imu_mat_b.reshape(3, 3)
        self._effort = np.asarray(robot.effort_limit_nm, dtype=np.float64)
        self.torque = plant.scene.cfg.actuation == "torque"
        self.dt_s = plant.scene.cfg.timestep_s
        self.decimation = plant.scene.cfg.decimation
        self.steps = 0
        self.command = MotorCommand.off(robot.num_joints)
        self.apply(self.command)

    def apply(self, cmd: MotorCommand) -> None:
        """Hold `cmd` from the next physics step on."""
        self.command = cmd
        if self.torque:
            return
        m, a, on = self.model, self._act, cmd.enabled
        kp, kd = np.where(on, cmd.kp, 0.0), np.where(on, cmd.kd, 0.0)
        m.actuator_gainprm[a, 0] = kp
        m.actuator_biasprm[a, 0] = 0.0
        m.actuator_biasprm[a, 1] = -kp
        m.actuator_biasprm[a, 2] = -kd
        # kp * ctrl = kp q* + kd dq*: the damping term's target velocity folded into ctrl.
        safe_kp = np.where(kp > 0, kp, 1.0)
        self.data.ctrl[a] = np.where(kp > 0, cmd.q + kd * cmd.dq / safe_kp, 0.0)
        self.data.qfrc_applied[self._jd] = np.where(on, cmd.tau, 0.0)

    def step(self) -> None:
        """One physics step under the held command."""
        d, cmd = self.data, self.command
        if self.torque:
            q, dq = d.qpos[self._jq], d.qvel[self._jd]
            tau = cmd.kp * (cmd.q - q) + cmd.kd * (cmd.dq - dq) + cmd.tau
            d.ctrl[self._act] = np.where(cmd.enabled, np.clip(tau, -self._effort, self._effort), 0)
        mujoco.mj_step(self.model, d)
        self.steps += 1

    def refresh(self) -> None:
        """Positions and velocities of the bodies for the current state (after stepping)."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)

    def read(self) -> RobotReading:
        """The sensors at the current (refreshed) state."""
        d, r = self.data, self._root
        imu_m = d.xmat[r].reshape(3, 3) @ self._imu_mat_b
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, imu_m.ravel())
        return RobotReading(
            q=d.qpos[self._jq].copy(),
            dq=d.qvel[self._jd].copy(),
            tau_est=d.actuator_force[self._act].copy(),
            imu_quat=quat,
            imu_gyro=imu_m.T @ d.cvel[r, :3],
            torso_acc=d.sensordata[self._acc].copy(),
        )

    def pin_root(self, qpos_root: np.ndarray) -> None:
        """Hold the floating base at `qpos_root` (7,) at rest (a gantry); joints move freely."""
        self.data.qpos[:7] = qpos_root
        self.data.qvel[:6] = 0.0
