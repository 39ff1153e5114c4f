"""Stage 3 (paper 3.3): the per-sample contact state machine.

A sample's normal speed is its velocity along its outward normal; its normal deceleration is
the acceleration against that normal, which is what slows a point moving into a surface. A
contact starts when both speeds are low and the deceleration signature was seen just before;
it ends when the sample drifts away from where it started or slides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bwm.terrain.annotate.config import AnnotateCfg
from bwm.terrain.annotate.geometry import dot3


@dataclass(frozen=True)
class Contacts:
    """Detected contact events, one row per event."""

    sample: np.ndarray
    """Surface sample index, shape (E,)."""
    start: np.ndarray
    """First frame, shape (E,)."""
    end: np.ndarray
    """One past the last frame, shape (E,)."""
    point: np.ndarray
    """Position at the event's deepest frame along its outward normal, metres, (E, 3)."""
    support_normal: np.ndarray
    """Unit normal of the support, opposite to the sample's outward normal, shape (E, 3)."""


def contact_signals(
    vel: np.ndarray, acc: np.ndarray, normal: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normal speed, tangential speed and normal deceleration, each (T, N), from (T, N, 3)."""
    vn = dot3(vel, normal)
    tangential = np.sqrt(np.maximum(dot3(vel, vel) - vn * vn, 0.0))
    decel = -dot3(acc, normal)
    return np.abs(vn), tangential, decel


def _window_count(flags: np.ndarray, window: int) -> np.ndarray:
    """Number of True flags in the `window` frames before each frame, shape (T, N)."""
    t = flags.shape[0]
    c = np.zeros((t + 1, flags.shape[1]), np.int32)
    # c[t] counts frames [0, t). Row by row: a cumsum down axis 0 is five times slower.
    rows = flags.view(np.uint8)
    for i in range(t):
        np.add(c[i], rows[i], out=c[i + 1])
    out = c[:t].copy()
    out[window:] -= c[: max(t - window, 0)]
    return out


def approached(
    pos: np.ndarray, normal: np.ndarray, fps: float, speed_mps: float, window: int
) -> np.ndarray:
    """Whether each sample came in along its outward normal faster than `speed_mps`.

    Over the `window` frames before each frame, shape (T, N), from positions and normals
    (T, N, 3). A hand placed on a top comes down onto it; one hanging still in the air beside a body
    that stops only decelerates with it.
    """
    vel = np.gradient(pos, 1.0 / fps, axis=0)
    return _window_count(dot3(vel, normal) > speed_mps, window) > 0


def run_state_machine(
    pos: np.ndarray, can_start: np.ndarray, sliding: np.ndarray, drift_m: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contact intervals of every sample: (sample, start, end) arrays, ordered by end.

    Args:
        pos: Positions, shape (T, N, 3).
        can_start: Frames where a contact may start, shape (T, N).
        sliding: Frames where a running contact slides, shape (T, N).
        drift_m: Distance from the start position that ends a contact, one for all samples
            or one per sample (N,).
    """
    # A sample that can never start a contact has none; the frame loop skips it.
    cols = np.flatnonzero(can_start.any(axis=0))
    drift = np.broadcast_to(np.asarray(drift_m, float), can_start.shape[1:])[cols]
    sample, start, end = _state_machine(pos[:, cols], can_start[:, cols], sliding[:, cols], drift)
    return cols[sample], start, end


def _state_machine(
    pos: np.ndarray, can_start: np.ndarray, sliding: np.ndarray, drift_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t_len, n = can_start.shape
    active, start = np.zeros(n, bool), np.zeros(n, int)
    anchor = np.zeros((n, 3))
    rows = []
    for t in range(t_len):
        gap = pos[t] - anchor
        drift = dot3(gap, gap) > drift_m**2
        ending = active & (drift | sliding[t])
        idx = np.flatnonzero(ending)
        rows.append(np.stack([idx, start[idx], np.full(len(idx), t)], axis=1))
        active &= ~ending
        new = ~active & can_start[t]
        active |= new
        start[new], anchor[new] = t, pos[t, new]
    idx = np.flatnonzero(active)
    rows.append(np.stack([idx, start[idx], np.full(len(idx), t_len)], axis=1))
    ev = np.concatenate(rows)
    return ev[:, 0], ev[:, 1], ev[:, 2]


def detect_contacts(
    pos: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    normal: np.ndarray,
    cfg: AnnotateCfg,
    hull_depth: np.ndarray | None = None,
    reachable: np.ndarray | None = None,
) -> Contacts:
    """Contact events of all samples from smoothed tracks.

    Args:
        pos: Positions, shape (T, N, 3).
        vel: Velocities, shape (T, N, 3).
        acc: Accelerations, shape (T, N, 3).
        normal: Outward normals, shape (T, N, 3).
        cfg: Thresholds.
        hull_depth: Optional (T, N) depth of each sample below its link's leading surface
            (`replay.hull_depth`); a sample deeper than `cfg.hull_band_m` cannot touch, so
            it neither starts a contact nor keeps one.
        reachable: Optional (T, N) mask of samples close enough to their link's lowest point
            to bear on a support below (`AnnotateCfg.vertical_band_m`); others are treated
            like deep samples.
    """
    exposed = None
    if hull_depth is not None:
        exposed = hull_depth < cfg.hull_band_m
        if reachable is not None:
            exposed &= reachable
    return contacts_from_signals(pos, normal, contact_signals(vel, acc, normal), cfg, exposed)


def contacts_from_signals(
    pos: np.ndarray,
    normal: np.ndarray,
    signals: tuple[np.ndarray, np.ndarray, np.ndarray],
    cfg: AnnotateCfg,
    exposed: np.ndarray | None = None,
    drift_m: np.ndarray | None = None,
    may_start: np.ndarray | None = None,
) -> Contacts:
    """Contact events from the speeds `contact_signals` gives (`replay` computes them fused).

    Args:
        pos: Positions, shape (T, N, 3).
        normal: Outward normals, shape (T, N, 3).
        signals: Normal speed, tangential speed and normal deceleration, each (T, N).
        cfg: Thresholds.
        exposed: Optional (T, N) mask of samples that can touch (within the hull band and
            reachable, see `detect_contacts`); others neither start nor keep a contact.
        drift_m: Optional (N,) drift that ends each sample's contacts (default
            `cfg.drift_m` for all).
        may_start: Optional (T, N) mask of further conditions a start needs (`approached`).
    """
    speed_n, speed_t, decel = signals
    slow = (speed_n < cfg.normal_speed_mps) & (speed_t < cfg.tangential_speed_mps)
    signature = _window_count(decel > cfg.decel_mps2, cfg.decel_window_frames)
    can_start = slow & (signature >= cfg.decel_min_frames)
    leaving = speed_t > cfg.tangential_speed_mps
    if exposed is not None:
        can_start &= exposed
        leaving |= ~exposed
    if may_start is not None:
        can_start &= may_start
    drift = cfg.drift_m if drift_m is None else drift_m
    sample, start, end = run_state_machine(pos, can_start, leaving, drift)
    long = end - start >= cfg.min_contact_frames
    sample, start, end = sample[long], start[long], end[long]
    point, outward = deepest_points(pos, normal, sample, start, end)
    return Contacts(sample, start, end, point, -outward)


def deepest_points(
    pos: np.ndarray, normal: np.ndarray, sample: np.ndarray, start: np.ndarray, end: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each event's position and outward normal at its deepest frame, each (E, 3).

    Deepest is farthest along the outward normal the event started with. A link that rolls
    over a support (a thigh while sitting down) keeps each sample slow for a while after it
    has left the surface; its deepest moment is when it touched, and so is its normal then.
    """
    point, outward = np.empty((len(sample), 3)), np.empty((len(sample), 3))
    for e, (n, s, t) in enumerate(zip(sample, start, end, strict=True)):
        track = pos[s:t, n]
        # Contiguous, so the product is the same whatever the layout of `normal`.
        k = s + int(np.argmax(track @ np.ascontiguousarray(normal[s, n])))
        point[e], outward[e] = pos[k, n], normal[k, n]
    outward /= np.maximum(np.linalg.norm(outward, axis=1, keepdims=True), 1e-12)
    return point, outward
