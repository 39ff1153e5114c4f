"""Stage 5 (paper 3.3): the whole-body penetration filter.

A support under a candidate point is the column from just below the point to
`penetration_offset_m` into the support (along the sample's outward normal). The point is kept
only if no collision primitive of the robot cuts that column at any frame: exact
segment-to-segment distances, evaluated only for (frame, primitive, point) triples that a k-d
tree over the primitive centres says can be close and that a cheap lower bound (the column's
middle to the primitive's axis) does not already clear.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import KDTree

from bwm.terrain.annotate.geometry import (
    BOUND_EPS_M,
    point_segment_distance,
    segment_segment_distance,
)

FRAME_CHUNK = 256
"""Frames per batch, to bound the memory of the candidate triples."""


def penetration_keep(
    points: np.ndarray,
    support_normals: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    radius: np.ndarray,
    offset_m: float,
    start_m: float,
    tolerance_m: float,
) -> np.ndarray:
    """Which candidate points a support can be placed under without cutting the robot.

    Args:
        points: Candidate points, shape (P, 3).
        support_normals: Their support normals, shape (P, 3).
        a: Primitive axis starts per frame, shape (T, G, 3).
        b: Primitive axis ends per frame, shape (T, G, 3).
        radius: Primitive radii, shape (G,).
        offset_m: Depth of the support column below the point.
        start_m: The column starts this far below the point.
        tolerance_m: Penetration shallower than this is contact, not intersection.

    Returns:
        Boolean keep mask, shape (P,).
    """
    keep = np.ones(len(points), bool)
    if len(points) == 0:
        return keep
    c0 = points - start_m * support_normals
    c1 = points - offset_m * support_normals
    mid = 0.5 * (c0 + c1)
    half_column = 0.5 * np.linalg.norm(c1 - c0, axis=-1)
    g = len(radius)
    reach = 0.5 * np.linalg.norm(b[0] - a[0], axis=-1) + radius + 0.5 * (offset_m - start_m)
    columns = KDTree(mid)
    for t0 in range(0, a.shape[0], FRAME_CHUNK):
        aa, bb = a[t0 : t0 + FRAME_CHUNK].reshape(-1, 3), b[t0 : t0 + FRAME_CHUNK].reshape(-1, 3)
        reach_tg = np.tile(reach, len(aa) // g)
        # All (point, primitive-frame) pairs within the largest reach in one C call, then
        # the exact reach per primitive and the exact segment distance.
        pairs = columns.sparse_distance_matrix(
            KDTree(0.5 * (aa + bb)), reach.max() + 1e-6, output_type="ndarray"
        )
        close = pairs["v"] <= reach_tg[pairs["j"]] + 1e-6
        idx, tg = pairs["i"][close].astype(int), pairs["j"][close].astype(int)
        idx, tg = _may_cut(mid, half_column, aa, bb, radius[tg % g], idx, tg, tolerance_m)
        d = segment_segment_distance(c0[idx], c1[idx], aa[tg], bb[tg]) - radius[tg % g]
        keep[idx[d < -tolerance_m]] = False
    return keep


def _may_cut(mid, half_column, a, b, radius, idx, tg, tolerance_m):
    """The (point, primitive) pairs whose column the primitive might cut, (idx, tg).

    Every point of a column lies within its half length of its middle, so the distance
    from the middle to the primitive's axis minus that is a lower bound of the exact
    distance; pairs it already clears need no segment-to-segment test.
    """
    lower = point_segment_distance(mid[idx], a[tg], b[tg]) - half_column[idx] - radius
    open_ = lower < -tolerance_m + BOUND_EPS_M
    return idx[open_], tg[open_]
