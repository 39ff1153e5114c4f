"""Stage 2 (paper 3.3): kinematic replay, then Savitzky-Golay smoothing and derivatives."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from bwm.motion.kinematics import MotionKinematics
from bwm.terrain.annotate.sampling import SurfaceSamples, to_world


@dataclass(frozen=True)
class Tracks:
    """World trajectories of the surface samples, each shape (T, N, 3)."""

    pos: np.ndarray
    """Smoothed positions, metres."""
    vel: np.ndarray
    """Velocities, m/s."""
    acc: np.ndarray
    """Accelerations, m/s^2."""
    normal: np.ndarray
    """Outward unit normals (rotated exactly with the geoms, not smoothed)."""
    hull_depth: np.ndarray
    """How far the sample's link reaches beyond the sample along its normal, (T, N), metres."""
    height: np.ndarray
    """Height of the sample above its link's lowest point, (T, N), metres."""


def smooth_tracks(
    pos: np.ndarray, fps: float, window_s: float, order: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Savitzky-Golay positions, velocities and accelerations of (T, ...) tracks.

    The window is clamped to the clip length (odd, above the order) so short clips work.
    """
    t = pos.shape[0]
    win = max(order + 2, round(window_s * fps)) | 1
    win = min(win, t if t % 2 else t - 1)
    if win <= order:
        zero = np.zeros_like(pos)
        return pos.copy(), zero, zero.copy()
    kw = {"window_length": win, "polyorder": order, "axis": 0, "mode": "interp"}
    dt = 1.0 / fps
    return (
        savgol_filter(pos, **kw),
        savgol_filter(pos, deriv=1, delta=dt, **kw),
        savgol_filter(pos, deriv=2, delta=dt, **kw),
    )


def dot3(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Dot products over a last axis of length 3, broadcasting (..., 3) to (...).

    Written out because NumPy reductions over a length-3 axis are several times slower.
    """
    return x[..., 0] * y[..., 0] + x[..., 1] * y[..., 1] + x[..., 2] * y[..., 2]


def hull_depth(
    samples: SurfaceSamples,
    a: np.ndarray,
    b: np.ndarray,
    radius: np.ndarray,
    pos: np.ndarray,
    normal: np.ndarray,
) -> np.ndarray:
    """Depth of each sample below its link's extreme point along the sample's normal, (T, N).

    The extreme of a capsule along a unit direction d is c.d + |h.d| + r (c the centre, h the
    half axis), so this is exact and needs no other samples. Zero means the sample is the
    part of its link that leads in that direction, the only part that can touch a support
    there; a sample between two capsules, or the heel of a foot pivoting on its toe, is deep.
    """
    out = np.empty(pos.shape[:2], pos.dtype)
    a, b, radius = a.astype(pos.dtype), b.astype(pos.dtype), radius.astype(pos.dtype)
    for k in np.unique(samples.link):
        cols = np.flatnonzero(samples.link == k)
        geoms = np.unique(samples.geom[cols])
        n = normal[:, cols]
        reach = np.full(n.shape[:2], -np.inf, pos.dtype)
        for g in geoms:
            c, h = 0.5 * (a[:, g] + b[:, g]), 0.5 * (b[:, g] - a[:, g])
            extent = dot3(n, c[:, None]) + np.abs(dot3(n, h[:, None])) + radius[g]
            np.maximum(reach, extent, out=reach)
        out[:, cols] = reach - dot3(pos[:, cols], n)
    return out


def link_height(
    samples: SurfaceSamples, a: np.ndarray, b: np.ndarray, radius: np.ndarray, pos: np.ndarray
) -> np.ndarray:
    """Height of each sample above the lowest point of its link, shape (T, N)."""
    bottom = np.minimum(a[..., 2], b[..., 2]) - radius
    out = np.empty(pos.shape[:2])
    for k in np.unique(samples.link):
        cols = np.flatnonzero(samples.link == k)
        geoms = np.unique(samples.geom[cols])
        out[:, cols] = pos[:, cols, 2] - bottom[:, geoms].min(axis=1, keepdims=True)
    return out


def replay(
    samples: SurfaceSamples,
    kin: MotionKinematics,
    segments: tuple[np.ndarray, np.ndarray, np.ndarray],
    fps: float,
    window_s: float,
    order: int,
) -> Tracks:
    """Per-frame world positions, normals, velocities and accelerations of every sample.

    Args:
        samples: The surface samples.
        kin: Forward kinematics of the clip.
        segments: Primitive axis starts (T, G, 3), ends (T, G, 3) and radii (G,).
        fps: Frame rate.
        window_s: Savitzky-Golay window.
        order: Savitzky-Golay order.
    """
    # Float32 is ample (0.1 um at 2 m) and halves the time of these (T, N) stages.
    raw, normal = to_world(samples, kin.geom_xpos, kin.geom_xmat, np.float32)
    depth = hull_depth(samples, *segments, raw, normal)
    height = link_height(samples, *segments, raw)
    # Smoothing is linear and each sample is a fixed point of its geom, so filtering the geom
    # poses (G x 12 columns) and mapping them equals filtering every sample (N x 3 columns).
    t, g = kin.geom_xpos.shape[:2]
    poses = np.concatenate([kin.geom_xpos.reshape(t, -1), kin.geom_xmat.reshape(t, -1)], axis=1)
    out = []
    for smoothed in smooth_tracks(poses, fps, window_s, order):
        xpos, xmat = smoothed[:, : 3 * g].reshape(t, g, 3), smoothed[:, 3 * g :].reshape(t, g, 3, 3)
        out.append(to_world(samples, xpos, xmat, np.float32)[0])
    return Tracks(*out, normal, depth, height)
