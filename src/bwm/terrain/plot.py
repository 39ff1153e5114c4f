"""One PNG per clip for a person to audit: contact points, boxes and the root path."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bwm.atomic import atomic_write
from bwm.motion.motion import Motion


def _box_outline(box) -> np.ndarray:
    """Top-face corners of a box, closed polygon, shape (5, 3)."""
    rot, h = box.rotation, box.half_extents
    corners = [(-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1)]
    return np.array([box.top_center + rot @ [sx * h[0], sy * h[1], 0] for sx, sy in corners])


def plot_annotation(motion: Motion, result, path: str | Path, truth=None) -> None:
    """Top view and side view of one annotated clip, written atomically as a PNG.

    Args:
        motion: The clip.
        result: Its `AnnotateResult`.
        path: Output PNG.
        truth: The boxes the clip was really performed on (a `Terrain`), drawn dashed beside
            the recovered ones, or None.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    # The side view looks across the main direction of travel (the root path's principal
    # horizontal axis), so steps and ramps show as profiles whatever the clip's heading.
    xy = motion.root_pos_w[:, :2] - motion.root_pos_w[:, :2].mean(axis=0)
    along = np.linalg.svd(xy, full_matrices=False)[2][0] if np.ptp(xy) > 1e-6 else [1.0, 0]
    to_top = np.eye(3)[:, :2]
    to_side = np.array([[along[0], 0], [along[1], 0], [0, 1.0]])
    for ax, proj, title in zip(
        axes, [to_top, to_side], ["top (x, y)", "side (along travel, z)"], strict=True
    ):
        root = motion.root_pos_w @ proj
        ax.plot(root[:, 0], root[:, 1], "k-", lw=1, label="root path")
        pts, kept = result.points @ proj, result.kept
        if len(pts):
            ax.scatter(pts[~kept, 0], pts[~kept, 1], s=2, c="tab:red", label="rejected")
            ax.scatter(pts[kept, 0], pts[kept, 1], s=2, c="tab:blue", label="contacts")
        for k, box in enumerate(result.terrain.boxes):
            outline = _box_outline(box) @ proj
            ax.plot(outline[:, 0], outline[:, 1], "g-", lw=1.5, label="boxes" if k == 0 else None)
        for k, box in enumerate(truth.boxes if truth is not None else ()):
            outline = _box_outline(box) @ proj
            label = "real boxes" if k == 0 else None
            ax.plot(outline[:, 0], outline[:, 1], "--", c="tab:orange", lw=1.5, label=label)
        ax.set_title(title)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    known = f" ({len(truth.boxes)} real)" if truth is not None else ""
    fig.suptitle(f"{motion.name}: {len(result.terrain.boxes)} boxes{known}, label {result.label}")
    atomic_write(path, lambda p: fig.savefig(p, dpi=90))
    plt.close(fig)
