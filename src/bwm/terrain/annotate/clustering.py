"""Stage 6 (paper 3.3): group candidate points into planar supports with DBSCAN.

Two points are neighbours only if their normals agree within `angle` and their mutual offset
along the normals is below `offset`; the graded distance max(angle/40 deg, offset/10 cm) is
stored in a sparse matrix (strictly positive, so no neighbour is lost as an explicit zero)
and DBSCAN runs on it with eps = 1, so missing pairs are infinitely far apart.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.spatial import KDTree
from sklearn.cluster import DBSCAN


def affinity(
    points: np.ndarray,
    normals: np.ndarray,
    radius_m: float,
    angle_deg: float,
    offset_m: float,
):
    """Sparse (P, P) graded distances of the point pairs that connect (< 1)."""
    n = len(points)
    pairs = KDTree(points).query_pairs(radius_m, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    cos = np.clip(np.einsum("ki,ki->k", normals[i], normals[j]), -1.0, 1.0)
    angle = np.degrees(np.arccos(cos)) / angle_deg
    d = points[j] - points[i]
    off = np.maximum(
        np.abs(np.einsum("ki,ki->k", normals[i], d)), np.abs(np.einsum("ki,ki->k", normals[j], d))
    )
    graded = np.maximum(np.maximum(angle, off / offset_m), 1e-9)
    ok = graded < 1.0  # "below 10 cm", "within 40 degrees": the bounds themselves do not connect
    i, j, graded = i[ok], j[ok], graded[ok]
    return coo_matrix(
        (np.concatenate([graded, graded]), (np.concatenate([i, j]), np.concatenate([j, i]))),
        shape=(n, n),
    ).tocsr()


def cluster_points(
    points: np.ndarray,
    normals: np.ndarray,
    *,
    radius_m: float,
    angle_deg: float,
    offset_m: float,
    min_samples: int,
) -> np.ndarray:
    """DBSCAN labels of the points, shape (P,); -1 is noise."""
    if len(points) == 0:
        return np.zeros(0, int)
    graph = affinity(points, normals, radius_m, angle_deg, offset_m)
    return DBSCAN(eps=1.0, min_samples=min_samples, metric="precomputed").fit_predict(graph)
