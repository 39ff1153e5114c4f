"""Stance statistics of a clip's feet: how high, how tilted and how far sliding they stand.

The same measurement runs on real retargets (to set the noise model) and on procedural clips
(to test that the noise model reproduces it). A stance is a run of frames where the ankle
frame moves slower than `speed_mps`; per stance it reports the lowest sole point above the
surface below it, the sole's pitch and roll against that surface, and how far the ankle slid.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bwm.motion.kinematics import forward_kinematics
from bwm.motion.motion import Motion
from bwm.robots.model import RobotModel

Surface = Callable[[np.ndarray], tuple[float, np.ndarray]]
"""Height of the support below a point (x, y) and its unit normal (up)."""


def floor(_xy: np.ndarray) -> tuple[float, np.ndarray]:
    """The level floor at z = 0."""
    return 0.0, np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class StanceStats:
    """One row per stance of either foot."""

    foot: np.ndarray
    """0 left, 1 right, shape (S,)."""
    start: np.ndarray
    """First frame, shape (S,)."""
    end: np.ndarray
    """One past the last frame, shape (S,)."""
    height_m: np.ndarray
    """Median over the stance of the lowest sole point above the surface, shape (S,)."""
    pitch_deg: np.ndarray
    """Median signed pitch of the sole against the surface (toe down positive), (S,)."""
    roll_deg: np.ndarray
    """Median signed roll of the sole against the surface, shape (S,)."""
    slide_m: np.ndarray
    """Largest horizontal distance of the ankle from where the stance began, shape (S,)."""

    def __len__(self) -> int:
        return len(self.foot)


def stance_runs(speed: np.ndarray, speed_mps: float, min_frames: int) -> list[tuple[int, int]]:
    """(start, end) of the runs of at least `min_frames` frames with speed below the bound."""
    still = np.concatenate([[False], speed < speed_mps, [False]])
    edges = np.flatnonzero(np.diff(still.astype(np.int8)))
    runs = edges.reshape(-1, 2)
    return [(int(a), int(b)) for a, b in runs if b - a >= min_frames]


def stance_stats(
    rm: RobotModel,
    motion: Motion,
    surface: Surface = floor,
    speed_mps: float = 0.15,
    min_frames: int = 10,
) -> StanceStats:
    """Stance statistics of both feet of one clip.

    Args:
        rm: The robot the clip is retargeted to.
        motion: The clip.
        surface: The support under a point (default the floor at z = 0).
        speed_mps: Ankle speed below which a foot is standing.
        min_frames: Shorter still runs are not stances.
    """
    kin = forward_kinematics(rm, motion)
    feet = rm.body_ids(rm.robot.foot_bodies)
    gid = rm.model.geom_bodyid[rm.collision_geom_ids]
    half = rm.model.geom_size[rm.collision_geom_ids, 1]
    radius = rm.model.geom_size[rm.collision_geom_ids, 0]
    rows = []
    for k, body in enumerate(feet):
        geoms = np.flatnonzero(gid == body)
        axis = kin.geom_xmat[:, geoms][..., 2] * half[geoms, None]
        centre = kin.geom_xpos[:, geoms]
        ends = np.concatenate([centre - axis, centre + axis], axis=1)
        lowest = ends - np.concatenate([radius[geoms]] * 2)[None, :, None] * [0, 0, 1.0]
        rot = _body_rot(kin.body_quat_w[:, body - 1])
        pos = kin.body_pos_w[:, body - 1]
        speed = np.linalg.norm(kin.body_lin_vel_w[:, body - 1], axis=-1)
        for a, b in stance_runs(speed, speed_mps, min_frames):
            h, pitch, roll = [], [], []
            for t in range(a, b):
                low = lowest[t, np.argmin(lowest[t, :, 2])]
                z, n = surface(low[:2])
                h.append(low[2] - z)
                pitch.append(np.degrees(np.arcsin(np.clip(-rot[t, :, 0] @ n, -1, 1))))
                roll.append(np.degrees(np.arcsin(np.clip(rot[t, :, 1] @ n, -1, 1))))
            slide = np.linalg.norm(pos[a:b, :2] - pos[a, :2], axis=-1).max()
            rows.append((k, a, b, np.median(h), np.median(pitch), np.median(roll), slide))
    cols = list(zip(*rows, strict=True)) if rows else [()] * 7
    return StanceStats(*(np.array(c) for c in cols))


def _body_rot(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (T, 3, 3) of quaternions w, x, y, z (T, 4)."""
    w, x, y, z = quat.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


