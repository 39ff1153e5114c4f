"""Safety of commands to a real G1: limits on every PD target, checks on every LowState.

`CommandLimits.clip` bounds each joint target three ways before it is sent, counting every
value it changes: the joint's range (position), the change since the previous target over one
control period at the motor's velocity limit (velocity), and the PD torque it asks for at the
measured joint angle, kp |q* - q| within the effort limit (torque). `check_state` refuses a
LowState with a non-finite value or a value no G1 can report (the reason names the field).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class SafetyCfg:
    """Thresholds of the deploy side's watchdog and the start-up ramp."""

    stale_ms: float = 50.0
    """State older than this (no new LowState, its tick not advancing, or its tick this far
    behind the clock): damping."""
    start_timeout_s: float = 5.0
    """No LowState for this long at start: refuse to start."""
    ramp_s: float = 2.0
    """From the measured pose to the first target over this time, before the policy starts
    (0: start the policy at once, for a robot already in the start pose)."""
    overrun_ticks: int = 5
    """Policy steps in a row later than 1.5 control periods: damping."""
    damping_kd_scale: float = 1.0
    """Damping mode: kp = 0 and kd = this x the robot's PD damping gain, tau = 0."""
    max_joint_speed_rad_s: float = 40.0
    """A reported joint velocity beyond this is out of range."""
    max_gyro_rad_s: float = 35.0
    """A reported pelvis angular velocity beyond this (about 2000 deg/s) is out of range."""
    joint_range_margin_rad: float = 0.2
    """A reported joint angle further than this outside its range is out of range."""
    velocity_limit_scale: float = 1.0
    """Target change per period allowed: this x the motor velocity limit x the period."""

    def __post_init__(self) -> None:
        if not (self.stale_ms > 0 and self.start_timeout_s > 0 and self.ramp_s >= 0):
            raise ValueError(f"bad safety config: {self}")
        if self.overrun_ticks < 1 or self.damping_kd_scale < 0 or self.velocity_limit_scale <= 0:
            raise ValueError(f"bad safety config: {self}")


class CommandLimits:
    """Per-joint position, velocity and torque limits on PD targets (module docstring)."""

    def __init__(
        self,
        joint_range_rad: np.ndarray,
        velocity_limit_rad_s: np.ndarray,
        effort_limit_nm: np.ndarray,
        kp: np.ndarray,
        period_s: float,
        velocity_scale: float = 1.0,
    ) -> None:
        """Limits from (J, 2) ranges, (J,) velocity and effort limits, gains and the period."""
        self.lo, self.hi = joint_range_rad[:, 0], joint_range_rad[:, 1]
        self.step_rad = velocity_scale * velocity_limit_rad_s * period_s
        self.torque_rad = effort_limit_nm / np.maximum(kp, 1e-9)
        self.clipped = {"position": 0, "velocity": 0, "torque": 0}
        """Joint values changed so far, per limit."""

    def clip(self, target: np.ndarray, previous: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """`target` (J,) within the limits, given the previous target and the measured angles."""
        out = target
        for kind, lo, hi in (
            ("position", self.lo, self.hi),
            ("velocity", previous - self.step_rad, previous + self.step_rad),
            ("torque", measured - self.torque_rad, measured + self.torque_rad),
        ):
            bounded = np.clip(out, lo, hi)
            self.clipped[kind] += int(np.count_nonzero(bounded != out))
            out = bounded
        return out


def check_state(
    q: np.ndarray,
    dq: np.ndarray,
    quat: np.ndarray,
    gyro: np.ndarray,
    joint_range_rad: np.ndarray,
    cfg: SafetyCfg,
) -> str | None:
    """Why a LowState's joints (J,), IMU quaternion and gyro cannot be trusted; None if fine."""
    for name, value in (("joint q", q), ("joint dq", dq), ("IMU quaternion", quat), ("gyro", gyro)):
        if not np.all(np.isfinite(value)):
            return f"LowState {name} is not finite (joint {int(np.argmin(np.isfinite(value)))})"
    outside = (q < joint_range_rad[:, 0] - cfg.joint_range_margin_rad) | (
        q > joint_range_rad[:, 1] + cfg.joint_range_margin_rad
    )
    if outside.any():
        j = int(np.argmax(outside))
        return f"LowState joint {j} angle {q[j]:.2f} rad is outside its range"
    if np.abs(dq).max() > cfg.max_joint_speed_rad_s:
        return f"LowState joint {int(np.abs(dq).argmax())} velocity is out of range"
    if abs(float(np.linalg.norm(quat)) - 1.0) > 0.05:
        return "LowState IMU quaternion is not a unit quaternion"
    if np.abs(gyro).max() > cfg.max_gyro_rad_s:
        return "LowState gyro is out of range"
    return None
