"""`DdsPlant`: the live loop's `Plant` on a G1 (or `bwm sim-bridge`) over the low-level topics.

A reader thread takes every `rt/lowstate` as it arrives, checks it (CRC, finite and in-range
values, `bwm.deploy.dds.safety.check_state`) and answers it with the held `rt/lowcmd`, so the
motors get a command at the robot's own rate (500 Hz) and the PD target of the last policy
tick is held between ticks. The policy thread (`LiveLoop`) reads the newest state through
`observe` (taking what is queued itself, so a reader thread waiting for the interpreter lock
never hands it an old one), and `step` clips its targets (`CommandLimits`) and writes them at
once; the time from that state's publication (its source timestamp: the same clock on
loopback, not on a robot) to the command's write is logged (`latency_ms`).

The watchdog, in the reader thread, switches to damping (kp = 0, kd = the robot's damping
gain, tau = 0 on every motor) within one policy tick and says why, on: no LowState for
`stale_ms`; a state whose tick stops advancing or falls `stale_ms` behind the clock (ticks
counted in milliseconds, as the bridge sends them); a CRC error; a NaN or out-of-range value;
`overrun_ticks` policy steps in a row later than 1.5 periods; `estop`. A fault is final: from
then on only damping is sent, and `on_fault` (the loop's `stop`) is called once.

s_t is `bwm.observations.proprioception` of the pelvis IMU's orientation and gyro, the torso
IMU's accelerometer (`rt/secondary_imu`) and the joints, the layout training used. The root
position is unknown on a robot; the policy never sees it (block (iv) is masked). The heading is
the IMU's, turned once at `align_heading` so that the robot faces the reference's first frame.
With `dry_run` no command is ever written.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
import torch

from bwm.deploy.dds.codec import imu_codec, low_cmd_codec, low_state_codec
from bwm.deploy.dds.messages import (
    MODE_PR,
    MOTOR_ENABLE,
    TOPIC_LOW_CMD,
    TOPIC_LOW_STATE,
    TOPIC_TORSO_IMU,
)
from bwm.deploy.dds.safety import CommandLimits, SafetyCfg, check_state
from bwm.errors import BwmInputError
from bwm.observations import proprioception
from bwm.robots.base import Robot
from bwm.sim.scene import SceneModel
from bwm.terrain.box import Terrain


def _quat_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _yaw(mat: np.ndarray) -> float:
    return float(np.arctan2(mat[1, 0], mat[0, 0]))


class DdsPlant:
    """A G1 on DDS as the live loop's plant (module docstring)."""

    def __init__(
        self,
        robot: Robot,
        scene: SceneModel,
        node,
        safety: SafetyCfg | None = None,
        dry_run: bool = False,
    ) -> None:
        """Open the endpoints and start the reader thread (commands wait for `start`)."""
        from bwm.deploy.dds import idl

        self.robot, self.scene, self.node = robot, scene, node
        self.safety = safety or SafetyCfg()
        self.dry_run = dry_run
        self.terrain: Terrain | None = None
        self.control_dt_s = scene.cfg.control_dt_s
        nj = robot.num_joints
        self._nj = nj
        self.default_joint_pos = torch.tensor(robot.default_joint_pos_rad, dtype=torch.float32)
        self.action_scale = torch.tensor(robot.action_scale, dtype=torch.float32)
        self._kp = np.asarray(robot.stiffness_nm_per_rad, dtype=np.float64)
        self._kd = np.asarray(robot.damping_nms_per_rad, dtype=np.float64)
        self._range = scene.joint_range_rad
        self.limits = CommandLimits(
            self._range,
            np.asarray(robot.velocity_limit_rad_s),
            np.asarray(robot.effort_limit_nm),
            self._kp,
            self.control_dt_s,
            self.safety.velocity_limit_scale,
        )
        m = scene.model
        site = m.site(robot.root_imu_site)
        self._imu_mat_b = _quat_mat(np.asarray(site.quat, dtype=np.float64))
        self._state_in = node.reader(TOPIC_LOW_STATE, idl.LowState_, depth=8)
        self._imu_in = node.reader(TOPIC_TORSO_IMU, idl.IMUState_, depth=1)
        self._cmd_out = None if dry_run else node.writer(TOPIC_LOW_CMD, idl.LowCmd_)
        self._state_codec, self._imu_codec = low_state_codec(), imu_codec()
        self._cmd_codec = low_cmd_codec()
        self._cmd = {k: v.copy() for k, v in self._cmd_codec.zeros().items()}
        self._cmd["mode_pr"] = np.uint8(MODE_PR)
        self._lock = threading.Lock()
        self._take_lock = threading.Lock()
        self._stamp_ns = 0
        self._used_stamp_ns = 0
        self._codec_lock = threading.Lock()
        self.fault: str | None = None
        self.fault_time_unix: float | None = None
        """When the watchdog switched to damping (seconds since the epoch)."""
        self.on_fault: Callable[[str], None] | None = None
        self._q = np.zeros(nj)
        self._dq = np.zeros(nj)
        self._quat = np.array([1.0, 0.0, 0.0, 0.0])
        self._gyro = np.zeros(3)
        self._acc = np.zeros(3)
        self._arrival_s = 0.0
        self._tick = -1
        self._tick_changed_s = 0.0
        self._tick_offset_ms: float | None = None
        self._states = 0
        self._have_imu = False
        self._heading = np.eye(3)
        self._target = np.zeros(nj)
        self._ramp: tuple[np.ndarray, np.ndarray, float, float] | None = None
        self._cmd_bytes: bytes | None = None
        self._last_step_s: float | None = None
        self._late_in_row = 0
        self.latency_ms: list[float] = []
        self.commands_sent = 0
        self.lost_states = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._reader, name="lowstate", daemon=True)
        self._thread.start()

    # Start-up ----------------------------------------------------------------------------
    def wait_for_state(self) -> None:
        """Block until a LowState and a torso IMU sample arrived.

        Raises:
            BwmInputError: Nothing within `start_timeout_s`.
        """
        deadline = time.perf_counter() + self.safety.start_timeout_s
        while time.perf_counter() < deadline and not (self._states and self._have_imu):
            time.sleep(0.005)
        if self.fault is not None:
            raise BwmInputError(TOPIC_LOW_STATE, self.fault, "check the robot before starting")
        if not self._states:
            raise BwmInputError(
                f"{TOPIC_LOW_STATE} on {self.node.interface} (domain {self.node.domain_id})",
                f"no LowState within {self.safety.start_timeout_s:g} s",
                "put the G1 in debug mode (L2+R2 on the remote) on this network interface, "
                "or start `bwm sim-bridge` on the same interface and domain",
            )
        if not self._have_imu:
            raise BwmInputError(
                TOPIC_TORSO_IMU, "no torso IMU sample", "check that the robot publishes it"
            )
        with self._lock:  # the first policy target's change is limited from where it stands
            self._target = self._q.copy()

    def align_heading(self, ref_quat_w: np.ndarray) -> None:
        """Turn the IMU's heading once so the robot faces the reference's first frame."""
        with self._lock:
            root = _quat_mat(self._quat) @ self._imu_mat_b.T
        yaw = _yaw(_quat_mat(np.asarray(ref_quat_w, dtype=np.float64))) - _yaw(root)
        c, s = np.cos(yaw), np.sin(yaw)
        self._heading = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def ramp_to(self, target: np.ndarray, duration_s: float) -> None:
        """From the measured pose to `target` (J,) over `duration_s` (blocks; the robot's PD)."""
        with self._lock:
            start = self._q.copy()
        t0 = time.perf_counter()
        self._ramp = (start, np.asarray(target, dtype=np.float64), t0, duration_s)
        while time.perf_counter() < t0 + duration_s and self.fault is None:
            time.sleep(0.01)
        self._target = np.asarray(target, dtype=np.float64).copy()
        self._ramp = None
        self._hold(self._target)

    # The Plant interface -----------------------------------------------------------------
    def observe(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(root_pos_w (1, 3) zeros, root_mat_w (1, 3, 3), s_t (1, 67)) of the newest state."""
        self._drain()  # the freshest state, even if the reader thread has not run yet
        with self._lock:
            q, dq, quat = self._q.copy(), self._dq.copy(), self._quat.copy()
            gyro, acc = self._gyro.copy(), self._acc.copy()
            self._used_stamp_ns = self._stamp_ns
        imu_m = self._heading @ _quat_mat(quat)
        root_mat = imu_m @ self._imu_mat_b.T
        f = torch.float32
        root_mat_t = torch.as_tensor(root_mat, dtype=f)[None]
        state = proprioception(
            root_mat_t,
            torch.as_tensor(self._imu_mat_b, dtype=f),
            torch.as_tensor(imu_m @ gyro, dtype=f)[None],
            torch.as_tensor(acc, dtype=f)[None],
            torch.as_tensor(q, dtype=f)[None] - self.default_joint_pos,
            torch.as_tensor(dq, dtype=f)[None],
        )
        return torch.zeros(1, 3), root_mat_t, state

    def pd_targets(self, action: torch.Tensor) -> torch.Tensor:
        """Joint targets (1, J) for an action (1, J): default + scale * action."""
        return self.default_joint_pos + self.action_scale * action

    def step(self, targets: torch.Tensor) -> None:
        """Clip the targets, hold them and write them now (the loop paces the ticks)."""
        now = time.perf_counter()
        if self._last_step_s is not None:
            late = now - self._last_step_s > 1.5 * self.control_dt_s
            self._late_in_row = self._late_in_row + 1 if late else 0
            if self._late_in_row >= self.safety.overrun_ticks:
                self.trip(f"the policy overran {self._late_in_row} ticks in a row")
        self._last_step_s = now
        if self.fault is not None:
            return
        with self._lock:
            measured = self._q.copy()
        wanted = targets.detach().double().numpy()[0]
        self._target = self.limits.clip(wanted, self._target, measured)
        self._hold(self._target)
        self.latency_ms.append((time.time_ns() - self._used_stamp_ns) * 1e-6)

    def qpos_of(self, root_pos: np.ndarray, root_quat: np.ndarray, joints: np.ndarray):
        """A qpos row (nq,) from a root pose and joint angles."""
        return self.scene.qpos(root_pos[None], root_quat[None], joints[None])[0]

    @property
    def qpos(self) -> np.ndarray:
        """The estimated qpos (nq,): pelvis at the default height, the IMU's orientation."""
        root = self._heading @ _quat_mat(self._quat) @ self._imu_mat_b.T
        quat = np.zeros(4)
        import mujoco

        mujoco.mju_mat2Quat(quat, root.ravel())
        pos = np.array([0.0, 0.0, self.robot.default_root_height_m])
        return self.qpos_of(pos, quat, self._q.copy())

    # Commands ----------------------------------------------------------------------------
    def _command(self, q: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> bytes:
        with self._codec_lock:  # both threads build commands; the codec's buffers are one
            return self._command_locked(q, kp, kd)

    def _command_locked(self, q: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> bytes:
        c, n = self._cmd, self._nj
        c["motor_cmd.mode"][:n] = MOTOR_ENABLE
        c["motor_cmd.q"][:n] = q
        c["motor_cmd.dq"][:n] = 0.0
        c["motor_cmd.tau"][:n] = 0.0
        c["motor_cmd.kp"][:n] = kp
        c["motor_cmd.kd"][:n] = kd
        return self._cmd_codec.encode(self._cmd_codec.with_crc(c))

    def _send(self, data: bytes) -> None:
        if self._cmd_out is not None:
            self._cmd_out.write(data)
            self.commands_sent += 1

    def _hold(self, target: np.ndarray) -> None:
        data = self._command(target, self._kp, self._kd)
        with self._lock:
            if self.fault is not None:
                return
            self._cmd_bytes = data
        self._send(data)

    def damping_bytes(self) -> bytes:
        """The damping command: kp 0, kd = scale x the damping gain, tau 0, every motor."""
        with self._lock:
            q = self._q.copy()
        return self._command(q, np.zeros(self._nj), self.safety.damping_kd_scale * self._kd)

    def trip(self, reason: str) -> None:
        """Switch to damping for good and say why (first reason wins)."""
        data = self.damping_bytes()
        with self._lock:
            if self.fault is not None:
                return
            self.fault, self._cmd_bytes = reason, data
            self.fault_time_unix = time.time()
        self._send(data)
        if self.on_fault is not None:
            self.on_fault(reason)

    def estop(self, source: str) -> None:
        """Emergency stop: damping, and the loop stops."""
        self.trip(f"emergency stop ({source})")

    # The reader thread -------------------------------------------------------------------
    def _reader(self) -> None:
        stale_s = self.safety.stale_ms * 1e-3
        while not self._stop.is_set():
            self._state_in.wait(0.002)
            # Take even after a timeout: this thread may have waited for the interpreter lock
            # far longer than the wait, and states queued meanwhile are not stale.
            now, samples = self._drain()
            if self._states and self.fault is None:
                self._watch(now, stale_s)
            if samples and self.fault is None:
                self._respond()
            elif samples and self.fault is not None:
                self._send(self.damping_bytes())

    def _respond(self) -> None:
        ramp = self._ramp
        if ramp is not None:
            start, goal, t0, dur = ramp
            s = 1.0 if dur <= 0 else min(1.0, (time.perf_counter() - t0) / dur)
            self._hold(start + s * (goal - start))
            return
        with self._lock:
            data = self._cmd_bytes
        if data is not None:
            self._send(data)

    def _drain(self) -> tuple[float, list]:
        """Take and check every state and torso IMU sample queued (either thread)."""
        with self._take_lock:
            samples = self._state_in.take_stamped()
            for data in self._imu_in.take(1):
                imu = self._imu_codec.decode(data)
                self._acc = imu["accelerometer"].astype(np.float64)
                self._have_imu = True
            now = time.perf_counter()
            for data, stamp_ns in samples:
                self._accept(data, now, stamp_ns)
        return now, samples

    def _accept(self, data: bytes, now: float, stamp_ns: int) -> None:
        try:
            msg = self._state_codec.decode(data)
        except ValueError:
            self.trip("a LowState sample of the wrong size or encoding")
            return
        if not self._state_codec.crc_ok(msg):
            self.trip("a LowState with a CRC error")
            return
        n = self._nj
        q = msg["motor_state.q"][:n].astype(np.float64)
        dq = msg["motor_state.dq"][:n].astype(np.float64)
        quat = msg["imu_state.quaternion"].astype(np.float64)
        gyro = msg["imu_state.gyroscope"].astype(np.float64)
        why = check_state(q, dq, quat, gyro, self._range, self.safety)
        if why is not None:
            self.trip(why)
            return
        tick = int(msg["tick"])
        if self._tick >= 0 and tick > self._tick + 3:
            self.lost_states += (tick - self._tick) // 2 - 1
        if tick != self._tick:
            self._tick_changed_s = now
        offset = now * 1e3 - tick
        if self._tick_offset_ms is None or offset < self._tick_offset_ms:
            self._tick_offset_ms = offset
        with self._lock:
            self._q, self._dq, self._quat, self._gyro = q, dq, quat, gyro
            self._arrival_s, self._tick, self._stamp_ns = now, tick, stamp_ns
            self._cmd["mode_machine"] = msg["mode_machine"]
        self._states += 1

    def _watch(self, now: float, stale_s: float) -> None:
        if now - self._arrival_s > stale_s:
            self.trip(
                f"no LowState for {(now - self._arrival_s) * 1e3:.0f} ms (robot or bridge gone)"
            )
        elif now - self._tick_changed_s > stale_s:
            self.trip(f"LowState frozen: its tick has not advanced for {stale_s * 1e3:.0f} ms")
        elif self._tick_offset_ms is not None and self._arrival_s - self._tick_changed_s < 0.01:
            # How late the newest state was when it arrived (no state: the first check; a
            # repeated tick: the frozen check).
            age_ms = self._arrival_s * 1e3 - self._tick - self._tick_offset_ms
            if age_ms > stale_s * 1e3:
                self.trip(f"LowState {age_ms:.0f} ms old (its tick is behind the clock)")

    def close(self) -> None:
        """Stop the reader thread (the node belongs to the caller)."""
        self._stop.set()
        self._thread.join(1.0)
