"""Triangle meshes (.obj) as ground truth: distance and normal of a box top against a mesh."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bwm.errors import BwmInputError
from bwm.terrain import Box


@dataclass(frozen=True)
class Mesh:
    """Vertices (V, 3) and triangles (F, 3) of a mesh, z up."""

    vertices: np.ndarray
    faces: np.ndarray

    @property
    def face_normals(self) -> np.ndarray:
        """Unit normals of the faces, shape (F, 3)."""
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def read_obj(path: str | Path) -> Mesh:
    """Read the vertices and (triangulated) faces of a Wavefront .obj file."""
    path = Path(path)
    verts, faces = [], []
    try:
        for line in path.read_text().splitlines():
            parts = line.split()
            if parts and parts[0] == "v":
                verts.append([float(x) for x in parts[1:4]])
            elif parts and parts[0] == "f":
                idx = [int(p.split("/")[0]) - 1 for p in parts[1:]]
                faces += [[idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1)]
    except (OSError, ValueError) as exc:
        raise BwmInputError(path, f"not a readable .obj mesh ({exc})", "export it again") from None
    return Mesh(np.array(verts), np.array(faces, dtype=int))


def surface_below(mesh: Mesh, xy: np.ndarray) -> tuple[float, np.ndarray]:
    """Highest mesh point straight below or above `xy` (2,) and the face normal there (up)."""
    v = mesh.vertices[mesh.faces]
    a, b, c = v[:, 0, :2], v[:, 1, :2], v[:, 2, :2]
    den = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    l1 = ((b[:, 1] - c[:, 1]) * (xy[0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (xy[1] - c[:, 1])) / den
    l2 = ((c[:, 1] - a[:, 1]) * (xy[0] - c[:, 0]) + (a[:, 0] - c[:, 0]) * (xy[1] - c[:, 1])) / den
    l3 = 1 - l1 - l2
    inside = ok & (l1 >= -1e-9) & (l2 >= -1e-9) & (l3 >= -1e-9)
    if not inside.any():
        return -np.inf, np.array([0.0, 0, 1])
    z = l1 * v[:, 0, 2] + l2 * v[:, 1, 2] + l3 * v[:, 2, 2]
    z = np.where(inside, z, -np.inf)
    k = int(np.argmax(z))
    n = mesh.face_normals[k]
    return float(z[k]), n if n[2] >= 0 else -n


def box_vs_mesh(box: Box, mesh: Mesh) -> tuple[float, float]:
    """Vertical distance of a box's top centre from the mesh top, and the normal angle (deg)."""
    z, n = surface_below(mesh, box.top_center[:2])
    angle = np.degrees(np.arccos(np.clip(n @ box.normal, -1.0, 1.0)))
    return float(box.top_center[2] - z), float(angle)
