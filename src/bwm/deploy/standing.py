"""Waiting without dropping the robot: the policy tracks a standing reference, and falls count.

While no frames drive the loop (waiting for the first ones, or a stream that paused), a PD
hold of the default stand lets a G1 fall within a second: the policy was never trained to be
switched off. With `LoopCfg.wait = "policy"` the loop instead keeps stepping the policy on
`StandingReference`, frames that settle from the pose the robot had when the wait began into
the default stand, at that place and heading (smoothstep over `settle_s`; the root height to
the default one, the trunk upright), and returns to the stream through a behaviour switch.

`fallen` is the live fall criterion the loop's report counts: the pelvis below
`fall_height_m` or the trunk tilted more than `fall_tilt_deg` from upright.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from bwm.deploy.messages import Frame
from bwm.deploy.window import FrameBuffer, WindowBuilder


@dataclass(frozen=True, kw_only=True)
class StandingCfg:
    """The standing reference and the fall criterion."""

    settle_s: float = 1.0
    """From the robot's pose into the default stand over this time."""
    fall_height_m: float = 0.45
    """A pelvis lower than this is a fall."""
    fall_tilt_deg: float = 60.0
    """A trunk tilted more than this from upright is a fall."""

    def __post_init__(self) -> None:
        if not (self.settle_s > 0 and self.fall_height_m > 0 and 0 < self.fall_tilt_deg < 180):
            raise ValueError(f"bad standing config: {self}")


def _yaw_quat(quat: np.ndarray) -> np.ndarray:
    """The heading-only part (w, x, y, z) of a w, x, y, z quaternion."""
    w, x, y, z = quat
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def fallen(qpos: np.ndarray, cfg: StandingCfg) -> bool:
    """Whether a robot at qpos (nq,: pelvis position, then w, x, y, z) has fallen."""
    _, x, y, _ = qpos[3:7] / np.linalg.norm(qpos[3:7])
    up_z = 1.0 - 2.0 * (x * x + y * y)  # the pelvis z axis's vertical component
    tilted = up_z < math.cos(math.radians(cfg.fall_tilt_deg))
    return bool(qpos[2] < cfg.fall_height_m or tilted)


class StandingReference:
    """Frames from a start pose into the default stand; builds the window the policy tracks."""

    def __init__(self, robot, cfg: StandingCfg, control_dt_s: float, window_frames: int) -> None:
        """Fix the stand (the robot's default joints and pelvis height) and the window size."""
        self.cfg, self.dt_s, self.frames = cfg, control_dt_s, window_frames
        self._stand = np.asarray(robot.default_joint_pos_rad, dtype=np.float64)
        self._height = float(robot.default_root_height_m)
        self._buffer = FrameBuffer(window_frames + 1, robot.num_joints)
        self._start: Frame | None = None
        self._tau = 0.0

    @property
    def started(self) -> bool:
        """Whether `restart` has been called since the last `stop`."""
        return self._start is not None

    def restart(self, root_pos: np.ndarray, root_quat: np.ndarray, joints: np.ndarray) -> None:
        """Settle from this pose (pelvis (3,), w, x, y, z (4,), joints (J,)) from now on."""
        q = np.asarray(root_quat, dtype=np.float64)
        self._start = Frame(np.array(root_pos, dtype=np.float64), q / np.linalg.norm(q),
                            np.array(joints, dtype=np.float64))  # fmt: skip
        self._tau = 0.0

    def stop(self) -> None:
        """Forget the start pose (the stream drives again)."""
        self._start = None

    def frame(self, tau_s: float) -> Frame:
        """The reference `tau_s` seconds after the restart."""
        assert self._start is not None
        pos0, quat0, joints0 = self._start
        u = min(1.0, max(0.0, tau_s / self.cfg.settle_s))
        s = u * u * (3.0 - 2.0 * u)  # smoothstep: no jump in velocity at either end
        goal = _yaw_quat(quat0)
        if float(np.dot(goal, quat0)) < 0:
            goal = -goal
        quat = (1 - s) * quat0 + s * goal
        pos = np.array([pos0[0], pos0[1], (1 - s) * pos0[2] + s * self._height])
        return Frame(pos, quat / np.linalg.norm(quat), (1 - s) * joints0 + s * self._stand)

    def window(
        self, builder: WindowBuilder, robot_root_pos_w: torch.Tensor, robot_root_mat_w: torch.Tensor
    ) -> torch.Tensor:
        """c_t (1, W * 44) of the next W frames, then one control period on."""
        self._buffer.clear()
        for k in range(self.frames + 1):
            self._buffer.push(self.frame(self._tau + k * self.dt_s))
        self._tau += self.dt_s
        return builder.build(self._buffer, 0, robot_root_pos_w, robot_root_mat_w)
