"""`Box` and `Terrain`: the geometry a clip was performed on, as oriented boxes.

A box's local z axis is its support normal; `half_extents[2]` is the half thickness along it.
Terrain files are JSON:
`{"boxes": [{"center": [x, y, z], "quat": [w, x, y, z], "half_extents": [hx, hy, hz]}, ...],
"contact_links": [...], "source": "...", "params": {...}}`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from bwm.atomic import atomic_write_text
from bwm.errors import BwmInputError


@dataclass(frozen=True)
class Box:
    """One oriented box in the world frame."""

    center: np.ndarray
    """Centre, metres, shape (3,)."""
    quat: np.ndarray
    """Orientation w, x, y, z, shape (4,); local z is the support normal."""
    half_extents: np.ndarray
    """Half sizes along the local axes, metres, shape (3,)."""

    def __post_init__(self) -> None:
        for name, n in (("center", 3), ("quat", 4), ("half_extents", 3)):
            arr = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
            if arr.shape != (n,) or not np.isfinite(arr).all():
                raise ValueError(f"box {name} must be {n} finite numbers, got {arr}")
            object.__setattr__(self, name, arr)
        if (self.half_extents <= 0).any():
            raise ValueError(f"box half extents must be positive, got {self.half_extents}")
        object.__setattr__(self, "quat", self.quat / np.linalg.norm(self.quat))

    @property
    def rotation(self) -> np.ndarray:
        """Rotation matrix, columns are the local axes in the world, shape (3, 3)."""
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, self.quat)
        return mat.reshape(3, 3)

    @property
    def normal(self) -> np.ndarray:
        """Support normal (local z) in the world, shape (3,)."""
        return self.rotation[:, 2]

    @property
    def top_center(self) -> np.ndarray:
        """Centre of the support face, shape (3,)."""
        return self.center + self.half_extents[2] * self.normal

    def to_json(self) -> dict:
        """JSON-ready dict."""
        return {
            "center": self.center.tolist(),
            "quat": self.quat.tolist(),
            "half_extents": self.half_extents.tolist(),
        }


@dataclass(frozen=True)
class Terrain:
    """The supports of one clip."""

    boxes: tuple[Box, ...]
    """The boxes, any order."""
    contact_links: tuple[str, ...] = ()
    """Links whose contacts produced the boxes (empty for hand-made terrain)."""
    source: str = ""
    """Clip or generator the terrain belongs to."""
    params: dict = field(default_factory=dict)
    """Parameters of the annotation run that made it."""

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centres (K, 3), quaternions (K, 4) and half extents (K, 3) of all boxes."""
        if not self.boxes:
            return np.zeros((0, 3)), np.zeros((0, 4)), np.zeros((0, 3))
        c, q, h = (
            np.stack([getattr(b, f) for b in self.boxes])
            for f in ("center", "quat", "half_extents")
        )
        return c, q, h

    def to_json(self) -> dict:
        """JSON-ready dict in the documented layout."""
        return {
            "boxes": [b.to_json() for b in self.boxes],
            "contact_links": list(self.contact_links),
            "source": self.source,
            "params": self.params,
        }

    def to_mjcf(self, name_prefix: str = "terrain") -> str:
        """An MJCF document with the boxes as static geoms of the world body."""
        geoms = "\n".join(
            f'    <geom name="{name_prefix}_{i}" type="box" pos="{_v(b.center)}" '
            f'quat="{_v(b.quat)}" size="{_v(b.half_extents)}"/>'
            for i, b in enumerate(self.boxes)
        )
        return (
            f'<mujoco model="{name_prefix}">\n  <worldbody>\n{geoms}\n  </worldbody>\n</mujoco>\n'
        )


def _v(x: np.ndarray) -> str:
    return " ".join(f"{v:.6g}" for v in x)


def save_terrain(terrain: Terrain, path: str | Path) -> None:
    """Write terrain JSON atomically."""
    atomic_write_text(path, json.dumps(terrain.to_json(), indent=1))


def load_terrain(path: str | Path) -> Terrain:
    """Read terrain JSON; one clear error if it is not one."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
        boxes = tuple(
            Box(np.array(b["center"]), np.array(b["quat"]), np.array(b["half_extents"]))
            for b in raw["boxes"]
        )
    except FileNotFoundError:
        raise BwmInputError(path, "no such terrain file", "run `bwm annotate` first") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise BwmInputError(
            path, f"not a bwm terrain file ({exc})", "regenerate it with `bwm annotate`"
        ) from None
    return Terrain(
        boxes, tuple(raw.get("contact_links", ())), raw.get("source", ""), raw.get("params", {})
    )
