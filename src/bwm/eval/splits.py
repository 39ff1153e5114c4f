"""The four evaluation splits of paper 4.1, built from any corpus manifest.

- standard: flat-ground clips held out from training;
- terrain: terrain clips held out from training, evaluated with their boxes loaded;
- ood: implausible references made from the standard clips, cycling through every OOD kind;
- fall: the standard clips again, started from fallen poses drawn from a bank whose seed
  stream is disjoint from training's (`bwm.cli.eval` builds both banks and asserts, by qpos,
  that they share no pose).

What is held out is decided per group, never per clip, so that clips derived from one another
(`ClipEntry.group`: retargets of one capture, mirror images, time-scaled copies) land on one
side. The rule is stable: adding clips to a corpus never moves an existing clip across it,
except through rule 3's fix-up of a terrain label that had none or all of its groups held out
(or by giving a flat group its first box-terrain clip, which makes it a Terrain group).

1. Pinned groups. `pinned_splits.json` (in this package) fixes the side of every group of the
   data bwm fetches, at seed 0: of the 21-clip sample corpus, five flat clips held out as
   Standard and everything else in training (the shipped `pretrained` was distilled without
   those five); of the real human captures (`bwm data humans`), the OMOMO take
   `sub10_largebox_049` held out as Standard, the climb `mocap_climb_seq_1` as Terrain, and
   the climb `mocap_climb_seq_0` and the other OMOMO take (whose holosoma retarget is a
   training sample) in training. Pinned groups take no part in rules 2 and 3.
2. Every other group (or every group at another seed) is held out iff a stable hash of
   (seed, split, group) maps below the split's fraction (`held_out_by_hash`): the decision
   depends on nothing else in the corpus, and the fraction is the expected share of groups.
   A group with a box-terrain clip is a Terrain group (the label of the first such clip by name),
   otherwise one with a flat clip a Standard group; one with only mesh-terrain clips stays in
   training (mesh terrain cannot be played on box slots).
3. Terrain, per label: a label with two or more groups gets at least one held out and never
   all (the group with the lowest hash is held out, or the one with the highest kept), so only
   a label that needed the fix-up depends on its other groups; a label with a single group
   stays in training and is reported.

A held-out group's flat clips go to Standard and its box-terrain clips to Terrain; its other
clips are held out from training too (listed in `splits.json` under "held_out_unevaluated").
`build_splits` writes one corpus manifest per split (so every tool reads them the same way),
the training manifest of what is left, and `splits.json` with each split's size in clips and
seconds, which split starts fallen and which terrain labels could not be held out.
"""

from __future__ import annotations

import hashlib
import importlib.resources
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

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
    """Expected fraction of the flat groups (not pinned) held out as Standard."""
    terrain_fraction: float = 0.25
    """Expected fraction of each terrain label's groups held out as Terrain (then at least one
    and never all, for a label of two or more groups)."""
    ood_per_clip: int = 2
    """OOD variants made from each Standard clip (the kinds are cycled through)."""
    seed: int = 0
    """Seed of the hold-out hashes and the OOD generators; at `PINNED_SEED` the pinned groups
    keep their side."""
    ood: OODCfg = field(default_factory=OODCfg)
    """Strength of the OOD perturbations."""

    def __post_init__(self) -> None:
        if not 0 < self.standard_fraction < 1 or not 0 < self.terrain_fraction < 1:
            raise ValueError("standard_fraction and terrain_fraction must be in (0, 1)")
        if self.ood_per_clip < 1:
            raise ValueError("ood_per_clip must be >= 1")


PINNED_SEED = 0
"""The seed at which `pinned_splits.json` applies."""


def pinned_sides() -> dict[str, str]:
    """Group -> "standard", "terrain" or "train" for the groups of the shipped data (seed 0)."""
    raw = json.loads((importlib.resources.files("bwm.eval") / "pinned_splits.json").read_text())
    return {g: side for side in ("standard", "terrain", "train") for g in raw.get(side, ())}


