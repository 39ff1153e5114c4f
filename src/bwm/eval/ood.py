"""Physically implausible references made from real clips, for the OOD split (paper 4.1).

Each generator takes a clip and a seeded generator and returns a new clip labelled with its
kind in `meta["ood_kind"]`, plus the frames it altered in `meta["ood_frames"]` so an audit can
look exactly there. The perturbations are the families the paper names: self-penetration,
retargeting artefacts (joint jumps, foot skating, ground penetration, flipped frames), speeds
no G1 can follow, and poses beyond the joint limits. Beside these local glitches (a 1-2.5 s
stretch of an otherwise plausible clip) come whole-clip kinds: the entire clip beyond the joint
limits, the entire clip self-penetrating, the entire clip at 3x speed, so the OOD split is not
mostly an in-distribution clip with a short glitch. Whole-clip kinds ramp in over the first
`ramp_s` so the robot is not started inside its own body or past its limits.

Beside each OOD clip `bwm eval build-splits` writes its plausible reference
(`plausible_reference`, in `plausible_path`): what the clip asked for before it was made
implausible, frame by frame. The OOD split's MPKPE and its freeze test compare the robot with
that, not with the glitches, the sunk floor or the joints past their limits.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from bwm.errors import BwmInputError
from bwm.motion.io import read_motion
from bwm.motion.kinematics import forward_kinematics
from bwm.motion.motion import Motion
from bwm.motion.quat import rotation
from bwm.motion.resample import resample
from bwm.robots.model import RobotModel


@dataclass(frozen=True, kw_only=True)
class OODCfg:
    """How strong each perturbation is."""

    segment_s: tuple[float, float] = (1.0, 2.5)
    """Length range of the altered stretch of the clip."""
    arm_cross_rad: float = 1.3
    """Shoulder roll toward the body that drives the forearms through the torso."""
    jump_rad: float = 1.2
    """Size of an isolated joint jump."""
    jumps: int = 6
    """Number of joint jumps."""
    skate_amplitude_m: float = 0.25
    """Root sway at 3 Hz while the feet stay planted in the reference."""
    sink_m: float = 0.35
    """How far the whole body is pushed into the ground (beyond the 0.25 m fall test)."""
    flip_frames: int = 4
    """Consecutive frames whose root is turned by 180 degrees about z."""
    time_compression: float = 4.0
    """Speed-up factor of the 'speed' kind."""
    limit_gain: float = 2.5
    """Joint offsets from the default pose are multiplied by this (and pushed past limits)."""
    whole_clip_speed: float = 3.0
    """Speed-up factor of the whole-clip 'too_fast_3x' kind."""
    ramp_s: float = 0.5
    """Whole-clip kinds blend in over this long from the clip's start."""


