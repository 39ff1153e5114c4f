"""Human skeletons: which joint of a capture is which keypoint of the retargeter.

The retargeter works on a fixed set of named keypoints (`KEYPOINTS`): joint centres that every
body-tracking format provides. A `Skeleton` names a format's joints in its own order and says
which of them is each keypoint; readers and the live source turn a capture into a
(T, num_keypoints, 3) array in `KEYPOINTS` order with `Skeleton.keypoint_index`.

Two skeletons are built in:
- `SMPLH_52`: the 52 SMPL-H joints in the depth-first order OMOMO / InterMimic captures use
  (body, then 15 joints per hand), z up.
- `SMPL_24`: the 24 joints of SMPL (and the first 22 body joints of SMPL-X, which share the
  names), in SMPL's own order, the layout `global_joint_positions` files use.
A BVH file or a live client may declare its own joint names; `skeleton_from_names` matches
them against the keypoints by the common aliases.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bwm.errors import BwmInputError

KEYPOINTS: tuple[str, ...] = (
    "pelvis",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_toe",
    "right_toe",
    "spine",
    "neck",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
)
"""Keypoints the retargeter reads, in the order of its arrays."""

HAND_KEYPOINTS: tuple[str, ...] = (
    "left_index",
    "left_pinky",
    "right_index",
    "right_pinky",
)
"""Optional finger bases (first knuckles); with them the hands get an orientation task."""

ALL_KEYPOINTS = KEYPOINTS + HAND_KEYPOINTS


@dataclass(frozen=True)
class Skeleton:
    """A capture format's joints and which of them are the retargeter's keypoints."""

    name: str
    """Format name written into manifests."""
    joint_names: tuple[str, ...]
    """The format's joints in its array order."""
    keypoint_joints: dict[str, str]
    """Keypoint name -> the format's joint; every name in KEYPOINTS must be present."""

    def __post_init__(self) -> None:
        missing = [k for k in KEYPOINTS if k not in self.keypoint_joints]
        if missing:
            raise ValueError(f"skeleton {self.name!r} lacks keypoints {missing}")
        unknown = [j for j in self.keypoint_joints.values() if j not in self.joint_names]
        if unknown:
            raise ValueError(f"skeleton {self.name!r}: {unknown} are not among its joints")

    @property
    def has_hands(self) -> bool:
        """Whether finger bases are known (hand orientation can be derived)."""
        return all(k in self.keypoint_joints for k in HAND_KEYPOINTS)

    @property
    def keypoint_index(self) -> np.ndarray:
        """Column of each keypoint in ALL_KEYPOINTS order; -1 where the format lacks it."""
        cols = [
            self.joint_names.index(self.keypoint_joints[k]) if k in self.keypoint_joints else -1
            for k in ALL_KEYPOINTS
        ]
        return np.array(cols, dtype=np.int64)

    def keypoints(self, joints_w: np.ndarray) -> np.ndarray:
        """Keypoints from the format's joints, (..., J, 3) -> (..., len(ALL_KEYPOINTS), 3).

        Keypoints the format lacks are NaN (the retargeter then drops their tasks).
        """
        idx = self.keypoint_index
        out = joints_w[..., np.maximum(idx, 0), :].astype(np.float64)
        out[..., idx < 0, :] = np.nan
        return out


_SMPLH_BODY = (
    "Pelvis", "L_Hip", "L_Knee", "L_Ankle", "L_Toe", "R_Hip", "R_Knee", "R_Ankle", "R_Toe",
    "Torso", "Spine", "Chest", "Neck", "Head", "L_Thorax", "L_Shoulder", "L_Elbow", "L_Wrist",
)  # fmt: skip
_FINGERS = ("Index", "Middle", "Pinky", "Ring", "Thumb")


def _hand(side: str) -> tuple[str, ...]:
    return tuple(f"{side}_{f}{i}" for f in _FINGERS for i in (1, 2, 3))


SMPLH_52 = Skeleton(
    name="smplh52",
    joint_names=_SMPLH_BODY + _hand("L") + ("R_Thorax", "R_Shoulder", "R_Elbow", "R_Wrist")
    + _hand("R"),
    keypoint_joints={
        "pelvis": "Pelvis", "left_hip": "L_Hip", "right_hip": "R_Hip", "left_knee": "L_Knee",
        "right_knee": "R_Knee", "left_ankle": "L_Ankle", "right_ankle": "R_Ankle",
        "left_toe": "L_Toe", "right_toe": "R_Toe", "spine": "Spine", "neck": "Neck",
        "left_shoulder": "L_Shoulder", "right_shoulder": "R_Shoulder", "left_elbow": "L_Elbow",
        "right_elbow": "R_Elbow", "left_wrist": "L_Wrist", "right_wrist": "R_Wrist",
        "left_index": "L_Index1", "left_pinky": "L_Pinky1", "right_index": "R_Index1",
        "right_pinky": "R_Pinky1",
    },
)  # fmt: skip

