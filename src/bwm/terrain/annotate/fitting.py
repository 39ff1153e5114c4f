"""Stage 7 (paper 3.3): thin oriented boxes fitted to clusters, split when they fit badly.

The in-plane axes are the principal axes of the points' tangential projection and the top
face sits at the lowest point along the normal, so shallow contacts never become deep ones
(paper). The paper does not say how the normal is found; the mean sample normal misleads on
round links, so `refined_normal` fits it to the cluster's lowest points. A box is split along
its principal axis when its footprint raster covers much less than the box (L shapes, rings;
paper), and at its largest height gap when it spans two levels (an addition: treads a hair
over 10 cm apart can still connect).
"""

from __future__ import annotations

import mujoco
import numpy as np

from bwm.terrain import Box
from bwm.terrain.annotate.config import AnnotateCfg

PLANE_MIN_WIDTH_M = 0.03
"""A cluster at least this wide (twice the standard deviation) in a direction is extended in
it: in both directions it takes its normal from a plane fit."""
LINE_MIN_LENGTH_M = 0.06
"""A cluster that long (twice the standard deviation) but not wide is a line on its support;
shorter ones are blobs (a thigh capsule's sloping underside is 4-5 cm long)."""
LEVEL_PRIOR_DEG = 35.0
"""Largest change `refined_normal` may make to the mean sample normal."""


def mean_normal(normals: np.ndarray) -> np.ndarray:
    """Normalised mean of unit normals (N, 3), shape (3,)."""
    n = normals.mean(axis=0)
    return n / np.linalg.norm(n)