def _segment(m: Motion, cfg: OODCfg, gen: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Frames of a random stretch and a smooth 0..1..0 blend weight over the whole clip."""
    length = int(np.clip(gen.uniform(*cfg.segment_s) * m.fps, 4, m.num_frames))
    start = int(gen.integers(0, m.num_frames - length + 1))
    frames = np.arange(start, start + length)
    w = np.zeros(m.num_frames)
    w[frames] = np.sin(np.pi * (np.arange(length) + 0.5) / length) ** 2
    return frames, w


def _whole(m: Motion, cfg: OODCfg) -> tuple[np.ndarray, np.ndarray]:
    """Every frame, and a weight that ramps 0..1 over `ramp_s` and then stays 1."""
    t = np.arange(m.num_frames) / m.fps
    w = np.clip(t / cfg.ramp_s, 0.0, 1.0)
    return np.arange(m.num_frames), np.sin(0.5 * np.pi * w) ** 2


def _with(m: Motion, kind: str, frames: np.ndarray, **arrays: np.ndarray) -> Motion:
    meta = dict(m.meta, ood_kind=kind, ood_frames=[int(frames[0]), int(frames[-1])])
    return replace(m, name=f"{m.name}__ood_{kind}", meta=meta, **arrays)


def self_penetration(m: Motion, cfg: OODCfg, gen: np.random.Generator) -> Motion:
    """Both arms swung across the torso, elbows folded: the forearms pass through the body."""
    return _crossed_arms(m, cfg, *_segment(m, cfg, gen), "self_penetration")


def self_penetration_clip(m: Motion, cfg: OODCfg, gen: np.random.Generator) -> Motion:
    """The forearms inside the torso for the whole clip."""
    return _crossed_arms(m, cfg, *_whole(m, cfg), "self_penetration_clip")


def _crossed_arms(m: Motion, cfg: OODCfg, frames: np.ndarray, w: np.ndarray, kind: str) -> Motion:
    q = m.joint_pos.copy()
    for side, sign in (("left", -1.0), ("right", 1.0)):
        roll = m.joint_names.index(f"{side}_shoulder_roll_joint")
        elbow = m.joint_names.index(f"{side}_elbow_joint")
        q[:, roll] += w * (sign * cfg.arm_cross_rad - q[:, roll])
        q[:, elbow] += w * (1.9 - q[:, elbow])
    return _with(m, kind, frames, joint_pos=q)


def joint_jumps(m: Motion, cfg: OODCfg, gen: np.random.Generator) -> Motion:
    """Isolated one-to-three-frame jumps on random joints (a retargeting artefact)."""
    q = m.joint_pos.copy()
    starts = gen.integers(0, m.num_frames - 3, size=cfg.jumps)
    for s in starts:
        j = int(gen.integers(0, q.shape[1]))
        q[s : s + int(gen.integers(1, 4)), j] += gen.choice([-1.0, 1.0]) * cfg.jump_rad
    return _with(m, "joint_jumps", np.sort(starts), joint_pos=q)


def foot_skating(m: Motion, cfg: OODCfg, gen: np.random.Generator) -> Motion:
    """The root sways sideways at 3 Hz while the legs keep the original stance."""
    frames, w = _segment(m, cfg, gen)
    t = np.arange(m.num_frames) / m.fps
    offset = w * cfg.skate_amplitude_m * np.sin(2 * np.pi * 3.0 * t)
    pos = m.root_pos_w + np.stack([0 * t, offset, 0 * t], axis=1)
    return _with(m, "foot_skating", frames, root_pos_w=pos)


def ground_penetration(m: Motion, cfg: OODCfg, gen: np.random.Generator) -> Motion:
    """The whole body sinks into the floor over a stretch."""
    frames, w = _segment(m, cfg, gen)
    pos = m.root_pos_w - np.outer(w * cfg.sink_m, [0.0, 0.0, 1.0])
    return _with(m, "ground_penetration", frames, root_pos_w=pos)


def flipped_frames(m: Motion, cfg: OODCfg, gen: np.random.Generator) -> Motion:
    """A few frames whose root faces backwards (a flipped-pose artefact)."""
    start = int(gen.integers(0, m.num_frames - cfg.flip_frames))
    frames = np.arange(start, start + cfg.flip_frames)
    quat = m.root_quat_w.copy()
    turn = rotation(np.array([[0.0, 0.0, 0.0, 1.0]]))  # 180 degrees about world z
    quat[frames] = (turn * rotation(quat[frames])).as_quat(scalar_first=True)
    return _with(m, "flipped_frames", frames, root_quat_w=quat)


def too_fast(m: Motion, cfg: OODCfg, gen: np.random.Generator) -> Motion:
    """The clip played several times faster than recorded."""
    fast = resample(replace(m, fps=m.fps * cfg.time_compression), m.fps)
    return _with(fast, "too_fast", np.arange(fast.num_frames))


def too_fast_3x(m: Motion, cfg: OODCfg, gen: np.random.Generator) -> Motion:
    """The whole clip at `whole_clip_speed` times its speed."""
    fast = resample(replace(m, fps=m.fps * cfg.whole_clip_speed), m.fps)
    return _with(fast, "too_fast_3x", np.arange(fast.num_frames))


def beyond_limits(
    m: Motion, cfg: OODCfg, gen: np.random.Generator, *, default: np.ndarray | None = None
) -> Motion:
    """Joint excursions from the default pose amplified over a stretch, far past the limits."""
    return _amplified(m, cfg, *_segment(m, cfg, gen), "beyond_limits", default)


def beyond_limits_clip(m: Motion, cfg: OODCfg, gen: np.random.Generator) -> Motion:
    """Joint excursions amplified past the limits for the whole clip."""
    return _amplified(m, cfg, *_whole(m, cfg), "beyond_limits_clip", None)


def _amplified(
    m: Motion, cfg: OODCfg, frames: np.ndarray, w: np.ndarray, kind: str, default
) -> Motion:
    base = m.joint_pos.mean(0) if default is None else default
    q = m.joint_pos + (cfg.limit_gain - 1.0) * w[:, None] * (m.joint_pos - base)
    q[frames] += np.sign(m.joint_pos[frames] - base) * 0.6 * w[frames, None]
    return _with(m, kind, frames, joint_pos=q)


OOD_KINDS: dict[str, Callable[[Motion, OODCfg, np.random.Generator], Motion]] = {
    "self_penetration": self_penetration,
    "joint_jumps": joint_jumps,
    "foot_skating": foot_skating,
    "ground_penetration": ground_penetration,
    "flipped_frames": flipped_frames,
    "too_fast": too_fast,
    "beyond_limits": beyond_limits,
    "beyond_limits_clip": beyond_limits_clip,
    "self_penetration_clip": self_penetration_clip,
    "too_fast_3x": too_fast_3x,
}
"""Every OOD family, in a fixed order (the split cycles through them)."""


def make_ood(m: Motion, kind: str, seed: int, cfg: OODCfg | None = None) -> Motion:
    """The `kind` perturbation of clip `m`, reproducible from `seed`."""
    if kind not in OOD_KINDS:
        raise KeyError(f"unknown OOD kind {kind!r}; known: {', '.join(OOD_KINDS)}")
    return OOD_KINDS[kind](m, cfg or OODCfg(), np.random.default_rng(seed))


RETIMED_KINDS = ("too_fast", "too_fast_3x")
"""Kinds that change the clip's timing: no frame of the source clip lines up with theirs."""


def plausible_reference(source: Motion, ood: Motion, joint_range_rad: np.ndarray) -> Motion:
    """What the OOD clip `ood` asked for before it was made implausible, frame-aligned with it.

    For every kind that keeps the source clip's timing this is the source clip itself (the
    glitches, the sway, the sunk floor, the crossed arms and the amplified joints undone); for
    the sped-up kinds (`RETIMED_KINDS`) it is the OOD clip, whose poses are the source's and
    only their speed is implausible. Either way the joints are clipped to the robot's limits.

    Args:
        source: The clip `ood` was made from.
        ood: The output of `make_ood` on `source`.
        joint_range_rad: Joint limits in control order (J, 2).
    """
    base = ood if ood.meta["ood_kind"] in RETIMED_KINDS else source
    if base.num_frames != ood.num_frames:
        raise ValueError(f"{ood.name}: {base.num_frames} frames, the OOD clip {ood.num_frames}")
    q = np.clip(base.joint_pos, joint_range_rad[:, 0], joint_range_rad[:, 1])
    return replace(
        ood,
        name=f"{ood.name}__plausible",
        root_pos_w=base.root_pos_w,
        root_quat_w=base.root_quat_w,
        joint_pos=q,
    )


def plausible_path(motion_path: Path) -> Path:
    """Where the plausible reference of the OOD clip at `motion_path` is written."""
    return motion_path.with_name(f"{motion_path.stem}.plausible.npz")


def require_plausible(motion_path: Path) -> Path:
    """The plausible reference beside the OOD clip at `motion_path`.

    Raises:
        BwmInputError: When it is not there (a split folder that predates them).
    """
    path = plausible_path(Path(motion_path))
    if not path.is_file():
        raise BwmInputError(
            path,
            "no plausible reference beside this OOD clip",
            "rerun `bwm eval build-splits` (it writes one beside every OOD clip)",
        )
    return path


def plausible_body_pos_w(motion_path: Path, rm: RobotModel) -> np.ndarray:
    """Tracked-body positions (F, K, 3) of the plausible reference beside an OOD clip."""
    path = require_plausible(motion_path)
    kin = forward_kinematics(rm, read_motion(path, rm.robot.joint_names))
    ids = [kin.body_names.index(b) for b in rm.robot.tracked_bodies]
    return kin.body_pos_w[:, ids]
