"""Messages of the command stream: the reference `Frame`, and validation of the JSON text.

Validation never trusts the sender: every field is checked for type, length, finiteness and
range, and anything wrong is a `Rejected` with a short reason that the server counts.
"""

from __future__ import annotations

import json
import math
from typing import NamedTuple

import numpy as np

from bwm.motion.motion import UNIT_QUAT_TOLERANCE


class Frame(NamedTuple):
    """One reference frame: the pose the command source wants the robot in, 0.02 s apart."""

    root_pos_w: np.ndarray
    """Root (pelvis) position in the world, metres, (3,)."""
    root_quat_w: np.ndarray
    """Root orientation w, x, y, z, unit norm, (4,)."""
    joint_pos: np.ndarray
    """Joint angles in the robot's control order, radians, (J,)."""


class Rejected(ValueError):
    """A message that is not valid; `reason` is the counter key."""

    def __init__(self, reason: str) -> None:
        """Remember the reason."""
        super().__init__(reason)
        self.reason = reason


def _vector(msg: dict, key: str, n: int) -> np.ndarray:
    value = msg.get(key)
    if not isinstance(value, list) or len(value) != n:
        raise Rejected(f"bad_{key}")
    if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in value):
        raise Rejected(f"bad_{key}")
    arr = np.asarray(value, dtype=np.float64)
    if not np.isfinite(arr).all():
        raise Rejected("non_finite")
    return arr


def _r_safe(value: object) -> float:
    if value == "inf":
        return math.inf
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise Rejected("bad_r_safe")
    value = float(value)
    if math.isnan(value) or value < 0:
        raise Rejected("bad_r_safe")
    return value


def parse_message(text: str | bytes, num_joints: int) -> tuple[str, object]:
    """Validate one message; returns ("frame", (seq, Frame)), ("switch", None) or ("r_safe", r).

    Messages are JSON objects with a "type":
      {"type": "frame", "seq": int, "root_pos": [3], "root_quat": [4 wxyz], "joint_pos": [J]}
      {"type": "switch"}                 a behaviour switch: the filter passes the next step
      {"type": "r_safe", "value": 2.5}   new safety radius (>= 0, or "inf"), next step on
      {"type": "hello", ...}             a client's greeting (its token, `bwm.deploy.guard`)

    Returns ("hello", None) for a greeting, which the caller ignores.

    Raises:
        Rejected: With a short reason ("binary", "json", "not_object", "type", "seq",
            "bad_root_pos", "bad_root_quat", "bad_joint_pos", "non_finite", "quat_norm",
            "bad_r_safe").
    """
    if isinstance(text, bytes):
        raise Rejected("binary")
    try:
        msg = json.loads(text)
    except (ValueError, RecursionError):
        raise Rejected("json") from None
    if not isinstance(msg, dict):
        raise Rejected("not_object")
    kind = msg.get("type")
    if kind in ("switch", "hello"):
        return kind, None
    if kind == "r_safe":
        return "r_safe", _r_safe(msg.get("value"))
    if kind != "frame":
        raise Rejected("type")
    seq = msg.get("seq")
    if not isinstance(seq, int) or isinstance(seq, bool):
        raise Rejected("seq")
    pos, quat = _vector(msg, "root_pos", 3), _vector(msg, "root_quat", 4)
    joints = _vector(msg, "joint_pos", num_joints)
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > UNIT_QUAT_TOLERANCE:
        raise Rejected("quat_norm")
    return "frame", (seq, Frame(pos, quat / norm, joints))
