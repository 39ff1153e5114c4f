"""Exact signed distances between the robot's collision primitives and points or boxes.

The G1's collision geometry is capsules and spheres; both are a segment plus a radius (a sphere
has a zero-length segment), so every query reduces to a distance to a segment. All functions
broadcast over leading dimensions and are plain NumPy.
"""

from __future__ import annotations

import mujoco
import numpy as np

from bwm.robots.model import RobotModel

GOLDEN_ITERS = 30
"""Golden-section steps for segment-box distances: the bracket shrinks to 0.618^30 ~ 5e-7
of the segment (0.1 um on the G1's longest capsule)."""


def geom_segments(
    rm: RobotModel, geom_xpos: np.ndarray, geom_xmat: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Axis end points and radii of the collision geoms.

    Args:
        rm: Robot model whose `collision_geom_ids` order the geoms.
        geom_xpos: Geom centres, shape (T, G, 3).
        geom_xmat: Geom rotations, shape (T, G, 3, 3).

    Returns:
        End points a and b, each (T, G, 3), and radii (G,), metres.

    Raises:
        ValueError: If a collision geom is neither a capsule nor a sphere.
    """
    m, ids = rm.model, rm.collision_geom_ids
    types = m.geom_type[ids]
    ok = (types == mujoco.mjtGeom.mjGEOM_CAPSULE) | (types == mujoco.mjtGeom.mjGEOM_SPHERE)
    if not ok.all():
        raise ValueError("only capsule and sphere collision geoms are supported")
    half = np.where(types == mujoco.mjtGeom.mjGEOM_CAPSULE, m.geom_size[ids, 1], 0.0)
    axis = geom_xmat[..., :, 2] * half[:, None]
    return geom_xpos - axis, geom_xpos + axis, m.geom_size[ids, 0].copy()


def dot3(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Dot products over a last axis of length 3, broadcasting (..., 3) to (...).

    Written out because NumPy reductions over a length-3 axis are several times slower.
    """
    return x[..., 0] * y[..., 0] + x[..., 1] * y[..., 1] + x[..., 2] * y[..., 2]


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points to segments, broadcasting (..., 3) inputs to (...)."""
    ab = b - a
    denom = np.maximum(np.einsum("...i,...i->...", ab, ab), 1e-18)
    t = np.clip(np.einsum("...i,...i->...", p - a, ab) / denom, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def segment_segment_distance(
    p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray
) -> np.ndarray:
    """Closest distance between segments [p0, p1] and [q0, q1], broadcasting (..., 3) to (...).

    Ericson, Real-Time Collision Detection 5.1.9, with the degenerate cases folded into clips.
    """
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    f = np.einsum("...i,...i->...", d2, r)
    c = np.einsum("...i,...i->...", d1, r)
    b = np.einsum("...i,...i->...", d1, d2)
    denom = a * e - b * b
    safe_a, safe_e = np.maximum(a, 1e-18), np.maximum(e, 1e-18)
    s = np.where(denom > 1e-18, np.clip((b * f - c * e) / np.maximum(denom, 1e-18), 0, 1), 0.0)
    t = (b * s + f) / safe_e
    s = np.where(
        t < 0, np.clip(-c / safe_a, 0, 1), np.where(t > 1, np.clip((b - c) / safe_a, 0, 1), s)
    )
    t = np.clip(t, 0, 1)
    s = np.where(a <= 1e-18, 0.0, s)
    t = np.where(e <= 1e-18, 0.0, np.where(a <= 1e-18, np.clip(f / safe_e, 0, 1), t))
    return np.linalg.norm(p0 + s[..., None] * d1 - (q0 + t[..., None] * d2), axis=-1)


def box_sdf(p: np.ndarray, center: np.ndarray, rot: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Signed distance of points (..., 3) to a box (centre (3,), rotation (3, 3), half (3,))."""
    q = np.abs((p - center) @ rot) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    return outside + np.minimum(q.max(axis=-1), 0.0)


def segment_box_distance(
    a: np.ndarray, b: np.ndarray, center: np.ndarray, rot: np.ndarray, half: np.ndarray
) -> np.ndarray:
    """Smallest signed distance of the points of segments [a, b] (..., 3) to one box, (...).

    The signed distance to a convex set is convex, so along a segment it is unimodal and a
    golden-section search finds its minimum to `GOLDEN_ITERS` precision.
    """
    lo, hi = np.zeros(a.shape[:-1]), np.ones(a.shape[:-1])
    g = (np.sqrt(5.0) - 1.0) / 2.0

    def f(t: np.ndarray) -> np.ndarray:
        return box_sdf(a + t[..., None] * (b - a), center, rot, half)

    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(GOLDEN_ITERS):
        # Keep the bracket around the smaller value; one new evaluation per step.
        left = f1 < f2
        hi, lo = np.where(left, x2, hi), np.where(left, lo, x1)
        new = np.where(left, hi - g * (hi - lo), lo + g * (hi - lo))
        f_new = f(new)
        x1, x2, f1, f2 = (
            np.where(left, new, x2),
            np.where(left, x1, new),
            np.where(left, f_new, f2),
            np.where(left, f1, f_new),
        )
    ends = np.minimum(f(np.zeros_like(lo)), f(np.ones_like(lo)))
    return np.minimum(np.minimum(f1, f2), ends)


BOUND_EPS_M = 1e-9
"""Rounding allowance of the bounds below (their own error is ~1e-15 m)."""


def _box_sdf_local(q: np.ndarray, half: np.ndarray) -> np.ndarray:
    """`box_sdf` of points already in the box frame, centred, (..., 3) to (...)."""
    q = np.abs(q) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def segment_box_bounds(
    a: np.ndarray, b: np.ndarray, center: np.ndarray, rot: np.ndarray, half: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Cheap lower and upper bounds on the minimum of `segment_box_distance`, each (...).

    Lower: the signed distance is at least max_i(|q_i| - h_i) in the box frame, and along
    the segment each |q_i| is smallest at an end or zero where q_i changes sign. Upper: the
    distance at a few points of the segment (ends, quarters, the point nearest the centre).
    """
    qa, qb = (a - center) @ rot, (b - center) @ rot
    nearest = np.where(qa * qb <= 0.0, 0.0, np.minimum(np.abs(qa), np.abs(qb)))
    lower = (nearest - half).max(axis=-1)
    d = qb - qa
    s_mid = np.clip(-np.sum(qa * d, axis=-1) / np.maximum(np.sum(d * d, axis=-1), 1e-18), 0, 1)
    probes = [np.full(lower.shape, s) for s in (0.0, 0.25, 0.5, 0.75, 1.0)] + [s_mid]
    upper = np.min([_box_sdf_local(qa + s[..., None] * d, half) for s in probes], axis=0)
    return lower, upper


def segment_box_cuts(
    a: np.ndarray,
    b: np.ndarray,
    radius: np.ndarray,
    center: np.ndarray,
    rot: np.ndarray,
    half: np.ndarray,
    tolerance_m: float,
    *,
    any_only: bool = False,
) -> np.ndarray:
    """`segment_box_distance(a, b, ...) - radius < -tolerance_m`, the same mask, faster.

    The golden-section value G of a segment lies between the true minimum (it is the
    distance at some point) and the minimum plus |b - a| times the final bracket (the
    distance is 1-Lipschitz); where `segment_box_bounds` settle the comparison it is not
    searched, and the rest get exactly the search they had.

    Args:
        a: Segment starts, shape (K, 3).
        b: Segment ends, shape (K, 3).
        radius: Radii, broadcastable to (K,).
        center: Box centre (3,).
        rot: Box rotation (3, 3).
        half: Box half extents (3,).
        tolerance_m: Penetration counted as touching.
        any_only: Only `mask.any()` is wanted: when a sure cut is found, the undecided
            segments are not searched (the mask is then incomplete).
    """
    radius = np.broadcast_to(radius, a.shape[:-1])
    lower, upper = segment_box_bounds(a, b, center, rot, half)
    bracket = ((np.sqrt(5.0) - 1.0) / 2.0) ** GOLDEN_ITERS
    slack = BOUND_EPS_M + 2.0 * bracket * np.linalg.norm(b - a, axis=-1)
    cuts = upper - radius < -tolerance_m - slack
    open_ = ~cuts & (lower - radius < -tolerance_m + BOUND_EPS_M)
    if open_.any() and not (any_only and cuts.any()):
        exact = segment_box_distance(a[open_], b[open_], center, rot, half)
        cuts[open_] = exact - radius[open_] < -tolerance_m
    return cuts


def robot_box_clearance(
    a: np.ndarray,
    b: np.ndarray,
    radius: np.ndarray,
    center: np.ndarray,
    rot: np.ndarray,
    half: np.ndarray,
) -> np.ndarray:
    """Signed clearance of every robot primitive to one box, shape (T, G); < 0 is inside.

    Args:
        a: Primitive axis starts, shape (T, G, 3).
        b: Primitive axis ends, shape (T, G, 3).
        radius: Primitive radii, shape (G,).
        center: Box centre (3,).
        rot: Box rotation (3, 3).
        half: Box half extents (3,).
    """
    return segment_box_distance(a, b, center, rot, half) - radius
