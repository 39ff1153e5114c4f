"""The four evaluation splits of paper 4.1, built from any corpus manifest.

- standard: flat-ground clips held out from training (a seeded fraction);
- terrain: terrain clips held out from training (a seeded fraction of each terrain label; a
  label with a single clip stays in training and is reported as not held out), evaluated with
  their boxes loaded;
- ood: implausible references made from the standard clips, cycling through every OOD kind;
- fall: the standard clips again, started from fallen poses drawn from a bank whose seed
  stream is disjoint from training's (`bwm.cli.eval` builds both banks and asserts, by qpos,
  that they share no pose).

`build_splits` writes one corpus manifest per split (so every tool reads them the same way),
the training manifest of what is left, and `splits.json` saying which split starts fallen and
which terrain labels could not be held out.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bwm.atomic import atomic_write_text
from bwm.errors import BwmInputError
from bwm.eval.ood import OOD_KINDS, OODCfg, make_ood, plausible_path, plausible_reference
from bwm.motion.corpus import ClipEntry, Corpus, load_corpus, save_corpus
from bwm.motion.io import read_motion, write_npz
from bwm.robots import get_robot
from bwm.robots.model import RobotModel

SPLITS = ("standard", "terrain", "ood", "fall")


@dataclass(frozen=True, kw_only=True)
class SplitCfg:
    """How the splits are drawn."""

    standard_fraction: float = 0.25
    """Fraction of the flat clips held out as Standard (at least one)."""
    terrain_fraction: float = 0.25
    """Fraction of each terrain label's clips held out as Terrain (at least one, never all)."""
    ood_per_clip: int = 2
    """OOD variants made from each Standard clip (the kinds are cycled through)."""
    seed: int = 0
    """Seed of the hold-out draw and the OOD generators."""
    ood: OODCfg = field(default_factory=OODCfg)
    """Strength of the OOD perturbations."""

    def __post_init__(self) -> None:
        if not 0 < self.standard_fraction < 1 or not 0 < self.terrain_fraction < 1:
            raise ValueError("standard_fraction and terrain_fraction must be in (0, 1)")
        if self.ood_per_clip < 1:
            raise ValueError("ood_per_clip must be >= 1")


def _hold_out(clips: list[ClipEntry], fraction: float, gen: np.random.Generator):
    """A seeded `fraction` of `clips` (at least one; all of them if there is only one)."""
    count = max(1, round(fraction * len(clips)))
    picks = sorted(gen.choice(len(clips), size=min(count, len(clips)), replace=False))
    return [clips[i] for i in picks]


def _hold_out_terrain(terrain: list[ClipEntry], cfg: SplitCfg) -> tuple[list[ClipEntry], list[str]]:
    """Held-out terrain clips per label, and the labels too small to hold out."""
    gen = np.random.default_rng([cfg.seed, 1])  # a stream apart from the Standard draw's
    held, kept = [], []
    for label in sorted({str(c.label) for c in terrain}):
        clips = [c for c in terrain if c.label == label]
        if len(clips) < 2:
            kept.append(label)
            continue
        count = min(len(clips) - 1, max(1, round(cfg.terrain_fraction * len(clips))))
        held += _hold_out(clips, count / len(clips), gen)
    return held, kept


def _ood_clips(standard: list[ClipEntry], out: Path, cfg: SplitCfg, rm: RobotModel):
    kinds = list(OOD_KINDS)
    clips, n = [], 0
    for clip in standard:
        motion = read_motion(clip.motion, rm.robot.joint_names)
        for _ in range(cfg.ood_per_clip):
            kind = kinds[n % len(kinds)]
            bad = make_ood(motion, kind, seed=cfg.seed * 1000 + n, cfg=cfg.ood)
            write_npz(out / f"{bad.name}.npz", bad, rm)
            plausible = plausible_reference(motion, bad, rm.joint_range_rad)
            write_npz(plausible_path(out / f"{bad.name}.npz"), plausible, rm)
            clips.append(
                ClipEntry(
                    name=bad.name,
                    motion=f"{bad.name}.npz",
                    num_frames=bad.num_frames,
                    duration_s=bad.duration_s,
                    label="flat",
                    source=f"ood:{kind} of {clip.name}",
                )
            )
            n += 1
    return clips


