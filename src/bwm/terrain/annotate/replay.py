"""Stage 2 (paper 3.3): kinematic replay, then Savitzky-Golay smoothing and derivatives.

Everything is computed per geom from the smoothed geom poses (one GEMM per geom and
quantity), and the (T, N, 3) velocities and accelerations are never stored: the contact
stage needs only their normal and tangential speeds and the normal deceleration, (T, N).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.signal import savgol_filter

from bwm.motion.motion import Motion
from bwm.robots.model import RobotModel
from bwm.terrain.annotate.contacts import contact_signals
from bwm.terrain.annotate.geometry import dot3
from bwm.terrain.annotate.sampling import SurfaceSamples

HULL_MARGIN_M = 1e-4
"""Samples whose rigid hull depth is this close to the band, per metre of the largest
coordinate, are tested frame by frame: the float32 rounding of the per-frame depth is below
2e-6 m per metre (a dozen roundings of 6e-8 relative), so this is 50 times that."""


@dataclass(frozen=True)
class Tracks:
    """Per-frame quantities of the N surface samples over T frames."""

    pos: np.ndarray
    """Smoothed positions, metres, (T, N, 3)."""
    normal: np.ndarray
    """Outward unit normals (rotated exactly with the geoms, not smoothed), (T, N, 3)."""
    speed_n: np.ndarray
    """Speed along the outward normal, |v . n|, m/s, (T, N)."""
    speed_t: np.ndarray
    """Speed across the normal, m/s, (T, N)."""
    decel: np.ndarray
    """Normal deceleration -a . n, m/s^2, (T, N)."""
    exposed: np.ndarray
    """Sample within the hull band of its link's leading surface (`hull_depth`), (T, N)."""
    height: np.ndarray
    """Height of the sample above its link's lowest point, (T, N), metres."""