@dataclass(frozen=True)
class StanceSummary:
    """Figures of many clips' stances, as the noise model and its test use them."""

    stances: int
    height_spread_m: float
    """Standard deviation of stance heights about each clip's median (pooled)."""
    height_p95_m: float
    """95th percentile of |height - clip median|."""
    tilt_p50_deg: float
    """Median of the larger of |pitch| and |roll| per stance."""
    tilt_p95_deg: float
    """95th percentile of it."""
    slide_p50_m: float
    """Median stance slide."""
    slide_p95_m: float
    """95th percentile of the stance slide."""


def summarize(stats: list[StanceStats]) -> StanceSummary:
    """Pool per-clip stance statistics (heights centred on each clip's median)."""
    stats = [s for s in stats if len(s)]
    dev = np.concatenate([s.height_m - np.median(s.height_m) for s in stats])
    tilt = np.concatenate([np.maximum(np.abs(s.pitch_deg), np.abs(s.roll_deg)) for s in stats])
    slide = np.concatenate([s.slide_m for s in stats])
    return StanceSummary(
        len(dev),
        float(np.sqrt(np.mean(dev**2))),
        float(np.percentile(np.abs(dev), 95)),
        float(np.median(tilt)),
        float(np.percentile(tilt, 95)),
        float(np.median(slide)),
        float(np.percentile(slide, 95)),
    )


def boxes_surface(boxes) -> Surface:
    """The highest top face of `boxes` (`bwm.terrain.Box`) above a point, else the floor."""

    def surface(xy: np.ndarray) -> tuple[float, np.ndarray]:
        best = floor(xy)
        for box in boxes:
            local = box.rotation.T @ (np.append(xy, box.top_center[2]) - box.top_center)
            if np.all(np.abs(local[:2]) <= box.half_extents[:2]) and box.top_center[2] > best[0]:
                best = (float(box.top_center[2]), box.normal)
        return best

    return surface


NOT_STANDING = ("fallAndGetUp",)
"""Sample clips whose still feet are not stances (a fall lies on the floor)."""
ON_TOES = ("motion_crawl_slope",)
"""Sample clips whose feet stand on their toes by posture (a crawl): their heights and slides
count, their tilts do not."""


def sample_figures(corpus, rm: RobotModel) -> StanceSummary:
    """Stance figures of the real sample clips: every clip but a fall, on its floor or mesh.

    Heights and slides pool all of them (the crawl's feet on its ramp mesh included); tilts
    pool the flat-footed ones.
    """
    from bwm.motion.io import read_motion
    from bwm.terrain.mesh import read_obj, surface_below

    stats, flat = [], []
    for clip in corpus.clips:
        if clip.name.startswith(NOT_STANDING):
            continue
        surface = floor
        if clip.terrain and clip.terrain.endswith(".obj"):
            mesh = read_obj(corpus.path(clip.terrain))
            surface = _mesh_surface(mesh, surface_below)
        motion = read_motion(corpus.path(clip.motion), rm.robot.joint_names)
        st = stance_stats(rm, motion, surface)
        stats.append(st)
        if clip.name not in ON_TOES:
            flat.append(st)
    both, level = summarize(stats), summarize(flat)
    return StanceSummary(
        both.stances,
        both.height_spread_m,
        both.height_p95_m,
        level.tilt_p50_deg,
        level.tilt_p95_deg,
        both.slide_p50_m,
        both.slide_p95_m,
    )


def _mesh_surface(mesh, surface_below) -> Surface:
    """A mesh's top below a point, or the floor where the mesh is not."""

    def surface(xy: np.ndarray) -> tuple[float, np.ndarray]:
        z, n = surface_below(mesh, xy)
        return (float(z), n) if z > 0.0 else floor(xy)

    return surface
