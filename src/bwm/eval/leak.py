"""Was an evaluated clip in the training data? The check of a checkpoint's training record.

`bwm train` and `bwm distill` store in every checkpoint, under `RECORD_KEY`, the fingerprint of
every clip they trained on (`bwm.motion.fingerprint.training_record`: name, group, digest,
window hashes). An evaluated clip is flagged when its digest or any of its windows (at every
offset, so a crop is found) matches the record, when those of its mirror image do (a mirrored
copy of it was trained on), or when its group is one the record trained on (time-scaled copies
and other retargets of one capture share a group). Paths never enter. Peers and `hold` have no
record: nothing can be flagged for them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from bwm.motion.augment import mirror
from bwm.motion.corpus import Corpus
from bwm.motion.fingerprint import digest, window_hashes
from bwm.motion.motion import Motion

RECORD_KEY = "training_clips"
"""Checkpoint key of the training record (plain data)."""


@dataclass(frozen=True)
class RecordIndex:
    """A training record's digests, windows and groups as sets, for fast look-up."""

    digests: dict[str, str]
    """Digest -> name of the training clip."""
    windows: dict[str, str]
    """Window hash -> name of (one) training clip holding it."""
    groups: frozenset[str]
    """Groups of the training clips."""
    window_frames: int
    """Frames per hashed window of the record."""


def index_record(record: dict) -> RecordIndex:
    """The look-up sets of a record written by `training_record`."""
    digests, windows = {}, {}
    for clip in record["clips"]:
        digests[clip["digest"]] = clip["name"]
        for w in clip["windows"]:
            windows.setdefault(w, clip["name"])
    groups = frozenset(c["group"] for c in record["clips"])
    return RecordIndex(digests, windows, groups, int(record["window_frames"]))


def leak_reasons(index: RecordIndex, group: str, motion: Motion) -> list[str]:
    """Why the clip `motion` (of group `group`) counts as trained on; [] when it does not.

    Args:
        index: The checkpoint's record, indexed.
        group: The clip's group key (its group, or its name).
        motion: The clip's motion, as evaluated.
    """
    reasons = []
    if group in index.groups:
        reasons.append(f"group {group!r} trained on")
    try:
        images = [("", motion), ("mirror image ", mirror(motion))]
    except ValueError:  # joints without left/right twins: no mirror image to compare
        images = [("", motion)]
    for what, m in images:
        if digest(m) in index.digests:
            reasons.append(f"{what}identical to training clip {index.digests[digest(m)]!r}")
            continue
        shared = [w for w in window_hashes(m, 1, index.window_frames) if w in index.windows]
        if shared:
            reasons.append(
                f"{what}shares {len(shared)} windows with training clip "
                f"{index.windows[shared[0]]!r}"
            )
    return reasons


def flag_corpus(record: dict | None, corpus: Corpus) -> dict[str, list[str]]:
    """Clip name -> reasons, for the clips of `corpus` the record says were trained on.

    `record` None (a peer, `hold`, a checkpoint from before records) flags nothing.
    """
    if record is None:
        return {}
    from bwm.motion.io import read_motion
    from bwm.robots import get_robot

    index = index_record(record)
    joints = get_robot(corpus.robot).joint_names
    out = {}
    for clip in corpus.clips:
        reasons = leak_reasons(index, clip.group_key, read_motion(corpus.path(clip.motion), joints))
        if reasons:
            out[clip.name] = reasons
    return out


def checkpoint_record(path: str | Path) -> dict | None:
    """The training record a checkpoint stores, or None when it has none."""
    from bwm.checkpoint import load_checkpoint

    record = load_checkpoint(path).get(RECORD_KEY)
    return record if isinstance(record, dict) and "clips" in record else None


def policy_overlap(spec: str, corpora: dict[str, Corpus]) -> dict[str, dict[str, list[str]]] | None:
    """Split -> flagged clip -> reasons for the policy `spec`; None when it has no record.

    `hold` and the peer trackers have none; nor has a checkpoint written before records.
    """
    from bwm.eval.peers import is_peer_name

    if is_peer_name(spec):
        return None
    record = checkpoint_record(spec)
    if record is None:
        return None
    return {split: flag_corpus(record, corpus) for split, corpus in corpora.items()}


def overlap_notes(overlaps: dict[str, dict[str, dict[str, list[str]]] | None]) -> list[str]:
    """Table 3 notes of `policy_overlap` per policy name: one WARNING per policy with a flag."""
    lines, unrecorded = [], [n for n, o in overlaps.items() if o is None]
    for name, overlap in overlaps.items():
        if overlap is None:
            continue
        flagged = {c: r for per_split in overlap.values() for c, r in per_split.items()}
        if not flagged:
            lines.append(f"{name}: no evaluated clip is in its training record.")
            continue
        which = "; ".join(f"{c} ({', '.join(r)})" for c, r in sorted(flagged.items()))
        lines.append(
            f"WARNING: {name} was trained on {len(flagged)} of the evaluated clips "
            f"(rows marked in_training): {which}"
        )
    if unrecorded:
        lines.append(
            f"No training record (nothing can be flagged): {', '.join(unrecorded)} "
            "(`hold`, peer trackers and checkpoints written before records have none)."
        )
    return lines