SMPL_24 = Skeleton(
    name="smpl24",
    joint_names=(
        "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
        "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
        "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
        "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
    ),
    keypoint_joints={
        "pelvis": "pelvis", "left_hip": "left_hip", "right_hip": "right_hip",
        "left_knee": "left_knee", "right_knee": "right_knee", "left_ankle": "left_ankle",
        "right_ankle": "right_ankle", "left_toe": "left_foot", "right_toe": "right_foot",
        "spine": "spine2", "neck": "neck", "left_shoulder": "left_shoulder",
        "right_shoulder": "right_shoulder", "left_elbow": "left_elbow",
        "right_elbow": "right_elbow", "left_wrist": "left_wrist", "right_wrist": "right_wrist",
    },
)  # fmt: skip

SKELETONS: dict[str, Skeleton] = {s.name: s for s in (SMPLH_52, SMPL_24)}

_ALIASES: dict[str, tuple[str, ...]] = {
    "pelvis": ("pelvis", "hips", "hip", "root"),
    "left_hip": ("left_hip", "l_hip", "leftupleg", "lefthip", "leftthigh"),
    "right_hip": ("right_hip", "r_hip", "rightupleg", "righthip", "rightthigh"),
    "left_knee": ("left_knee", "l_knee", "leftleg", "leftknee", "leftshin"),
    "right_knee": ("right_knee", "r_knee", "rightleg", "rightknee", "rightshin"),
    "left_ankle": ("left_ankle", "l_ankle", "leftfoot", "leftankle"),
    "right_ankle": ("right_ankle", "r_ankle", "rightfoot", "rightankle"),
    "left_toe": ("left_toe", "l_toe", "lefttoebase", "lefttoe", "left_foot"),
    "right_toe": ("right_toe", "r_toe", "righttoebase", "righttoe", "right_foot"),
    "spine": ("spine", "spine1", "spine2", "chest"),
    "neck": ("neck", "neck1"),
    "left_shoulder": ("left_shoulder", "l_shoulder", "leftarm", "leftshoulder"),
    "right_shoulder": ("right_shoulder", "r_shoulder", "rightarm", "rightshoulder"),
    "left_elbow": ("left_elbow", "l_elbow", "leftforearm", "leftelbow"),
    "right_elbow": ("right_elbow", "r_elbow", "rightforearm", "rightelbow"),
    "left_wrist": ("left_wrist", "l_wrist", "lefthand", "leftwrist"),
    "right_wrist": ("right_wrist", "r_wrist", "righthand", "rightwrist"),
    "left_index": ("left_index", "left_index1", "l_index1", "lefthandindex1"),
    "left_pinky": ("left_pinky", "left_pinky1", "l_pinky1", "lefthandpinky1"),
    "right_index": ("right_index", "right_index1", "r_index1", "righthandindex1"),
    "right_pinky": ("right_pinky", "right_pinky1", "r_pinky1", "righthandpinky1"),
}
"""Common names of each keypoint (lower case; SMPL, SMPL-H, Mixamo / LAFAN BVH)."""


def skeleton_from_names(source: str, joint_names: tuple[str, ...]) -> Skeleton:
    """A skeleton for joints named by the client or the file; raises if a keypoint is missing.

    A keypoint takes the first alias (in `_ALIASES` order) that a joint is called,
    case-insensitively; "spine" prefers the higher spine joints listed later when several match.
    """
    lower = {n.lower(): n for n in joint_names}
    found: dict[str, str] = {}
    for key, aliases in _ALIASES.items():
        hits = [lower[a] for a in aliases if a in lower]
        if hits:
            found[key] = hits[-1] if key == "spine" else hits[0]
    missing = [k for k in KEYPOINTS if k not in found]
    if missing:
        raise BwmInputError(
            source,
            f"joints for keypoints {missing} not found among {len(joint_names)} joint names",
            f"name the joints like SMPL ({', '.join(KEYPOINTS[:4])}, ...) or declare a skeleton "
            f"({', '.join(SKELETONS)})",
        )
    return Skeleton(name="named", joint_names=tuple(joint_names), keypoint_joints=found)


BONES: tuple[tuple[str, str], ...] = (
    ("pelvis", "left_hip"), ("pelvis", "right_hip"), ("left_hip", "left_knee"),
    ("right_hip", "right_knee"), ("left_knee", "left_ankle"), ("right_knee", "right_ankle"),
    ("left_ankle", "left_toe"), ("right_ankle", "right_toe"), ("pelvis", "spine"),
    ("spine", "neck"), ("neck", "left_shoulder"), ("neck", "right_shoulder"),
    ("left_shoulder", "left_elbow"), ("right_shoulder", "right_elbow"),
    ("left_elbow", "left_wrist"), ("right_elbow", "right_wrist"),
)  # fmt: skip
"""Keypoint pairs drawn as a stick figure (the viewer)."""


def bone_segments(kp: np.ndarray) -> np.ndarray:
    """Stick-figure segments of keypoints (K, 3) in ALL_KEYPOINTS order, (len(BONES), 2, 3).

    A bone with an absent end collapses onto the pelvis (drawn as nothing).
    """
    idx = np.array([[ALL_KEYPOINTS.index(a), ALL_KEYPOINTS.index(b)] for a, b in BONES])
    seg = kp[idx]
    bad = ~np.isfinite(seg).all(axis=(1, 2))
    seg[bad] = kp[ALL_KEYPOINTS.index("pelvis")]
    return seg