def group_hash(seed: int, split: str, group: str) -> float:
    """A stable number in [0, 1) of (seed, split, group): the same in every process and version."""
    key = json.dumps([int(seed), split, group]).encode()
    return int.from_bytes(hashlib.blake2b(key, digest_size=8).digest(), "big") / 2.0**64


def held_out_by_hash(seed: int, split: str, group: str, fraction: float) -> bool:
    """Rule 2 of the module docstring: the group is held out iff its hash is below `fraction`."""
    return group_hash(seed, split, group) < fraction


def _box_terrain(c: ClipEntry) -> bool:
    return c.label not in (None, "flat") and c.terrain is not None and c.terrain.endswith(".json")


def held_out_groups(clips: list[ClipEntry], cfg: SplitCfg) -> tuple[set[str], list[str]]:
    """The held-out group keys, and the terrain labels with a single group (kept for training)."""
    groups: dict[str, list[ClipEntry]] = {}
    for c in clips:
        groups.setdefault(c.group_key, []).append(c)
    pinned = pinned_sides() if cfg.seed == PINNED_SEED else {}
    held, by_label = set(), {}
    for key, members in groups.items():
        boxes = [c for c in members if _box_terrain(c)]
        if key in pinned:
            if pinned[key] != "train":
                held.add(key)
        elif boxes:
            label = str(min(boxes, key=lambda c: c.name).label)
            by_label.setdefault(label, []).append(key)
        elif any(c.label in (None, "flat") for c in members) and held_out_by_hash(
            cfg.seed, "standard", key, cfg.standard_fraction
        ):
            held.add(key)
    single = []
    for label, keys in sorted(by_label.items()):
        if len(keys) < 2:
            single.append(label)
            continue
        h = {k: group_hash(cfg.seed, "terrain", k) for k in keys}
        out = {k for k in keys if h[k] < cfg.terrain_fraction}
        if not out:
            out = {min(keys, key=h.__getitem__)}
        elif len(out) == len(keys):
            out.discard(max(keys, key=h.__getitem__))
        held |= out
    return held, single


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
                    group=clip.group_key,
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
    held_groups, not_held = held_out_groups(clips, cfg)
    held_clips = [c for c in clips if c.group_key in held_groups]
    # Annotation gives every clip a terrain file, empty for flat ground: the label decides.
    standard = [c for c in held_clips if c.label in (None, "flat")]
    terrain = [c for c in held_clips if _box_terrain(c)]
    held = {c.name for c in held_clips}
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
        "pinned": cfg.seed == PINNED_SEED,
        "sizes": {
            name: {
                "clips": len(c.clips),
                "groups": len({e.group_key for e in c.clips}),
                "seconds": round(c.duration_s, 2),
            }
            for name, c in {**splits, "train": train}.items()
        },
        "held_out_unevaluated": sorted(held - {c.name for c in standard + terrain}),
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


def sample_training_split(root: Path | None = None) -> Corpus:
    """The training split (seed 0) of the sample corpus: what `bwm train` uses by default.

    Built once into `<cache>/samples/splits` (in a temporary folder, then renamed into place,
    so a half-written split is never read) and read from there afterwards.
    """
    import os
    import shutil
    import tempfile

    from bwm.motion.samples import cache_dir, fetch_samples

    out = (root or cache_dir()) / "samples" / "splits"
    samples = fetch_samples(root)
    try:  # reused only when built by this rule from these very samples
        meta = read_meta(out)
        if meta.get("pinned") and meta.get("corpus_digest") == samples.digest():
            train = load_corpus(out / "train" / "manifest.json")
            if all(train.path(c.motion).is_file() for c in train.clips):
                return train
    except BwmInputError:
        pass
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".splits-", dir=out.parent))
    try:
        build_splits(samples, tmp, SplitCfg(seed=PINNED_SEED))
        write_meta(tmp, {**read_meta(tmp), "corpus_digest": samples.digest()})
        if out.exists():
            shutil.rmtree(out)  # built from other samples or by an older rule
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return load_corpus(out / "train" / "manifest.json")