def geom_poses(rm: RobotModel, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """World poses of the collision geoms per frame, by kinematic replay in MuJoCo.

    The same `mj_kinematics` values as `forward_kinematics`, without the body velocities and
    quaternion continuity this stage does not use.

    Returns:
        Geom centres (T, G, 3) and rotations (T, G, 3, 3).
    """
    model, data = rm.model, mujoco.MjData(rm.model)
    qpos = rm.qpos(motion.root_pos_w, motion.root_quat_w, motion.joint_pos)
    geoms = rm.collision_geom_ids
    t = motion.num_frames
    xpos, xmat = np.empty((t, len(geoms), 3)), np.empty((t, len(geoms), 9))
    for i in range(t):
        data.qpos[:] = qpos[i]
        mujoco.mj_kinematics(model, data)
        xpos[i], xmat[i] = data.geom_xpos[geoms], data.geom_xmat[geoms]
    return xpos, xmat.reshape(t, len(geoms), 3, 3)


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
    for k in np.unique(samples.link):
        cols = np.flatnonzero(samples.link == k)
        geoms = np.unique(samples.geom[cols])
        out[:, cols] = _link_depth(geoms, a, b, radius, pos[:, cols], normal[:, cols])
    return out


def _link_depth(geoms, a, b, radius, pos, normal) -> np.ndarray:
    """`hull_depth` of samples (T, K, 3) of one link whose collision geoms are `geoms`."""
    a, b, radius = a.astype(pos.dtype), b.astype(pos.dtype), radius.astype(pos.dtype)
    reach = np.full(normal.shape[:2], -np.inf, pos.dtype)
    for g in geoms:
        c, h = 0.5 * (a[:, g] + b[:, g]), 0.5 * (b[:, g] - a[:, g])
        extent = dot3(normal, c[:, None]) + np.abs(dot3(normal, h[:, None])) + radius[g]
        np.maximum(reach, extent, out=reach)
    return reach - dot3(pos, normal)


def hull_exposed(
    samples: SurfaceSamples,
    segments: tuple[np.ndarray, np.ndarray, np.ndarray],
    pos: np.ndarray,
    normal: np.ndarray,
    band_m: float,
) -> np.ndarray:
    """`hull_depth(...) < band_m` per frame, (T, N), at the cost of a few samples.

    A link is rigid and each sample's normal turns with it, so a sample's hull depth is the
    same at every frame up to rounding: it is taken once, in float64 at frame 0, and only
    samples within `HULL_MARGIN_M` of the band are evaluated per frame (exactly as
    `hull_depth` does), so the mask is the same as evaluating all of them.

    Args:
        samples: The surface samples.
        segments: Primitive axis starts (T, G, 3), ends (T, G, 3) and radii (G,).
        pos: Raw sample positions (T, N, 3), float32.
        normal: Sample normals (T, N, 3), float32.
        band_m: The hull band (`AnnotateCfg.hull_band_m`).
    """
    a, b, r = segments
    if pos.shape[0] == 0:
        return np.zeros(pos.shape[:2], bool)
    p0, n0 = pos[:1].astype(np.float64), normal[:1].astype(np.float64)
    depth0 = hull_depth(samples, a[:1], b[:1], r, p0, n0)[0]
    margin = HULL_MARGIN_M * (1.0 + float(np.abs(a).max()))
    out = np.repeat((depth0 < band_m)[None], pos.shape[0], axis=0)
    for k in np.unique(samples.link):
        on_link = samples.link == k
        near = np.flatnonzero(on_link & (np.abs(depth0 - band_m) < margin))
        if len(near):
            # The depth is over all the link's geoms, not only those of the near samples.
            geoms = np.unique(samples.geom[on_link])
            depth = _link_depth(geoms, a, b, r, pos[:, near], normal[:, near])
            out[:, near] = depth < band_m
    return out


def link_height(
    samples: SurfaceSamples, a: np.ndarray, b: np.ndarray, radius: np.ndarray, z: np.ndarray
) -> np.ndarray:
    """Height of each sample above the lowest point of its link, shape (T, N).

    Args:
        samples: The surface samples.
        a: Primitive axis starts (T, G, 3).
        b: Primitive axis ends (T, G, 3).
        radius: Primitive radii (G,).
        z: Sample heights (T, N) (or positions (T, N, 3)).
    """
    z = z[..., 2] if z.ndim == 3 else z
    bottom = np.minimum(a[..., 2], b[..., 2]) - radius
    out = np.empty(z.shape)
    for k in np.unique(samples.link):
        cols = _columns(samples.link == k)
        geoms = np.unique(samples.geom[cols])
        out[:, cols] = z[:, cols] - bottom[:, geoms].min(axis=1, keepdims=True)
    return out


def _columns(mask: np.ndarray) -> slice | np.ndarray:
    """The indices where `mask` is True, as a slice when they are a run (no gather copy)."""
    idx = np.flatnonzero(mask)
    if len(idx) and idx[-1] - idx[0] + 1 == len(idx):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


def _geom_runs(samples: SurfaceSamples) -> list[tuple[int, int, int]]:
    """(geom, first, one past last) of each run of samples on one geom."""
    starts = np.flatnonzero(np.diff(samples.geom, prepend=-1))
    ends = [*starts[1:], samples.num_points]
    return [(int(samples.geom[lo]), lo, hi) for lo, hi in zip(starts, ends, strict=True)]


def _rotate(xmat: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Rotations (T, 3, 3) times local vectors (K, 3), one GEMM, as `to_world`: (T, 3, K)."""
    t = xmat.shape[0]
    return (xmat.astype(np.float32).reshape(t * 3, 3) @ local.T).reshape(t, 3, -1)


def replay(
    samples: SurfaceSamples,
    poses: tuple[np.ndarray, np.ndarray],
    segments: tuple[np.ndarray, np.ndarray, np.ndarray],
    fps: float,
    window_s: float,
    order: int,
    hull_band_m: float,
) -> Tracks:
    """Per-frame positions, normals and contact speeds of every sample.

    Args:
        samples: The surface samples.
        poses: Collision geom centres (T, G, 3) and rotations (T, G, 3, 3).
        segments: Primitive axis starts (T, G, 3), ends (T, G, 3) and radii (G,).
        fps: Frame rate.
        window_s: Savitzky-Golay window.
        order: Savitzky-Golay order.
        hull_band_m: Hull band of `Tracks.exposed`.
    """
    xpos, xmat = poses
    t, g, n = xpos.shape[0], xpos.shape[1], samples.num_points
    # Smoothing is linear and each sample is a fixed point of its geom, so filtering the geom
    # poses (G x 12 columns) and mapping them equals filtering every sample (N x 3 columns).
    flat = np.concatenate([xpos.reshape(t, -1), xmat.reshape(t, -1)], axis=1)
    smooth = [
        (s[:, : 3 * g].reshape(t, g, 3), s[:, 3 * g :].reshape(t, g, 3, 3))
        for s in smooth_tracks(flat, fps, window_s, order)
    ]
    # Float32 is ample (0.1 um at 2 m) and halves the time of these (T, N) stages; the raw
    # positions and normals are kept component-major, (T, 3, N), as the GEMMs give them.
    raw, normal = np.empty((2, t, 3, n), np.float32)
    pos, speeds = np.empty((t, n, 3), np.float32), np.empty((3, t, n), np.float32)
    for gi, lo, hi in _geom_runs(samples):
        local = np.concatenate([samples.local_pos[lo:hi], samples.local_normal[lo:hi]])
        local = local.astype(np.float32)
        moved, k = _rotate(xmat[:, gi], local), hi - lo
        raw[:, :, lo:hi] = moved[:, :, :k] + xpos[:, gi, :, None]
        normal[:, :, lo:hi] = moved[:, :, k:]
        pos[:, lo:hi], speeds[:, :, lo:hi] = _smoothed_block(
            [(p[:, gi], m[:, gi]) for p, m in smooth], local[:k], moved[:, :, k:]
        )
    raw_aos, normal_aos = raw.transpose(0, 2, 1), normal.transpose(0, 2, 1)
    exposed = hull_exposed(samples, segments, raw_aos, normal_aos, hull_band_m)
    height = link_height(samples, *segments, raw[:, 2])
    return Tracks(pos, normal_aos, *speeds, exposed, height)


def _smoothed_block(smooth, local: np.ndarray, normal: np.ndarray):
    """Smoothed positions (T, K, 3) and the three contact signals (3, T, K) of one geom's samples.

    Args:
        smooth: Smoothed, first- and second-derivative (centre (T, 3), rotation (T, 3, 3))
            of the geom.
        local: The samples' local positions (K, 3), float32.
        normal: Their world normals (T, 3, K), float32.
    """
    (sp, sr), (vp, vr), (ap, ar) = smooth
    pos = _rotate(sr, local).transpose(0, 2, 1) + sp[:, None]
    # Velocities and accelerations as `to_world` maps them (float32), used only here.
    vel = (_rotate(vr, local) + vp[:, :, None]).astype(np.float32).transpose(0, 2, 1)
    acc = (_rotate(ar, local) + ap[:, :, None]).astype(np.float32).transpose(0, 2, 1)
    return pos, contact_signals(vel, acc, normal.transpose(0, 2, 1))
