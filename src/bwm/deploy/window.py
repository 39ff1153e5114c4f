"""The reference window c_t of paper 3.2 built from a live command stream.

Frames arrive one per control step and are kept in a fixed ring buffer (`FrameBuffer`). The loop
plays the stream `lookahead_frames` behind its newest frame, so that at step t with current
reference frame c the window's frames c + 1 .. c + 10 have mostly already arrived. With the
default look-ahead of 10 frames (0.2 s of added latency) the window is entirely real data.

Extrapolation, for frames past the newest one (a source that cannot see ahead, a look-ahead
below 10, or a late frame): joint angles and root orientation are held at the newest frame and
the root position continues at the newest frame-to-frame displacement (constant velocity), so
block (iii) keeps the last commanded speed instead of reading a sudden stop. Before the oldest
kept frame the buffer is clamped, as training clamps at the start of a clip.

The window itself is computed by `bwm.observations.reference_window` and `mask_block_iv`,
the very functions training uses; block (iv) is zero throughout (deployment, paper 3.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from bwm.deploy.sources import Frame
from bwm.observations import mask_block_iv, reference_window


@dataclass(frozen=True, kw_only=True)
class WindowCfg:
    """How the window is taken from the stream."""

    window_frames: int = 10  # paper 3.2
    """Future frames in c_t."""
    lookahead_frames: int = 10
    """The loop plays this many frames behind the newest received one (0.02 s each)."""
    buffer_frames: int = 256
    """Ring buffer capacity; must exceed the look-ahead plus the window."""

    def __post_init__(self) -> None:
        if self.window_frames < 1 or self.lookahead_frames < 0:
            raise ValueError(f"bad window config: {self}")
        if self.buffer_frames < self.lookahead_frames + self.window_frames + 2:
            raise ValueError("buffer_frames must exceed lookahead_frames + window_frames + 1")


class FrameBuffer:
    """The last `capacity` frames of a stream, indexed by arrival count (0, 1, 2, ...).

    Each frame's root rotation matrix is made once, when it is pushed (`mujoco.mju_quat2Mat`,
    a microsecond), so building a window takes the W + 1 frames it reads in a few array gathers
    instead of converting W + 1 quaternions at every step.
    """

    def __init__(self, capacity: int, num_joints: int) -> None:
        """Allocate the ring once."""
        self.capacity = capacity
        self.pos = np.zeros((capacity, 3))
        self.quat = np.zeros((capacity, 4))
        self.mat = np.zeros((capacity, 3, 3))
        self.joints = np.zeros((capacity, num_joints))
        self.count = 0

    @property
    def newest(self) -> int:
        """Index of the newest frame (-1 while empty)."""
        return self.count - 1

    @property
    def oldest(self) -> int:
        """Index of the oldest frame still kept."""
        return max(0, self.count - self.capacity)

    def push(self, frame: Frame) -> None:
        """Append one frame, overwriting the oldest when full."""
        i = self.count % self.capacity
        self.pos[i], self.quat[i], self.joints[i] = frame
        mujoco.mju_quat2Mat(self.mat[i].reshape(9), self.quat[i])
        self.count += 1

    def clear(self) -> None:
        """Forget every frame (a new stream starts at index 0)."""
        self.count = 0

    def take(self, first: int, pos: np.ndarray, mat: np.ndarray, joints: np.ndarray) -> None:
        """Write frames first, first + 1, ... into the rows of pos (n, 3), mat (n, 3, 3), joints.

        Indices before the oldest kept frame are clamped to it; past the newest frame joints and
        orientation hold and the root continues at the newest frame-to-frame displacement.
        """
        n, index = self.newest, np.arange(first, first + len(pos))
        rows = self._rows(index)
        self.pos.take(rows, axis=0, out=pos)
        self.mat.take(rows, axis=0, out=mat)
        self.joints.take(rows, axis=0, out=joints)
        if index[-1] > n > self.oldest:
            # Constant velocity: the newest displacement, repeated once per frame ahead.
            step = self.pos[n % self.capacity] - self.pos[(n - 1) % self.capacity]
            pos += np.maximum(index - n, 0)[:, None] * step

    def gather(self, index: int, pos: np.ndarray, quat: np.ndarray, joints: np.ndarray) -> None:
        """Write frame `index` into the given rows as `take` does, with its quaternion."""
        mat = np.empty((1, 3, 3))
        self.take(index, pos[None], mat, joints[None])
        quat[:] = self.quat[self._rows(index)]

    def _rows(self, index: int | np.ndarray) -> np.ndarray:
        """Ring rows of frame indices (int or array), clamped to the kept frames."""
        return np.clip(index, self.oldest, self.newest) % self.capacity


class WindowBuilder:
    """Builds c_t (1, 440) from a `FrameBuffer` and the robot's root pose, into fixed buffers."""

    def __init__(self, cfg: WindowCfg, num_joints: int) -> None:
        """Allocate the W + 1 frames a window reads (frames c .. c + W)."""
        self.cfg = cfg
        n = cfg.window_frames + 1
        self._pos = np.zeros((n, 3))
        self._mat = np.zeros((n, 3, 3))
        self._joints = np.zeros((n, num_joints))
        self._num_joints = num_joints
        self._hidden = torch.zeros(1, dtype=torch.bool)

    def build(
        self,
        buffer: FrameBuffer,
        current: int,
        robot_root_pos_w: torch.Tensor,
        robot_root_mat_w: torch.Tensor,
    ) -> torch.Tensor:
        """c_t for current reference frame `current`: frames current + 1 .. current + W.

        Args:
            buffer: The stream's frames (not empty).
            current: Index of the current reference frame in `buffer`.
            robot_root_pos_w: (1, 3).
            robot_root_mat_w: (1, 3, 3).

        Returns:
            (1, W * 44) float32, block (iv) zero.
        """
        buffer.take(current, self._pos, self._mat, self._joints)
        f32 = torch.float32
        pos = torch.from_numpy(self._pos).to(f32)
        mat = torch.from_numpy(self._mat).to(f32)
        joints = torch.from_numpy(self._joints).to(f32)
        clean = reference_window(
            joints[None, 1:],
            pos[None, 1:],
            mat[None, 1:],
            pos[None, :-1],
            mat[None, :-1],
            robot_root_pos_w,
            robot_root_mat_w,
        )
        return mask_block_iv(clean, self._hidden, self._num_joints)

    def frame(self, buffer: FrameBuffer, index: int) -> Frame:
        """One (possibly extrapolated) frame as a copy, for the viewer's ghost."""
        out = Frame(np.zeros(3), np.zeros(4), np.zeros(self._joints.shape[1]))
        buffer.gather(index, *out)
        return out
