"""The expert's validation clips: carved out of the training split, never trained on.

The held-out splits of `bwm eval build-splits` (Standard, Terrain, OOD, Fall) are never touched
while the expert trains; its learning curve and checkpoint selection are measured on a few
locomotion clips taken out of the training split instead (`docs/expert.md` gives the rule).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from bwm.errors import BwmInputError
from bwm.motion.corpus import Corpus, load_corpus, save_corpus

VALIDATION_CLIPS = (
    "walk_forward_loop_002__A024",
    "walk_backward_loop_001__A024",
    "arc_jog_left_loop_002__A029",
)
"""One forward walk, one backward walk and one jog of the seed-0 training split, each the
second take of a motion whose other take (or a close relative: jog forward/backward, the
clockwise jog arc) stays in training."""


def carve_validation(
    train: Corpus, names: tuple[str, ...] = VALIDATION_CLIPS
) -> tuple[Corpus, Corpus]:
    """Split `train` into (training clips, validation clips named `names`), order kept.

    Raises:
        BwmInputError: When a name is not a clip of `train`.
    """
    have = {c.name for c in train.clips}
    missing = [n for n in names if n not in have]
    if missing:
        raise BwmInputError(
            train.root,
            f"the validation clips {missing} are not in this training split",
            "pass the training split of `bwm eval build-splits --seed 0` or name clips it has",
        )
    keep = tuple(c for c in train.clips if c.name not in names)
    val = tuple(c for c in train.clips if c.name in names)
    return replace(train, clips=keep), replace(train, clips=val)


def write_expert_split(
    train_manifest: Path, out_dir: Path, names: tuple[str, ...] = VALIDATION_CLIPS
) -> tuple[Path, Path]:
    """Write `out_dir/train/manifest.json` and `out_dir/validation/manifest.json`.

    Clip paths are made absolute, so the manifests can live anywhere. Returns both paths.
    """
    fit, val = carve_validation(load_corpus(train_manifest).absolute(), names)
    paths = out_dir / "train" / "manifest.json", out_dir / "validation" / "manifest.json"
    for corpus, path in zip((fit, val), paths, strict=True):
        path.parent.mkdir(parents=True, exist_ok=True)
        save_corpus(corpus, path)
    return paths
