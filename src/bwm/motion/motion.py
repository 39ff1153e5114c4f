"""The `Motion` record: one clip of root pose and joint angles at a fixed frame rate.

Only what a retargeter really produces is stored: root position, root orientation and joint
positions in the robot's control order. Body poses and all velocities are derived from these by
forward kinematics on the robot's own model (`bwm.motion.kinematics`), never read from a file.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bwm.errors import BwmInputError

UNIT_QUAT_TOLERANCE = 1e-3
"""Largest accepted deviation of a root quaternion's norm from 1 (larger is a bad file)."""
FPS_RANGE_HZ = (1.0, 10_000.0)
"""Frame rates a clip may have (outside: a corrupt or mislabelled `fps`)."""
MAX_ABS_JOINT_RAD = 100.0
"""Largest joint angle magnitude accepted: no joint turns 16 times around (a corrupt value)."""
MAX_ABS_POSITION_M = 1e4
"""Largest root coordinate accepted, 10 km from the origin (beyond: a corrupt value)."""
MAX_DURATION_S = 4 * 3600.0
"""Longest clip accepted; a longer one is a corrupt `fps` or frame count (and resampling it
would exhaust memory)."""


@dataclass(frozen=True, kw_only=True)
class Motion:
    """One clip. Arrays are float64 and read-only; shapes are checked on construction."""

    name: str
    """Clip name (the file stem unless the reader knows better)."""
    fps: float
    """Frame rate in Hz."""
    root_pos_w: np.ndarray
    """Root (pelvis) position in the world frame, metres, shape (T, 3)."""
    root_quat_w: np.ndarray
    """Root orientation w, x, y, z in the world frame, unit norm, shape (T, 4)."""
    joint_pos: np.ndarray
    """Joint angles in control order, radians, shape (T, num_joints)."""
    joint_names: tuple[str, ...]
    """Names of the joint columns."""
    source: str = ""
    """Where the clip came from (file path or generator)."""
    meta: dict = field(default_factory=dict)
    """Free-form extras a reader keeps (format name, object trajectories, ...)."""

    def __post_init__(self) -> None:
        validate_arrays(self.source or self.name, self)
        for name in ("root_pos_w", "root_quat_w", "joint_pos"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            if name == "root_quat_w":
                arr /= np.linalg.norm(arr, axis=-1, keepdims=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.root_pos_w.shape[0])

    @property
    def duration_s(self) -> float:
        """Length in seconds, (T - 1) / fps."""
        return (self.num_frames - 1) / self.fps

    def slice(self, start: int, stop: int) -> Motion:
        """Frames [start, stop) as a new clip."""
        return Motion(
            name=self.name,
            fps=self.fps,
            root_pos_w=self.root_pos_w[start:stop],
            root_quat_w=self.root_quat_w[start:stop],
            joint_pos=self.joint_pos[start:stop],
            joint_names=self.joint_names,
            source=self.source,
            meta=dict(self.meta),
        )


def validate_arrays(source: str, m: Motion) -> None:
    """Raise one `BwmInputError` naming `source` if the arrays cannot form a clip."""
    lo, hi = FPS_RANGE_HZ
    if not lo <= m.fps <= hi:  # also False for NaN
        raise BwmInputError(
            source, f"fps is {m.fps}", f"store the frame rate as `fps`, {lo:g} to {hi:g} Hz"
        )
    t = np.shape(m.root_pos_w)[0] if np.ndim(m.root_pos_w) else 0
    if (t - 1) / m.fps > MAX_DURATION_S:
        raise BwmInputError(
            source,
            f"{t} frames at {m.fps:g} Hz last {(t - 1) / m.fps:.0f} s",
            f"split the clip into parts under {MAX_DURATION_S:.0f} s or fix its `fps`",
        )
    expected = {"root_pos_w": (t, 3), "root_quat_w": (t, 4), "joint_pos": (t, len(m.joint_names))}
    for name, shape in expected.items():
        got = np.shape(getattr(m, name))
        if got != shape:
            raise BwmInputError(
                source,
                f"{name} has shape {got}, expected {shape}",
                "write one row per frame with the documented columns",
            )
    if t < 2:
        raise BwmInputError(source, f"the clip has {t} frame(s)", "a clip needs at least 2 frames")
    for name in expected:
        bad = ~np.isfinite(np.asarray(getattr(m, name), dtype=np.float64))
        if bad.any():
            frame = int(np.argwhere(bad)[0][0])
            raise BwmInputError(
                source,
                f"{name} holds NaN or inf (first at frame {frame})",
                "repair or drop those frames before importing",
            )
    for name, bound, unit in (
        ("joint_pos", MAX_ABS_JOINT_RAD, "rad"),
        ("root_pos_w", MAX_ABS_POSITION_M, "m"),
    ):
        big = np.abs(np.asarray(getattr(m, name), dtype=np.float64)) > bound
        if big.any():
            frame = int(np.argwhere(big)[0][0])
            raise BwmInputError(
                source,
                f"{name} exceeds {bound:g} {unit} (first at frame {frame})",
                "check the units and repair or drop those frames",
            )
    with np.errstate(over="ignore"):  # a norm of 1e308s is inf: refused just below
        norms = np.linalg.norm(np.asarray(m.root_quat_w, dtype=np.float64), axis=-1)
    worst = int(np.argmax(np.abs(norms - 1.0)))
    if abs(norms[worst] - 1.0) > UNIT_QUAT_TOLERANCE:
        raise BwmInputError(
            source,
            f"root quaternion at frame {worst} has norm {norms[worst]:.4f}",
            "store unit quaternions (check the w,x,y,z vs x,y,z,w order)",
        )
