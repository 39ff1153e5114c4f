"""Content fingerprints of a clip: what it is, not where it is stored.

A clip's digest hashes its arrays (root position, root orientation, joint positions), first
cast to float32 and then rounded to `QUANTUM` (1e-4 rad or m), so the same motion read from
two files, written and read back, or mirrored by two processes hashes the same. Window hashes
hash every `window_frames`-frame slice the same way: a training clip records the windows that
start at multiples of `stride_frames`, a checked clip hashes the windows at every offset, so a
crop of a training clip at least `window_frames + stride_frames - 1` frames long shares at least
one window with it. Windows in which nothing moves (every frame the same) are left out: two
different clips may both stand still. File paths never enter.

A training record (`training_record`) is plain data a checkpoint can store: for every clip
trained on, its name, group, digest and window hashes, all hex strings.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from bwm.motion.motion import Motion

QUANTUM = 1e-4
"""Rounding step of the hashed arrays (radians for angles and quaternion terms, metres)."""
WINDOW_FRAMES = 32
"""Frames per hashed window (0.64 s at 50 Hz)."""
STRIDE_FRAMES = 16
"""Spacing of the windows a training clip records."""
RECORD_VERSION = 1
"""Format of the plain-data training record."""


def quantized(motion: Motion) -> np.ndarray:
    """The hashed content of a clip: (T, 7 + J) int64 multiples of `QUANTUM`.

    Columns: root position (3), root quaternion w, x, y, z with w >= 0 (q and -q are one
    rotation), joint positions (J). Values are cast to float32 before rounding.
    """
    quat = motion.root_quat_w * np.where(motion.root_quat_w[:, :1] < 0, -1.0, 1.0)
    arrays = np.concatenate([motion.root_pos_w, quat, motion.joint_pos], axis=1)
    return np.round(arrays.astype(np.float32).astype(np.float64) / QUANTUM).astype(np.int64)


def _hash(rows: np.ndarray) -> str:
    header = np.asarray(rows.shape, dtype="<i8").tobytes()
    return hashlib.blake2b(header + rows.astype("<i8").tobytes(), digest_size=8).hexdigest()


def digest(motion: Motion) -> str:
    """Hex digest (16 characters) of the whole clip's quantized arrays."""
    return _hash(quantized(motion))


def window_hashes(
    motion: Motion, stride_frames: int = 1, window_frames: int = WINDOW_FRAMES
) -> list[str]:
    """Hex hashes of the windows starting at 0, stride, 2 stride, ... (moving windows only).

    Args:
        motion: Any clip; one shorter than `window_frames` has no windows.
        stride_frames: 1 hashes every offset (the checked side), `STRIDE_FRAMES` the training side.
        window_frames: Frames per window.

    Returns:
        Distinct hashes in order of first appearance.
    """
    if stride_frames < 1 or window_frames < 2:
        raise ValueError("stride_frames must be >= 1 and window_frames >= 2")
    q = quantized(motion)
    # A frame that differs from the previous one: a window moves if any of its frames past the
    # first does.
    changed = np.concatenate([[0], np.any(q[1:] != q[:-1], axis=1).cumsum()])
    out: dict[str, None] = {}
    for start in range(0, q.shape[0] - window_frames + 1, stride_frames):
        stop = start + window_frames
        if changed[stop - 1] > changed[start]:
            out[_hash(q[start:stop])] = None
    return list(out)


@dataclass(frozen=True, kw_only=True)
class ClipPrint:
    """The fingerprint of one training clip."""

    name: str
    """Clip name in its corpus."""
    group: str
    """The clip's group (its name when the manifest gives none)."""
    digest: str
    """`digest` of the clip."""
    windows: tuple[str, ...]
    """`window_hashes` at `STRIDE_FRAMES`."""


def clip_print(motion: Motion, name: str, group: str) -> ClipPrint:
    """The training-side fingerprint of `motion` (called `name`, in `group`)."""
    return ClipPrint(
        name=name,
        group=group or name,
        digest=digest(motion),
        windows=tuple(window_hashes(motion, STRIDE_FRAMES)),
    )


def record_from_prints(prints: Iterable[ClipPrint]) -> dict:
    """The plain-data training record of these clips (what a checkpoint stores)."""
    return {
        "version": RECORD_VERSION,
        "quantum": QUANTUM,
        "window_frames": WINDOW_FRAMES,
        "stride_frames": STRIDE_FRAMES,
        "clips": [
            {"name": p.name, "group": p.group, "digest": p.digest, "windows": list(p.windows)}
            for p in prints
        ],
    }


def training_record(corpus) -> dict:
    """The training record of every clip of `corpus` (a `bwm.motion.corpus.Corpus`).

    Raises:
        BwmInputError: A clip's motion cannot be read.
    """
    from bwm.motion.io import read_motion
    from bwm.robots import get_robot

    joints = get_robot(corpus.robot).joint_names
    prints = []
    for clip in corpus.clips:
        motion = read_motion(corpus.path(clip.motion), joints)
        prints.append(clip_print(motion, clip.name, clip.group_key))
    return record_from_prints(prints)
