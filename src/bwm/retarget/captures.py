"""Human box-climb captures as holosoma-retargeting ships them: joints, and the boxes climbed.

A capture is a folder `mocap_climb_seq_N/` holding one `*_joint_positions*.npy` (T, 53, 3): the
53 joints of `MOCAP_53` (Mixamo-style names, metres, z up) at 120 Hz, and `box_models/*.obj`,
one closed box mesh per box, in the capture's own (unscaled) world frame. The files carry no
height; the package scales this format by a 1.78 m performer, and so does bwm unless told
otherwise. The retargeter scales the human about the world origin by robot height / human
height (`bwm.retarget.targets.scale_keypoints`), so the boxes are scaled the same way
(`scaled_terrain`) to stand where the G1's hands and feet land.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bwm.errors import BwmInputError
from bwm.retarget.readers import HumanMotion
from bwm.retarget.skeleton import Skeleton, skeleton_from_names
from bwm.terrain import Box, Terrain
from bwm.terrain.mesh import read_obj

_HAND = ("Thumb", "Index", "Middle", "Ring", "Pinky")
MOCAP_53_JOINTS: tuple[str, ...] = (
    *("Hips", "Spine", "Spine1", "Neck", "Head"),
    *("LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand"),
    *(f"LeftHand{f}{i}" for f in _HAND for i in (1, 2, 3)),
    *("RightShoulder", "RightArm", "RightForeArm", "RightHand"),
    *(f"RightHand{f}{i}" for f in _HAND for i in (1, 2, 3)),
    *("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase"),
    *("RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "LeftFootMod", "RightFootMod"),
)
"""The joints of the climb captures in their array order (holosoma-retargeting's layout)."""
_NAMED = skeleton_from_names("mocap53", MOCAP_53_JOINTS)
# The layout's Hips joint sits at the midpoint of its two UpLeg joints, so the pelvis frame
# (up = from the hips' midpoint to the pelvis keypoint, as on SMPL where the pelvis joint lies
# above the hips) would be undefined and the IK flips between the waist limits from frame to
# frame. Its lowest spine joint, a few centimetres above the hips, plays SMPL's pelvis joint.
MOCAP_53 = Skeleton(
    name="mocap53",
    joint_names=MOCAP_53_JOINTS,
    keypoint_joints={**_NAMED.keypoint_joints, "pelvis": "Spine", "spine": "Spine1"},
)
CLIMB_FPS = 120.0
"""Frame rate of the climb captures."""
CLIMB_HEIGHT_M = 1.78
"""Performer height holosoma-retargeting assumes for this format (the files store none)."""


def is_climb_capture(path: Path) -> bool:
    """True for a folder holding a joint-position `.npy` (a climb capture)."""
    return path.is_dir() and any(path.glob("*_joint_positions*.npy"))


def read_climb_capture(folder: Path) -> HumanMotion:
    """The capture's keypoints at 120 Hz, with the format's performer height."""
    found = sorted(folder.glob("*_joint_positions*.npy"))
    if len(found) != 1:
        raise BwmInputError(
            folder,
            f"{len(found)} joint-position .npy files",
            "pass a capture folder with exactly one `*_joint_positions*.npy`",
        )
    try:
        joints = np.load(found[0], allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise BwmInputError(found[0], f"not a readable .npy ({exc})", "re-extract it") from None
    want = (len(MOCAP_53_JOINTS), 3)
    if joints.ndim != 3 or joints.shape[1:] != want or joints.shape[0] < 2:
        raise BwmInputError(
            found[0], f"joint positions have shape {joints.shape}", f"store (T, {want[0]}, 3)"
        )
    if not np.isfinite(joints).all():
        raise BwmInputError(found[0], "joint positions hold NaN or inf", "re-export the capture")
    kp = MOCAP_53.keypoints(joints.astype(np.float64))
    # The height is the format's assumption, not a measurement: an explicit one overrides it.
    return HumanMotion(folder.name, kp, CLIMB_FPS, None, MOCAP_53.name)


def box_from_vertices(vertices: np.ndarray, path: Path | str = "box") -> Box:
    """The upright box whose corners are `vertices` (8, 3): a footprint rectangle, extruded in z.

    Raises:
        BwmInputError: When the vertices are not the corners of an upright box (within 1 mm).
    """
    v = np.asarray(vertices, dtype=np.float64)
    z_lo, z_hi = v[:, 2].min(), v[:, 2].max()
    bottom = v[np.abs(v[:, 2] - z_lo) < 1e-6][:, :2]
    if v.shape != (8, 3) or len(bottom) != 4 or z_hi - z_lo < 1e-3:
        raise BwmInputError(path, "is not an upright box (8 corners)", "give one box per mesh")
    centre_xy = bottom.mean(0)
    edges = bottom[1:] - bottom[0]
    lengths = np.linalg.norm(edges, axis=1)
    side_a, side_b = edges[np.argsort(lengths)[:2]]  # the diagonal is the longest
    yaw = np.arctan2(side_a[1], side_a[0])
    half = np.array([np.linalg.norm(side_a), np.linalg.norm(side_b), z_hi - z_lo]) / 2
    box = Box(
        center=np.array([*centre_xy, (z_lo + z_hi) / 2]),
        quat=np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]),
        half_extents=half,
    )
    corners = _corners(box)
    err = np.abs(corners[:, None] - v[None]).sum(-1).min(1).max()
    if err > 1e-3:
        raise BwmInputError(path, f"is not a rectangular box (corner error {err:.4f} m)", "fix it")
    return box


def _corners(box: Box) -> np.ndarray:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return box.center + (signs * box.half_extents) @ box.rotation.T


def capture_boxes(folder: Path) -> Terrain:
    """The boxes of a capture folder (`box_models/*.obj`), unscaled."""
    meshes = sorted((folder / "box_models").glob("*.obj"))
    if not meshes:
        raise BwmInputError(folder, "no box_models/*.obj", "pass the capture folder as shipped")
    boxes = tuple(box_from_vertices(read_obj(m).vertices, m) for m in meshes)
    return Terrain(boxes=boxes, source=f"{folder.name} (the boxes climbed, from the capture)")


def scaled_terrain(terrain: Terrain, scale: float) -> Terrain:
    """Every box scaled about the world origin by `scale` (as the retargeter scales the human)."""
    boxes = tuple(
        Box(center=b.center * scale, quat=b.quat, half_extents=b.half_extents * scale)
        for b in terrain.boxes
    )
    return Terrain(boxes, terrain.contact_links, terrain.source, {**terrain.params, "scale": scale})
