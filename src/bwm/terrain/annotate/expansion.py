"""Stage 8 (paper 3.3): penetration-safe lateral expansion of each box by binary search.

Primitives and frames that stay clear of the largest box the search may reach can never touch
a smaller one, so they are dropped once; each side then grows by bisection on what is left. A
fitted box that already cuts the robot is first shrunk about its centre, or dropped.

The robot bounds the growth, not the support: past an edge the motion never comes near, a
side grows the whole margin. With `anchored`, a box's centre stays over the footprint it was
fitted to (where the contacts show a support): a side grows at most the fitted width further
than the opposite one.
"""

from __future__ import annotations

import numpy as np

from bwm.terrain import Box
from bwm.terrain.annotate.geometry import point_segment_distance, segment_box_cuts


def _safe(a, b, r, center, rot, half, tol) -> bool:
    return bool(
        len(r) == 0 or not segment_box_cuts(a, b, r, center, rot, half, tol, any_only=True).any()
    )


def _bisect(ok, lo: float, hi: float, iters: int) -> float:
    """Largest value in [lo, hi] with ok(value), assuming ok(lo) and monotonicity."""
    if ok(hi):
        return hi
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def expand_box(
    box: Box,
    a: np.ndarray,
    b: np.ndarray,
    radius: np.ndarray,
    *,
    max_m: float,
    iters: int,
    tolerance_m: float,
    max_drop_m: float = 0.0,
    anchored: bool = False,
) -> Box | None:
    """Grow the box's four lateral sides as far as the robot allows (None if it cannot fit).

    Args:
        box: The fitted box.
        a: Primitive axis starts, shape (T, G, 3).
        b: Primitive axis ends, shape (T, G, 3).
        radius: Primitive radii, shape (G,).
        max_m: Largest growth per side.
        iters: Bisection steps per side.
        tolerance_m: Penetration shallower than this counts as touching.
        max_drop_m: How far a fitted box that cuts the robot may first be sunk along its
            normal before it is shrunk instead.
        anchored: Keep the centre over the fitted footprint (the growth of the side that grew
            further is cut back; a box inside a safe one is safe).
    """
    rot, center, half = box.rotation, box.center.copy(), box.half_extents.copy()
    safe = _guard(box, a, b, radius, max_m, tolerance_m, max_drop_m)
    center = _sink(safe, center, half, rot[:, 2], max_drop_m, iters)
    if not safe(center, half):
        scale = _bisect(lambda s: safe(center, half * [s, s, 1]), 0.0, 1.0, iters)
        if scale < 0.1:
            return None
        half = half * [scale, scale, 1]
    fitted = half.copy()
    for axis in (0, 1):
        start, grown = (center, half), []
        for sign in (1.0, -1.0):
            c, h = _grow_side(safe, center, half, rot[:, axis] * sign, axis, max_m, iters)
            grown.append(2.0 * (h[axis] - half[axis]))
            center, half = c, h
        if anchored:
            center, half = _anchor(*start, grown, rot[:, axis], axis, 2.0 * fitted[axis])
    return Box(center, box.quat, half)


def _anchor(center, half, grown: list[float], axis_dir, axis: int, width: float):
    """The box grown by (plus, minus) along `axis`, neither more than `width` past the other."""
    cap = min(grown) + width
    plus, minus = (min(e, cap) for e in grown)
    h = half.copy()
    h[axis] += (plus + minus) / 2
    return center + axis_dir * (plus - minus) / 2, h


def _guard(box: Box, a, b, radius, max_m: float, tolerance_m: float, max_drop_m: float):
    """safe(center, half): whether the box at that place and size clears the robot.

    Only primitives near the largest box the search may reach are kept.
    """
    rot, center = box.rotation, box.center
    big = box.half_extents + np.array([max_m, max_m, 0.0])
    # The search may also sink the box, so the pruning box reaches that deep too.
    big[2] += max_drop_m / 2
    # A primitive whose segment stays farther than radius + circumradius from the centre can
    # never touch the box; the exact test runs only on what is left.
    near = point_segment_distance(center, a, b) < radius + np.linalg.norm(big) + tolerance_m
    rr = np.broadcast_to(radius, near.shape)[near]
    big_center = center - 0.5 * max_drop_m * rot[:, 2]
    hit = segment_box_cuts(a[near], b[near], rr, big_center, rot, big, tolerance_m)
    aa, bb, rr = a[near][hit], b[near][hit], rr[hit]

    def safe(c: np.ndarray, h: np.ndarray) -> bool:
        return _safe(aa, bb, rr, c, rot, h, tolerance_m)

    return safe


def _sink(safe, center: np.ndarray, half: np.ndarray, normal, max_drop_m: float, iters: int):
    """The centre sunk along `normal` just enough to be safe (unchanged if it cannot be)."""
    if not safe(center, half) and safe(center - max_drop_m * normal, half):
        # Sink the box just enough: a contact point's mean position can sit a few
        # millimetres above where a rolling capsule dips at other frames.
        drop = max_drop_m - _bisect(
            lambda d: safe(center - (max_drop_m - d) * normal, half), 0.0, max_drop_m, iters
        )
        center = center - drop * normal
    return center


def settle_box(
    box: Box,
    a: np.ndarray,
    b: np.ndarray,
    radius: np.ndarray,
    *,
    iters: int,
    tolerance_m: float,
    max_drop_m: float,
) -> Box | None:
    """The box sunk along its normal just enough to clear the robot, or None if it cannot.

    Unlike `expand_box` it never shrinks the box: it tells whether a footprint can hold.
    """
    safe = _guard(box, a, b, radius, 0.0, tolerance_m, max_drop_m)
    center = _sink(safe, box.center, box.half_extents, box.normal, max_drop_m, iters)
    return Box(center, box.quat, box.half_extents) if safe(center, box.half_extents) else None


def _grow_side(safe, center, half, step, axis, max_m, iters):
    """Move one side of the box out along `step` as far as `safe` allows."""

    def grown(e: float) -> tuple[np.ndarray, np.ndarray]:
        h = half.copy()
        h[axis] += e / 2
        return center + step * e / 2, h

    return grown(_bisect(lambda e: safe(*grown(e)), 0.0, max_m, iters))
