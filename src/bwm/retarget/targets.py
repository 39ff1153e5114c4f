"""Orientations of the pelvis, torso, feet and hands from keypoint positions alone.

Joint-position captures carry no bone rotations, so each oriented link gets a frame built
from three or more of its keypoints (its "triad"). The same functions run on the robot's own
keypoint points at its zero pose, which gives a fixed calibration rotation per link
(`calibration`): target = triad(human) @ calibration. A human in the robot's zero pose
therefore asks for exactly the robot's zero-pose link orientations, whatever the two
skeletons' proportions.

All functions are batched: keypoints (..., K, 3) in `ALL_KEYPOINTS` order, rotations
(..., 3, 3) with the frame's axes as columns.
"""

from __future__ import annotations

import numpy as np

from bwm.retarget.skeleton import ALL_KEYPOINTS

ORIENTED_LINKS: dict[str, str] = {
    "pelvis": "pelvis",
    "torso": "torso_link",
    "left_foot": "left_ankle_roll_link",
    "right_foot": "right_ankle_roll_link",
    "left_hand": "left_wrist_yaw_link",
    "right_hand": "right_wrist_yaw_link",
}
"""Oriented target -> the G1 body whose orientation it sets."""

_K = {name: i for i, name in enumerate(ALL_KEYPOINTS)}
_EPS = 1e-9
_UP = np.array([0.0, 0.0, 1.0])


_NEXT, _PREV = np.array([1, 2, 0]), np.array([2, 0, 1])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cross product a x b over the last axis (np.cross is ~10x slower on tiny arrays)."""
    return a.take(_NEXT, axis=-1) * b.take(_PREV, axis=-1) - a.take(_PREV, axis=-1) * b.take(
        _NEXT, axis=-1
    )


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.sqrt(np.sum(v * v, axis=-1, keepdims=True)), _EPS)


def frame_from_y_z(y_hint: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    """Rotation whose y axis is `y_hint` and whose z axis is `z_hint` made orthogonal to it.

    Args:
        y_hint: (..., 3), need not be unit.
        z_hint: (..., 3), not parallel to `y_hint`.

    Returns:
        (..., 3, 3) rotation matrices, columns x, y, z.
    """
    y = _unit(y_hint)
    z = _unit(z_hint - np.sum(z_hint * y, -1, keepdims=True) * y)
    return np.stack([_cross(y, z), y, z], axis=-1)


def frame_from_x_z(x_hint: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    """Rotation whose x axis is `x_hint` and whose z axis is `z_hint` made orthogonal to it."""
    x = _unit(x_hint)
    z = _unit(z_hint - np.sum(z_hint * x, -1, keepdims=True) * x)
    return np.stack([x, _cross(z, x), z], axis=-1)


def triads(kp: np.ndarray) -> dict[str, np.ndarray]:
    """Frames of the oriented targets from keypoints (..., K, 3); hands need the knuckles.

    - pelvis: y from right to left hip, z from the hips' midpoint to the pelvis joint (all
      three on the pelvis bone of a human and on the G1's pelvis link: no waist in between);
    - torso: y from right to left shoulder, z from spine to neck;
    - feet: x from ankle to toe, z as close to world up as that allows (no roll);
    - hands: x from wrist to the knuckles' middle, z from little finger to index knuckle.

    The pelvis and torso frames are `frame_from_y_z` of their two hints, the feet and hands
    `frame_from_x_z`; computed for all six at once by `link_frames`.
    """
    frames = link_frames(kp)
    return {name: frames[..., i, :, :] for i, name in enumerate(ORIENTED_LINKS)}


# The hints are differences of two points of the keypoints extended by four derived points:
# the hips' and each hand's knuckles' midpoints, and two points one unit apart along world z.
_HIPS_MID, _KNUCKLES_MID, _TOP, _BOTTOM = len(_K), len(_K) + 1, len(_K) + 3, len(_K) + 4
_MID_A = np.array([_K["left_hip"], _K["left_index"], _K["right_index"]])
_MID_B = np.array([_K["right_hip"], _K["left_pinky"], _K["right_pinky"]])
_VERTICAL = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
# (primary axis: from, to; z: from, to) per link, in ORIENTED_LINKS order.
_HINTS = np.array(
    [
        [_K["left_hip"], _K["right_hip"], _K["pelvis"], _HIPS_MID],
        [_K["left_shoulder"], _K["right_shoulder"], _K["neck"], _K["spine"]],
        [_K["left_toe"], _K["left_ankle"], _TOP, _BOTTOM],
        [_K["right_toe"], _K["right_ankle"], _TOP, _BOTTOM],
        [_KNUCKLES_MID, _K["left_wrist"], _K["left_index"], _K["left_pinky"]],
        [_KNUCKLES_MID + 1, _K["right_wrist"], _K["right_index"], _K["right_pinky"]],
    ]
).T


def link_frames(kp: np.ndarray) -> np.ndarray:
    """The frames of `triads` stacked in `ORIENTED_LINKS` order, (..., 6, 3, 3).

    Every frame is an orthonormalised pair of hints (primary axis first, then z); the pelvis
    and torso have y as the primary axis, feet and hands x (`frame_from_y_z`,
    `frame_from_x_z`, here for all six links in one pass).
    """
    mid = 0.5 * (kp.take(_MID_A, axis=-2) + kp.take(_MID_B, axis=-2))
    vertical = np.broadcast_to(_VERTICAL, (*kp.shape[:-2], 2, 3))
    ext = np.concatenate((kp, mid, vertical), axis=-2)
    hint = ext.take(_HINTS[0], axis=-2) - ext.take(_HINTS[1], axis=-2)
    z_hint = ext.take(_HINTS[2], axis=-2) - ext.take(_HINTS[3], axis=-2)
    a = _unit(hint)
    z = _unit(z_hint - np.sum(z_hint * a, -1, keepdims=True) * a)
    out = np.empty((*kp.shape[:-2], 6, 3, 3))
    # The third axis of each frame: x = y cross z (pelvis, torso), y = z cross x = -(x cross z).
    third = _cross(a, z)
    out[..., :2, :, 0] = third[..., :2, :]
    out[..., :2, :, 1] = a[..., :2, :]
    out[..., 2:, :, 0] = a[..., 2:, :]
    np.negative(third[..., 2:, :], out=out[..., 2:, :, 1])
    out[..., :, :, 2] = z
    return out


def flatten(rot: np.ndarray) -> np.ndarray:
    """Keep only the heading of `rot` (..., 3, 3): the yaw rotation of its x axis."""
    return frame_from_x_z(rot[..., :, 0] * np.array([1.0, 1.0, 0.0]) + [_EPS, 0.0, 0.0], _UP)


def calibration(robot_kp: np.ndarray, link_rot: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per-target rotation C with triad(robot keypoints) @ C == the link's rotation.

    Args:
        robot_kp: The robot's keypoint points at one pose, (K, 3).
        link_rot: Link rotations at that pose, target name -> (3, 3).
    """
    tri = triads(robot_kp)
    return {name: tri[name].T @ link_rot[name] for name in ORIENTED_LINKS}


def scale_keypoints(kp_w: np.ndarray, scale: float) -> np.ndarray:
    """Human keypoints scaled about the world origin (the floor stays at z = 0)."""
    return kp_w * scale
