"""Stage 1 (paper 3.3): points spread uniformly over the collision geometry of contact links.

Each point carries its outward surface normal in the geom's frame. Capsules get a grid on the
cylinder and Fibonacci points on the two hemispheres; spheres get Fibonacci points. The point
count follows the surface area so the density is the same on every geom.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from bwm.robots.model import RobotModel


@dataclass(frozen=True)
class SurfaceSamples:
    """Points on the robot's surface, in the frames of the geoms that carry them."""

    geom: np.ndarray
    """Index into `RobotModel.collision_geom_ids` per point, shape (N,)."""
    local_pos: np.ndarray
    """Point positions in the geom frame, metres, shape (N, 3)."""
    local_normal: np.ndarray
    """Outward unit normals in the geom frame, shape (N, 3)."""
    link: np.ndarray
    """Index into `link_names` per point, shape (N,)."""
    link_names: tuple[str, ...]
    """The contact links sampled."""

    @property
    def num_points(self) -> int:
        """Number of points N."""
        return len(self.geom)


def fibonacci_sphere(n: int) -> np.ndarray:
    """N nearly uniform unit vectors, shape (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5**0.5) * i
    rho = np.sqrt(1.0 - z**2)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)


def sample_capsule(
    radius: float, half_length: float, spacing_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Points and outward normals on a capsule along local z (a sphere if half_length is 0)."""
    n_sphere = max(32, round(4 * np.pi * radius**2 / spacing_m**2))
    dirs = fibonacci_sphere(n_sphere)
    shift = np.where(dirs[:, 2:] >= 0, half_length, -half_length) * np.array([0, 0, 1.0])
    pos, nrm = [radius * dirs + shift], [dirs]
    if half_length > 0:
        # At least 16 around: on the 1 cm sole capsules the spacing alone gives 6, and no
        # point would face straight down.
        n_around = max(16, round(2 * np.pi * radius / spacing_m))
        n_along = max(1, round(2 * half_length / spacing_m))
        ang = 2 * np.pi * (np.arange(n_around) + 0.5) / n_around
        z = -half_length + 2 * half_length * (np.arange(n_along) + 0.5) / n_along
        ang, z = np.meshgrid(ang, z, indexing="ij")
        ring = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=-1).reshape(-1, 3)
        pos.append(radius * ring + np.stack([0 * z, 0 * z, z], axis=-1).reshape(-1, 3))
        nrm.append(ring)
    return np.concatenate(pos), np.concatenate(nrm)


def sample_links(rm: RobotModel, links: tuple[str, ...], spacing_m: float) -> SurfaceSamples:
    """Sample every collision geom of `links` at one point per `spacing_m` squared.

    Raises:
        KeyError: If a link is not a body of the model or has no collision geometry.
    """
    m, ids = rm.model, rm.collision_geom_ids
    body_ids = rm.body_ids(links)
    parts = []
    for k, body in enumerate(body_ids):
        geoms = np.flatnonzero(m.geom_bodyid[ids] == body)
        if len(geoms) == 0:
            raise KeyError(f"link {links[k]!r} has no collision geometry to sample")
        for g in geoms:
            gid = ids[g]
            half = m.geom_size[gid, 1] if m.geom_type[gid] == mujoco.mjtGeom.mjGEOM_CAPSULE else 0
            pos, nrm = sample_capsule(m.geom_size[gid, 0], half, spacing_m)
            parts.append((np.full(len(pos), g), pos, nrm, np.full(len(pos), k)))
    geom, pos, nrm, link = (np.concatenate(p) for p in zip(*parts, strict=True))
    return SurfaceSamples(geom, pos, nrm, link, tuple(links))


def to_world(
    samples: SurfaceSamples,
    geom_xpos: np.ndarray,
    geom_xmat: np.ndarray,
    dtype: type = np.float64,
) -> tuple[np.ndarray, np.ndarray]:
    """World positions and normals of the samples per frame, each shape (T, N, 3).

    Linear in the geom poses, so it also maps their time derivatives (or Savitzky-Golay
    smoothed poses) to those of the samples.

    Args:
        samples: The surface samples.
        geom_xpos: Collision geom centres, shape (T, G, 3).
        geom_xmat: Collision geom rotations, shape (T, G, 3, 3).
        dtype: Output precision (float32 halves the memory traffic of the later stages).
    """
    t = geom_xpos.shape[0]
    pos = np.empty((t, samples.num_points, 3), dtype)
    nrm = np.empty((t, samples.num_points, 3), dtype)
    starts = np.flatnonzero(np.diff(samples.geom, prepend=-1))
    for lo, hi in zip(starts, [*starts[1:], samples.num_points], strict=True):
        g = samples.geom[lo]
        rot = geom_xmat[:, g].astype(dtype)
        local = np.concatenate([samples.local_pos[lo:hi], samples.local_normal[lo:hi]]).astype(
            dtype
        )
        # One GEMM per geom, (T*3, 3) rotation rows times (3, 2n) local points and normals.
        moved = (rot.reshape(t * 3, 3) @ local.T).reshape(t, 3, -1)
        k = hi - lo
        pos[:, lo:hi] = moved[:, :, :k].transpose(0, 2, 1) + geom_xpos[:, g, None]
        nrm[:, lo:hi] = moved[:, :, k:].transpose(0, 2, 1)
    return pos, nrm
