"""Stage 4 (paper 3.3): candidate support points from contacts."""

from __future__ import annotations

import numpy as np


def candidate_mask(
    points: np.ndarray,
    support_normals: np.ndarray,
    min_normal_z: np.ndarray,
    floor_height_m: float,
) -> np.ndarray:
    """Points that may be terrain: above the floor band and on a support that faces up.

    Args:
        points: Contact points, shape (P, 3).
        support_normals: Support normals (opposite to the link's outward normal), (P, 3).
        min_normal_z: Smallest accepted z component of the support normal per point, (P,).
        floor_height_m: Points below this height are floor contacts.

    Returns:
        Boolean mask, shape (P,).
    """
    return (points[:, 2] >= floor_height_m) & (support_normals[:, 2] >= min_normal_z)


def voxel_dedup(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """Indices of one point per occupied voxel (the first), sorted, shape (K,)."""
    if len(points) == 0:
        return np.zeros(0, int)
    keys = np.floor(points / voxel_m).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first)