def _readable(
    clips: list[ClipEntry], rm: RobotModel, on_skip: Callable[[str, BwmInputError], None] | None
) -> tuple[list[ClipEntry], dict[str, str]]:
    """The clips whose motion reads, and the problem of each one that does not."""
    good, skipped = [], {}
    for clip in clips:
        try:
            read_motion(clip.motion, rm.robot.joint_names)
        except BwmInputError as exc:
            skipped[clip.name] = f"{exc.problem}. Fix: {exc.fix}"
            if on_skip is not None:
                on_skip(clip.name, exc)
            continue
        good.append(clip)
    return good, skipped


def build_splits(
    corpus: Corpus,
    out: Path,
    cfg: SplitCfg | None = None,
    on_skip: Callable[[str, BwmInputError], None] | None = None,
) -> dict[str, Corpus]:
    """Write the four split manifests, the training manifest and `splits.json` under `out`.

    A clip whose motion cannot be read is left out of every split (`on_skip` hears of it, and
    `splits.json` lists it under "skipped"); the others go on.
    """
    cfg = cfg or SplitCfg()
    rm = RobotModel.build(get_robot(corpus.robot))
    clips, skipped = _readable(list(corpus.absolute().clips), rm, on_skip)
    # Annotation gives every clip a terrain file, empty for flat ground: the label decides.
    flat = [c for c in clips if c.label in (None, "flat")]
    gen = np.random.default_rng(cfg.seed)
    standard = _hold_out(flat, cfg.standard_fraction, gen) if flat else []
    # Terrain is evaluated on box slots: a clip whose terrain is a mesh stays in training.
    all_terrain = [
        c
        for c in clips
        if c.label not in (None, "flat") and c.terrain is not None and c.terrain.endswith(".json")
    ]
    terrain, not_held = _hold_out_terrain(all_terrain, cfg)
    held = {c.name for c in standard} | {c.name for c in terrain}
    (out / "ood").mkdir(parents=True, exist_ok=True)
    splits = {
        "standard": Corpus(root=out / "standard", robot=corpus.robot, clips=tuple(standard)),
        "terrain": Corpus(root=out / "terrain", robot=corpus.robot, clips=tuple(terrain)),
        "ood": Corpus(
            root=out / "ood",
            robot=corpus.robot,
            clips=tuple(_ood_clips(standard, out / "ood", cfg, rm)),
        ),
        "fall": Corpus(root=out / "fall", robot=corpus.robot, clips=tuple(standard)),
    }
    train = Corpus(
        root=out / "train", robot=corpus.robot, clips=tuple(c for c in clips if c.name not in held)
    )
    for name, split in {**splits, "train": train}.items():
        save_corpus(split, out / name / "manifest.json")
    meta = {
        "splits": {
            s: {
                "manifest": f"{s}/manifest.json",
                "fallen_start": s == "fall",
                "clips": len(splits[s].clips),
            }
            for s in SPLITS
        },
        "train": "train/manifest.json",
        "seed": cfg.seed,
        "terrain_not_held_out": not_held,
        "skipped": skipped,
    }
    write_meta(out, meta)
    return splits


def write_meta(out: Path, meta: dict) -> None:
    """Write `splits.json` under `out` atomically."""
    atomic_write_text(out / "splits.json", json.dumps(meta, indent=1) + "\n")


def read_meta(out: Path) -> dict:
    """`splits.json` of a split folder, or one clear error."""
    path = out / "splits.json"
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise BwmInputError(path, "no such file", "run `bwm eval build-splits` first") from None
    except ValueError as exc:
        raise BwmInputError(
            path, f"not a split file ({exc})", "rerun `bwm eval build-splits`"
        ) from None
    if not isinstance(meta, dict):
        raise BwmInputError(path, "not a split file", "rerun `bwm eval build-splits`")
    return meta


def load_split(out: Path, name: str) -> tuple[Corpus, bool]:
    """A split written by `build_splits`: its corpus and whether it starts fallen."""
    path = out / "splits.json"
    try:
        meta = json.loads(path.read_text())["splits"][name]
        manifest, fallen = out / meta["manifest"], bool(meta["fallen_start"])
    except FileNotFoundError:
        raise BwmInputError(path, "no such file", "run `bwm eval build-splits` first") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise BwmInputError(
            path, f"not a split file ({type(exc).__name__}: {exc})", "rerun `bwm eval build-splits`"
        ) from None
    return load_corpus(manifest), fallen
