"""`bwm sim-bridge`: bwm's MuJoCo G1 as a robot on the Unitree SDK2 low-level topics.

It takes `rt/lowcmd` (a command with a wrong CRC is counted and ignored), drives the motors as
`bwm.deploy.dds.simrobot.SimRobot` does, and publishes `rt/lowstate` (joints, pelvis IMU,
CRC) and the torso IMU on `rt/secondary_imu` at `state_hz`. The physics runs in real time.

Like a G1 hanging in its gantry before the first command, the simulation stands still until a
valid command arrives (the robot on the clip's first frame with its velocity, or in the
default stand); for `gantry_s` more seconds the pelvis stays pinned while the joints follow
the commands (the deploy side's ramp), then the robot is free. `record` keeps the qpos at
every control period from the first command on, for tracking measurements.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bwm.deploy.dds.codec import imu_codec, low_cmd_codec, low_state_codec
from bwm.deploy.dds.faults import FaultCfg, FaultInjector
from bwm.deploy.dds.messages import (
    MOTOR_ENABLE,
    TOPIC_LOW_CMD,
    TOPIC_LOW_STATE,
    TOPIC_TORSO_IMU,
)
from bwm.deploy.dds.simrobot import MotorCommand, RobotReading, SimRobot


@dataclass(frozen=True, kw_only=True)
class BridgeCfg:
    """Settings of the sim bridge."""

    interface: str = "lo"
    """Network interface DDS runs on (`lo`: loopback only)."""
    domain_id: int = 0
    """DDS domain (the G1's is 0, as `bwm deploy`'s default)."""
    state_hz: float = 500.0
    """Rate of `rt/lowstate` (the G1's)."""
    duration_s: float | None = None
    """Stop after this many seconds (None: until stopped)."""
    gantry_s: float = 0.0
    """Seconds after the first command the pelvis stays pinned."""
    mode_machine: int = 5
    """`mode_machine` reported in LowState (the robot type; deploy echoes it back)."""
    fault: FaultCfg = field(default_factory=FaultCfg)
    """A fault to inject into the state stream (`bwm.deploy.dds.faults`)."""

    def __post_init__(self) -> None:
        if not (self.state_hz > 0 and self.gantry_s >= 0):
            raise ValueError(f"bad bridge config: {self}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ValueError(f"duration_s must be positive, not {self.duration_s}")


@dataclass
class BridgeStats:
    """Counters of one bridge run."""

    commands: int = 0
    crc_errors: int = 0
    bad_samples: int = 0
    states: int = 0
    physics_steps: int = 0
    late_ticks: int = 0
    started_s: float | None = None
    """Wall time of the first valid command (None: none came)."""


class SimBridge:
    """The bridge's loop around one `SimRobot` (module docstring)."""

    def __init__(self, robot: SimRobot, cfg: BridgeCfg, node=None) -> None:
        """Open the DDS endpoints (`node`: a `DdsNode` to share, else one of its own)."""
        from bwm.deploy.dds import idl
        from bwm.deploy.dds.transport import DdsNode

        self.robot, self.cfg = robot, cfg
        self.node = node or DdsNode(cfg.interface, cfg.domain_id)
        self._cmd_in = self.node.reader(TOPIC_LOW_CMD, idl.LowCmd_, depth=16)
        self._state_out = self.node.writer(TOPIC_LOW_STATE, idl.LowState_)
        self._imu_out = self.node.writer(TOPIC_TORSO_IMU, idl.IMUState_)
        self._cmd_codec, self._state_codec, self._imu_codec = (
            low_cmd_codec(),
            low_state_codec(),
            imu_codec(),
        )
        self._state = {k: v.copy() for k, v in self._state_codec.zeros().items()}
        self._state["mode_machine"] = np.uint8(cfg.mode_machine)
        self._imu = {k: v.copy() for k, v in self._imu_codec.zeros().items()}
        self.faults = FaultInjector(cfg.fault)
        self.stats = BridgeStats()
        self.record: list[np.ndarray] = []
        self._stop = threading.Event()
        self._fault_told = False
        self._root0 = robot.data.qpos[:7].copy()
        self._nj = robot.plant.robot.num_joints

    def stop(self) -> None:
        """Make `run` return after the current tick."""
        self._stop.set()

    def _read_commands(self) -> None:
        for data in self._cmd_in.take():
            try:
                msg = self._cmd_codec.decode(data)
            except ValueError:
                self.stats.bad_samples += 1
                continue
            if not self._cmd_codec.crc_ok(msg):
                self.stats.crc_errors += 1
                continue
            n = self._nj
            self.robot.apply(
                MotorCommand(
                    enabled=msg["motor_cmd.mode"][:n] == MOTOR_ENABLE,
                    q=msg["motor_cmd.q"][:n].astype(np.float64),
                    dq=msg["motor_cmd.dq"][:n].astype(np.float64),
                    kp=msg["motor_cmd.kp"][:n].astype(np.float64),
                    kd=msg["motor_cmd.kd"][:n].astype(np.float64),
                    tau=msg["motor_cmd.tau"][:n].astype(np.float64),
                )
            )
            self.stats.commands += 1
            if self.stats.started_s is None:
                self.stats.started_s = time.perf_counter()

    def _state_bytes(self, reading: RobotReading, tick_ms: int) -> bytes:
        s, n = self._state, self._nj
        s["tick"] = np.uint32(tick_ms & 0xFFFFFFFF)
        s["motor_state.q"][:n] = reading.q
        s["motor_state.dq"][:n] = reading.dq
        s["motor_state.tau_est"][:n] = reading.tau_est
        s["imu_state.quaternion"][:] = reading.imu_quat
        s["imu_state.gyroscope"][:] = reading.imu_gyro
        s["imu_state.rpy"][:] = _rpy(reading.imu_quat)
        since = None if self.stats.started_s is None else time.perf_counter() - self.stats.started_s
        if self.cfg.fault.kind == "corrupt" and self.faults.active(since):
            self.faults.corrupt_message(s)
        return self._state_codec.encode(self._state_codec.with_crc(s))

    def _publish(self, t0: float) -> None:
        reading = self.robot.read()
        now = time.perf_counter()
        data = self._state_bytes(reading, int((now - t0) * 1e3))
        since = None if self.stats.started_s is None else now - self.stats.started_s
        on = self.faults.active(since)
        if on and not self._fault_told:
            self._fault_told = True
            print(f"fault {self.cfg.fault.kind} on at {time.time():.6f}", flush=True)
        if on and self.cfg.fault.kind == "die":
            os._exit(3)
        for sample in self.faults.filter(data, now, on):
            self._state_out.write(sample)
            self.stats.states += 1
        self._imu["quaternion"][:] = reading.imu_quat
        self._imu["accelerometer"][:] = reading.torso_acc
        self._imu["gyroscope"][:] = reading.imu_gyro
        self._imu_out.write(self._imu_codec.encode(self._imu))

    def _advance(self, now: float) -> None:
        """Physics steps up to wall time `now` (at most a control period's worth per call)."""
        started = self.stats.started_s
        if started is None:
            return
        robot, gantry = self.robot, now - started < self.cfg.gantry_s
        due = int((now - started) / robot.dt_s)
        todo = min(due - robot.steps, robot.decimation)
        if due - robot.steps > robot.decimation:
            self.stats.late_ticks += 1
        for _ in range(max(todo, 0)):
            if gantry:
                robot.pin_root(self._root0)
            robot.step()
            if robot.steps % robot.decimation == 0:
                self.record.append(robot.data.qpos.copy())
        if todo > 0:
            robot.refresh()
        self.stats.physics_steps = robot.steps

    def run(self) -> BridgeStats:
        """Serve until `stop()` or `duration_s` (real time)."""
        period = 1.0 / self.cfg.state_hz
        t0 = tick = time.perf_counter()
        self.robot.refresh()
        while not self._stop.is_set():
            now = time.perf_counter()
            if self.cfg.duration_s is not None and now - t0 >= self.cfg.duration_s:
                break
            self._read_commands()
            self._advance(now)
            self._publish(t0)
            tick += period
            delay = tick - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            else:
                tick = time.perf_counter()
        return self.stats

    def save_record(self, path: Path) -> None:
        """Write the qpos at every control period since the first command (`qpos` (T, nq))."""
        qpos = np.stack(self.record) if self.record else np.zeros((0, self.robot.model.nq))
        np.savez(path, qpos=qpos, control_dt_s=self.robot.plant.control_dt_s)


def _rpy(quat: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (Z-Y-X) of a w, x, y, z quaternion, radians."""
    w, x, y, z = quat
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def stop_on_signals(bridge: SimBridge) -> None:
    """SIGINT and SIGTERM end the bridge's run cleanly (main thread only)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: bridge.stop())
