"""New clips from old ones: the left-right mirror image and the same motion played faster or slower.

A corpus with one in-place turn teaches turning one way at one speed; its mirror turns the other
way and its time-scaled copies turn faster and slower. Both transforms act on the clip's own
arrays (no retargeting): the mirror reflects the world in the x-z plane of the world frame, which
for a robot whose left and right halves are reflections of each other (the G1's are) maps a
feasible motion onto a feasible motion: left and right joints swap, roll (x axis) and yaw (z axis)
joints change sign, and pitch joints (y axis, the mirror plane's normal) keep theirs, because a
reflection S maps a rotation about axis a by angle t to a rotation about -S a by t.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from bwm.motion.motion import Motion
from bwm.motion.quat import continuous
from bwm.motion.resample import resample

_NEGATED = ("_roll_", "_yaw_")
"""Joint-name parts of the joints whose sign flips in the mirror (axes x or z; pitch is y)."""


def mirror_joint_map(joint_names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Where each mirrored joint reads from and with which sign.

    Args:
        joint_names: Control-order joint names using `left_` / `right_` prefixes.

    Returns:
        (source index (J,), sign (J,)): mirrored[:, j] = sign[j] * original[:, source[j]].

    Raises:
        ValueError: A `left_` joint has no `right_` twin (or the reverse).
    """
    index = {n: i for i, n in enumerate(joint_names)}
    source, sign = [], []
    for name in joint_names:
        twin = name
        if name.startswith("left_"):
            twin = "right_" + name[len("left_") :]
        elif name.startswith("right_"):
            twin = "left_" + name[len("right_") :]
        if twin not in index:
            raise ValueError(f"joint {name!r} has no mirror twin {twin!r}")
        source.append(index[twin])
        sign.append(-1.0 if any(p in name + "_" for p in _NEGATED) else 1.0)
    return np.asarray(source), np.asarray(sign)


def mirror(motion: Motion) -> Motion:
    """The clip reflected in the world's x-z plane (y -> -y), left and right swapped.

    Root position (x, y, z) -> (x, -y, z); root orientation w, x, y, z -> w, -x, y, -z (the
    reflection conjugates the rotation: R -> S R S with S = diag(1, -1, 1)).

    Args:
        motion: A clip whose joints come in `left_` / `right_` pairs.

    Returns:
        The mirrored clip, named `<name>__mirror`.
    """
    source, sign = mirror_joint_map(motion.joint_names)
    pos = motion.root_pos_w * np.array([1.0, -1.0, 1.0])
    quat = continuous(motion.root_quat_w * np.array([1.0, -1.0, 1.0, -1.0]))
    return replace(
        motion,
        name=f"{motion.name}__mirror",
        root_pos_w=pos,
        root_quat_w=quat,
        joint_pos=motion.joint_pos[:, source] * sign,
        meta=dict(motion.meta, augmented="mirror"),
    )


def time_scaled(motion: Motion, speed: float) -> Motion:
    """The clip played `speed` times as fast, at its own frame rate.

    Args:
        motion: Any clip.
        speed: > 0; 2 takes half the time, 0.5 twice the time.

    Returns:
        The clip resampled (linear joints and root position, slerp root orientation), named
        `<name>__x<speed>`.

    Raises:
        ValueError: speed <= 0 or not finite.
    """
    if not np.isfinite(speed) or speed <= 0:
        raise ValueError(f"speed must be finite and > 0, got {speed}")
    fast = replace(motion, fps=motion.fps * speed)
    out = resample(fast, motion.fps)
    return replace(out, name=f"{motion.name}__x{speed:g}", meta=dict(out.meta, speed=speed))
