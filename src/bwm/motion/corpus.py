"""The corpus manifest: which clips exist, how long they are, and their terrain.

A manifest is a JSON file `{"version": 1, "robot": "g1", "clips": [...]}`; each clip has a
`name`, a `motion` path, `num_frames`, `duration_s`, an optional `terrain` path (a bwm terrain
JSON or a mesh), an optional terrain `label`, a free `source` and an optional `group` (clips made
from one capture: retargets, mirror images, time-scaled copies; a split keeps a group on one
side; manifests written before the field load with none). Paths are stored relative to
the manifest's folder so a corpus can be moved as a whole.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from bwm.atomic import atomic_write_text
from bwm.errors import BwmInputError

MANIFEST_VERSION = 1
TERRAIN_LABELS = ("flat", "stairs", "seat", "platform", "other")
"""Terrain categories: flat ground, then the four of the paper's Table 4."""


@dataclass(frozen=True, kw_only=True)
class ClipEntry:
    """One clip of a corpus."""

    name: str
    """Unique clip name within the corpus."""
    motion: str
    """Motion file, relative to the manifest folder (or absolute)."""
    num_frames: int
    """Frames at the corpus frame rate."""
    duration_s: float
    """Length in seconds."""
    terrain: str | None = None
    """Terrain file (bwm terrain JSON, or a mesh such as .obj), relative like `motion`."""
    label: str | None = None
    """Terrain category, one of TERRAIN_LABELS, or None if not yet annotated."""
    source: str = ""
    """Provenance (package, dataset, generator)."""
    group: str = ""
    """Clips derived from one another share a non-empty group and land on the same side of
    every split; empty: the clip is its own group (see `group_key`)."""

    def __post_init__(self) -> None:
        if self.label is not None and self.label not in TERRAIN_LABELS:
            raise ValueError(f"clip {self.name!r}: label {self.label!r} not in {TERRAIN_LABELS}")

    @property
    def group_key(self) -> str:
        """The clip's group, or its own name when it has none."""
        return self.group or self.name


@dataclass(frozen=True, kw_only=True)
class Corpus:
    """A manifest loaded in memory; `root` is the folder relative paths start from."""

    root: Path
    """Folder that relative paths in the manifest are relative to."""
    robot: str
    """Robot the clips were retargeted to."""
    clips: tuple[ClipEntry, ...]
    """The clips, in manifest order."""

    def __post_init__(self) -> None:
        names = [c.name for c in self.clips]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"duplicate clip names in corpus: {dupes}")

    def path(self, relative: str) -> Path:
        """Absolute path of a manifest path."""
        p = Path(relative)
        return p if p.is_absolute() else self.root / p

    def clip(self, name: str) -> ClipEntry:
        """The clip called `name`."""
        for c in self.clips:
            if c.name == name:
                return c
        raise KeyError(f"no clip {name!r} in the corpus at {self.root}")

    def with_clip(self, entry: ClipEntry) -> Corpus:
        """A copy where `entry` replaces the clip of the same name (or is appended)."""
        clips = [entry if c.name == entry.name else c for c in self.clips]
        if entry.name not in {c.name for c in self.clips}:
            clips.append(entry)
        return replace(self, clips=tuple(clips))

    def absolute(self) -> Corpus:
        """A copy whose motion and terrain paths are absolute (safe to save anywhere)."""

        def fix(p: str | None) -> str | None:
            return None if p is None else str(self.path(p).resolve())

        clips = tuple(replace(c, motion=fix(c.motion), terrain=fix(c.terrain)) for c in self.clips)
        return replace(self, root=self.root.resolve(), clips=clips)

    @property
    def duration_s(self) -> float:
        """Total length of all clips."""
        return sum(c.duration_s for c in self.clips)

    def digest(self) -> str:
        """Content hash of the manifest entries (not of the files), for checkpoints."""
        text = json.dumps([asdict(c) for c in self.clips], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def load_corpus(path: str | Path) -> Corpus:
    """Read a manifest; one clear error if it is not one."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
        clips = tuple(ClipEntry(**c) for c in raw["clips"])
        return Corpus(root=path.parent, robot=raw.get("robot", "g1"), clips=clips)
    except FileNotFoundError:
        raise BwmInputError(
            path, "no such manifest", "run `bwm data samples` or `bwm motion import` to make one"
        ) from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise BwmInputError(
            path, f"not a bwm corpus manifest ({exc})", "regenerate it with `bwm motion import`"
        ) from None


def save_corpus(corpus: Corpus, path: str | Path) -> None:
    """Write a manifest atomically (temporary name, then rename)."""
    path = Path(path)
    text = json.dumps(
        {
            "version": MANIFEST_VERSION,
            "robot": corpus.robot,
            "clips": [asdict(c) for c in corpus.clips],
        },
        indent=1,
    )
    atomic_write_text(path, text + "\n")
