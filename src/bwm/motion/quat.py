"""Quaternion helpers over NumPy arrays. Order is w, x, y, z (MuJoCo's) everywhere in bwm.

Conversions to x, y, z, w happen only in readers and writers (`to_xyzw`, `from_xyzw`).
Rotation algebra beyond these few lines goes through scipy's `Rotation` (`scalar_first=True`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def from_xyzw(q: np.ndarray) -> np.ndarray:
    """x, y, z, w -> w, x, y, z, shape (..., 4)."""
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def to_xyzw(q: np.ndarray) -> np.ndarray:
    """w, x, y, z -> x, y, z, w, shape (..., 4)."""
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def rotation(q: np.ndarray) -> Rotation:
    """Scipy Rotation from w, x, y, z quaternions, shape (N, 4)."""
    return Rotation.from_quat(np.asarray(q).reshape(-1, 4), scalar_first=True)


def continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along time so consecutive quaternions lie in one hemisphere, shape (T, 4)."""
    q = np.array(q, dtype=np.float64, copy=True)
    dots = np.einsum("ti,ti->t", q[1:], q[:-1])
    flips = np.cumprod(np.where(dots < 0.0, -1.0, 1.0))
    q[1:] *= flips[:, None]
    return q


def angular_velocity_w(q: np.ndarray, fps: float) -> np.ndarray:
    """World-frame angular velocity of a quaternion trajectory by central differences.

    Args:
        q: Orientations w, x, y, z, shape (T, ..., 4).
        fps: Frame rate in Hz.

    Returns:
        Angular velocity in rad/s, shape (T, ..., 3); one-sided at the ends.
    """
    shape = q.shape
    if shape[0] < 2:
        return np.zeros((*shape[:-1], 3))
    flat = q.reshape(shape[0], -1, 4)
    out = np.empty((shape[0], flat.shape[1], 3))
    for j in range(flat.shape[1]):
        r = rotation(flat[:, j])
        # Rotation vector of q[t+1] q[t]^-1 is the world-frame rotation over one frame.
        step = (r[1:] * r[:-1].inv()).as_rotvec() * fps
        out[1:-1, j] = 0.5 * (step[1:] + step[:-1])
        out[0, j], out[-1, j] = step[0], step[-1]
    return out.reshape(*shape[:-1], 3)