def plane_frame(normal: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) whose columns are the principal in-plane axes and `normal`."""
    n = normal / np.linalg.norm(normal)
    tangential = points - points.mean(axis=0)
    tangential -= np.outer(tangential @ n, n)
    _, vecs = np.linalg.eigh(tangential.T @ tangential)
    e1 = vecs[:, -1] - (vecs[:, -1] @ n) * n
    if np.linalg.norm(e1) < 1e-9:
        e1 = np.cross(n, [1.0, 0, 0]) if abs(n[0]) < 0.9 else np.cross(n, [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(n, e1), n], axis=1)


ENVELOPE_BAND_M = 0.005
"""Only points within this of the lowest, along the current normal, shape the normal."""
ENVELOPE_ITERS = 3
"""Rounds of picking the lowest points and refitting."""


def shape_normal(
    points: np.ndarray, normals: np.ndarray, normal: np.ndarray, feet: bool
) -> np.ndarray:
    """Support normal suggested by `points` (K, 3) and their normals (K, 3), like `normal`.

    Wide in both directions: the least-squares plane normal. Only long: the most level
    normal containing the long axis (supports are level more often than not). Compact: for
    feet, whose soles are flat, the mean normal of these lowest samples; for the round links
    (thighs, pelvis, knees) that normal says nothing, and the support is taken level.
    """
    centred = points - points.mean(axis=0)
    vals, vecs = np.linalg.eigh(centred.T @ centred / max(len(points), 1))
    widths = np.sqrt(np.maximum(vals, 0.0))
    up = np.array([0.0, 0, 1])
    if widths[1] >= PLANE_MIN_WIDTH_M / 2:
        out = vecs[:, 0]
    elif widths[2] >= LINE_MIN_LENGTH_M / 2 and abs(vecs[2, 2]) < 0.999:
        out = up - vecs[2, 2] * vecs[:, 2]
    elif feet:
        out = normals.mean(axis=0)
    else:
        out = up
    out = out / np.linalg.norm(out)
    return out if out @ normal >= 0 else -out


def refined_normal(
    normal: np.ndarray, points: np.ndarray, normals: np.ndarray, feet: bool = False
) -> np.ndarray:
    """A better support normal than the mean sample normal `normal` (3,) of a cluster.

    Curved links (capsule soles, thighs, a pelvis sphere) are still over much of their surface
    at a contact, and samples stay slow just above the support, so both the sample normals
    and the full point cloud mislead. The normal is fitted to the lowest points only (within
    `ENVELOPE_BAND_M` along the current estimate), a few times over; the result is used only
    within `LEVEL_PRIOR_DEG` of `normal`.
    """
    n = normal
    for _ in range(ENVELOPE_ITERS):
        height = points @ n
        low = height <= height.min() + ENVELOPE_BAND_M
        if low.sum() < 3:
            break
        n = shape_normal(points[low], normals[low], n, feet)
    return n if n @ normal >= np.cos(np.radians(LEVEL_PRIOR_DEG)) else normal


def fill_ratio(u: np.ndarray, v: np.ndarray, cell_m: float) -> float:
    """Fraction of the (u, v) bounding rectangle covered by cells that hold a point."""
    area = max(np.ptp(u), cell_m) * max(np.ptp(v), cell_m)
    cells = np.unique(np.floor(np.stack([u - u.min(), v - v.min()], 1) / cell_m), axis=0)
    return min(1.0, len(cells) * cell_m**2 / area)


def box_from_points(points: np.ndarray, rot: np.ndarray, thickness_m: float) -> Box:
    """The thin box in frame `rot` that covers the points, its top at the lowest point."""
    local = points @ rot
    lo, hi = local.min(axis=0), local.max(axis=0)
    mid = 0.5 * (lo + hi)
    mid[2] = lo[2] - 0.5 * thickness_m
    half = np.maximum(0.5 * (hi - lo), 0.005)
    half[2] = 0.5 * thickness_m
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, rot.reshape(-1))
    return Box(rot @ mid, quat, half)


def _split(local: np.ndarray, deep: bool, gap_m: float) -> list[np.ndarray]:
    """Index halves of a cluster in its plane frame (local (P, 3), z along the normal).

    A cluster that is two levels (treads a hair over 10 cm apart can still connect) is cut at
    the largest height gap when that gap exceeds `gap_m`; otherwise, as in the paper, at the
    median along the principal axis.
    """
    if deep:
        order = np.argsort(local[:, 2])
        gaps = np.diff(local[order, 2])
        k = int(np.argmax(gaps))
        if gaps[k] > gap_m:
            return [order[: k + 1], order[k + 1 :]]
    cut = np.median(local[:, 0])
    return [np.flatnonzero(local[:, 0] <= cut), np.flatnonzero(local[:, 0] > cut)]


def fit_cluster(
    points: np.ndarray,
    normals: np.ndarray,
    cfg: AnnotateCfg,
    depth: int = 0,
    feet: np.ndarray | None = None,
    normal: np.ndarray | None = None,
) -> list[tuple[Box, np.ndarray]]:
    """Boxes for one cluster, each with the indices of the points it came from.

    Args:
        points: Cluster points, shape (P, 3).
        normals: Their support normals, shape (P, 3).
        cfg: Fitting parameters.
        depth: Recursion depth of the splitting.
        feet: Which points come from foot links, shape (P,) (default: none).
        normal: The support normal when already known (the parts of a plane that was split
            only for being sparse share the plane's normal, fitted on all its points).
    """
    feet = np.zeros(len(points), bool) if feet is None else feet
    if len(points) < cfg.min_box_points:
        return []
    # Depth is judged along the sample normals: a plane fit would tilt to absorb a step.
    rot = plane_frame(mean_normal(normals) if normal is None else normal, points)
    local = points @ rot
    deep = np.ptp(local[:, 2]) > cfg.max_normal_spread_m
    sparse = fill_ratio(local[:, 0], local[:, 1], cfg.fill_cell_m) < cfg.fill_ratio
    if normal is None and not deep:
        normal = refined_normal(rot[:, 2], points, normals, bool(feet.mean() > 0.5))
    if depth < cfg.max_split_depth and (sparse or deep):
        parts = _split(local, deep, cfg.max_normal_spread_m)
        if min(len(p) for p in parts) > 0:
            out = []
            for p in parts:
                fits = fit_cluster(points[p], normals[p], cfg, depth + 1, feet[p], normal)
                out += [(box, p[idx]) for box, idx in fits]
            return out
    if normal is None:
        normal = refined_normal(rot[:, 2], points, normals, bool(feet.mean() > 0.5))
    rot = plane_frame(normal, points)
    return [(box_from_points(points, rot, cfg.box_thickness_m), np.arange(len(points)))]
