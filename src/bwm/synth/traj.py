"""Trajectory primitives for procedural motions: minimum-jerk blends, footholds, swings.

Everything is in a local frame where the robot starts at the origin facing +x; a clip builder
turns the local plan into the world frame with one yaw and offset at the end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PLANT_SWITCH = 1.0
"""Swing phase from which the body plans around the landing foothold instead of the old one."""
PLANT_SWITCH_DOWN = 0.3
"""The same for a step down: the body shifts back over the lower foothold early, so the
descending leg reaches down straight instead of swinging its knee into the edge it leaves."""


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk blend 10s^3 - 15s^4 + 6s^5 of a phase clipped to [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


@dataclass(frozen=True)
class Foothold:
    """Where one foot rests: ankle position (3,) in metres and yaw in radians."""

    pos: np.ndarray
    yaw: float = 0.0


@dataclass(frozen=True)
class Step:
    """One swing: which foot (0 left, 1 right), where it lands, when and how high it lifts."""

    foot: int
    target: Foothold
    start_s: float
    duration_s: float
    clearance_m: float = 0.07


def swing(p0: np.ndarray, p1: np.ndarray, s: np.ndarray, top_m: float) -> np.ndarray:
    """Ankle path of one swing from `p0` to `p1` (3,) over phase `s` (T,), shape (T, 3).

    The foot rises to `top_m` in the first half and descends in the second; the horizontal
    motion runs in the middle 60% so the foot is high before it moves over an edge and over
    its target before it comes down, which also gives touchdown a clear vertical deceleration.
    """
    h = min_jerk((s - 0.2) / 0.6)[:, None]
    out = p0 + h * (p1 - p0)
    up = p0[2] + (top_m - p0[2]) * min_jerk(s / 0.5)
    down = top_m + (p1[2] - top_m) * min_jerk((s - 0.5) / 0.5)
    out[:, 2] = np.where(s < 0.5, up, down)
    return out


def foot_tracks(
    start: tuple[Foothold, Foothold], steps: list[Step], t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ankle positions (2, T, 3), yaws (2, T) and planted positions (2, T, 3) through steps.

    Steps must not overlap for the same foot; between steps a foot stays exactly still. The
    planted position of a swinging foot is where it took off until `PLANT_SWITCH` of its
    swing, then where it lands.
    """
    pos = np.stack([np.tile(f.pos, (len(t), 1)) for f in start]).astype(float)
    planted = pos.copy()
    yaw = np.stack([np.full(len(t), f.yaw) for f in start])
    for st in sorted(steps, key=lambda s: s.start_s):
        f = st.foot
        i0 = int(np.searchsorted(t, st.start_s))
        p0, y0 = pos[f, i0].copy(), yaw[f, i0]
        s = (t - st.start_s) / st.duration_s
        top = max(p0[2], st.target.pos[2]) + st.clearance_m
        live = s >= 0
        pos[f, live] = swing(p0, np.asarray(st.target.pos, float), s[live], top)
        yaw[f, live] = y0 + (st.target.yaw - y0) * min_jerk(s[live])
        switch = PLANT_SWITCH_DOWN if st.target.pos[2] < p0[2] - 0.05 else PLANT_SWITCH
        planted[f, live] = np.where((s[live] >= switch)[:, None], st.target.pos, p0)
    return pos, yaw, planted


def smooth(x: np.ndarray, fps: float, window_s: float) -> np.ndarray:
    """Moving average along time (axis 0) with edge padding; window in seconds."""
    n = max(1, round(window_s * fps)) | 1
    pad = np.pad(x, [(n // 2, n // 2)] + [(0, 0)] * (x.ndim - 1), mode="edge")
    kernel = np.ones(n) / n
    return np.apply_along_axis(lambda c: np.convolve(c, kernel, mode="valid"), 0, pad)


def yaw_quat(yaw: np.ndarray, pitch: np.ndarray | float = 0.0) -> np.ndarray:
    """Quaternions w, x, y, z of yaw then pitch (intrinsic z-y), shape (..., 4)."""
    yaw = np.asarray(yaw, float)
    pitch = np.broadcast_to(np.asarray(pitch, float), yaw.shape)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    return np.stack([cy * cp, -sy * sp, cy * sp, sy * cp], axis=-1)
