"""The Unitree G1 (29 DoF) on the MJCF that mjlab 1.6.0 ships.

Motor constants come from Unitree's motor specs as mjlab collects them
(mjlab/asset_zoo/robots/unitree_g1/g1_constants.py, release 1.6.0): rotor inertias and
two-stage planetary gear ratios give the reflected inertia (armature); PD gains follow from a
10 Hz natural frequency and a damping ratio of 2 (the BeyondMimic / mjlab recipe); the action
scale is 0.25 x effort limit / stiffness. tests/robots/test_g1.py checks every value against
mjlab's own constants.
"""

from __future__ import annotations

import importlib.util
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bwm.errors import BwmInputError
from bwm.robots.base import Robot

# Unitree SDK order of the 29 actuated joints (also the MJCF's depth-first order).
G1_JOINT_NAMES: tuple[str, ...] = (
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
)


@dataclass(frozen=True)
class _Motor:
    """One Unitree motor: rotor inertias and gear ratios of its two-stage planetary gearbox."""

    rotor_inertia_kgm2: tuple[float, float, float]
    gear_ratio: tuple[float, float, float]
    effort_limit_nm: float
    velocity_limit_rad_s: float

    @property
    def armature_kgm2(self) -> float:
        """Inertia of the three gear stages reflected to the output shaft."""
        (i1, i2, i3), (_, g2, g3) = self.rotor_inertia_kgm2, self.gear_ratio
        return i1 * (g2 * g3) ** 2 + i2 * g3**2 + i3


# Unitree motor specs, as collected in mjlab 1.6.0 g1_constants.py.
_M5020 = _Motor((0.139e-4, 0.017e-4, 0.169e-4), (1.0, 1 + 46 / 18, 1 + 56 / 16), 25.0, 37.0)
_M7520_14 = _Motor((0.489e-4, 0.098e-4, 0.533e-4), (1.0, 4.5, 1 + 48 / 22), 88.0, 32.0)
_M7520_22 = _Motor((0.489e-4, 0.109e-4, 0.738e-4), (1.0, 4.5, 5.0), 139.0, 20.0)
_M4010 = _Motor((0.068e-4, 0.0, 0.0), (1.0, 5.0, 5.0), 5.0, 22.0)

# (joint-name pattern, motor, number of motors driving the joint). Waist pitch/roll and the
# ankles are parallel linkages driven by two 5020 motors; like mjlab we assume a nominal 1:1
# linkage ratio, so armature, gains and effort double.
_JOINT_MOTORS: tuple[tuple[str, _Motor, int], ...] = (
    (r".*_(elbow|shoulder_pitch|shoulder_roll|shoulder_yaw|wrist_roll)_joint", _M5020, 1),
    (r".*_hip_(pitch|yaw)_joint|waist_yaw_joint", _M7520_14, 1),
    (r".*_(hip_roll|knee)_joint", _M7520_22, 1),
    (r".*_wrist_(pitch|yaw)_joint", _M4010, 1),
    (r"waist_(pitch|roll)_joint|.*_ankle_(pitch|roll)_joint", _M5020, 2),
)

NATURAL_FREQUENCY_RAD_S = 10.0 * 2.0 * math.pi  # 10 Hz, mjlab / BeyondMimic
DAMPING_RATIO = 2.0  # mjlab / BeyondMimic
ACTION_SCALE_EFFORT_FRACTION = 0.25  # action scale = 0.25 x effort / stiffness (mjlab)

# mjlab's KNEES_BENT_KEYFRAME, the default pose of its tracking task.
_DEFAULT_POSE_RAD: dict[str, float] = {
    r".*_hip_pitch_joint": -0.312,
    r".*_knee_joint": 0.669,
    r".*_ankle_pitch_joint": -0.363,
    r".*_elbow_joint": 0.6,
    r"left_shoulder_roll_joint": 0.2,
    r"right_shoulder_roll_joint": -0.2,
    r".*_shoulder_pitch_joint": 0.2,
}
_DEFAULT_ROOT_HEIGHT_M = 0.76


def _match(joint: str, pattern: str) -> bool:
    return re.fullmatch(pattern, joint) is not None


def _motor_for(joint: str) -> tuple[_Motor, int]:
    hits = [(m, n) for pattern, m, n in _JOINT_MOTORS if _match(joint, pattern)]
    if len(hits) != 1:
        raise RuntimeError(f"joint {joint!r} matches {len(hits)} motor groups, expected 1")
    return hits[0]


def g1_mjcf_path() -> Path:
    """Path of mjlab's G1 MJCF, found without importing mjlab (which imports Warp)."""
    spec = importlib.util.find_spec("mjlab")
    if spec is None or not spec.submodule_search_locations:
        raise BwmInputError(
            "mjlab",
            "the G1 model ships with mjlab, which is not installed",
            "pip install mjlab==1.6.0",
        )
    path = Path(spec.submodule_search_locations[0]) / "asset_zoo/robots/unitree_g1/xmls/g1.xml"
    if not path.is_file():
        raise BwmInputError(path, "the G1 MJCF is missing", "reinstall mjlab==1.6.0")
    return path


def _per_joint(fn) -> np.ndarray:
    return np.array([fn(*_motor_for(j)) for j in G1_JOINT_NAMES], dtype=np.float64)


def _default_pose() -> np.ndarray:
    pose = np.zeros(len(G1_JOINT_NAMES))
    for i, joint in enumerate(G1_JOINT_NAMES):
        for pattern, value in _DEFAULT_POSE_RAD.items():
            if _match(joint, pattern):
                pose[i] = value
                break
    return pose


def make_g1() -> Robot:
    """A fresh G1 record."""
    armature = _per_joint(lambda m, n: n * m.armature_kgm2)
    stiffness = armature * NATURAL_FREQUENCY_RAD_S**2
    damping = 2.0 * DAMPING_RATIO * armature * NATURAL_FREQUENCY_RAD_S
    effort = _per_joint(lambda m, n: n * m.effort_limit_nm)
    sides = ("left", "right")
    return Robot(
        name="g1",
        mjcf_path=g1_mjcf_path(),
        joint_names=G1_JOINT_NAMES,
        default_joint_pos_rad=_default_pose(),
        stiffness_nm_per_rad=stiffness,
        damping_nms_per_rad=damping,
        effort_limit_nm=effort,
        velocity_limit_rad_s=_per_joint(lambda m, n: m.velocity_limit_rad_s),
        armature_kgm2=armature,
        action_scale=ACTION_SCALE_EFFORT_FRACTION * effort / stiffness,
        default_root_height_m=_DEFAULT_ROOT_HEIGHT_M,
        root_body="pelvis",
        # The 14 links SONIC and BeyondMimic track, in BeyondMimic's order.
        tracked_bodies=(
            "pelvis",
            "left_hip_roll_link",
            "left_knee_link",
            "left_ankle_roll_link",
            "right_hip_roll_link",
            "right_knee_link",
            "right_ankle_roll_link",
            "torso_link",
            "left_shoulder_roll_link",
            "left_elbow_link",
            "left_wrist_yaw_link",
            "right_shoulder_roll_link",
            "right_elbow_link",
            "right_wrist_yaw_link",
        ),
        end_effector_bodies=tuple(
            f"{s}_{link}" for link in ("ankle_roll_link", "wrist_yaw_link") for s in sides
        ),
        contact_links_default=("left_ankle_roll_link", "right_ankle_roll_link"),
        contact_links_optional=(
            "left_wrist_yaw_link",
            "right_wrist_yaw_link",
            "left_knee_link",
            "right_knee_link",
            "left_elbow_link",
            "right_elbow_link",
            "pelvis",
            "torso_link",
            # A seated G1 rests on its hip-roll capsules, 4-5 cm below the pelvis sphere.
            "left_hip_roll_link",
            "right_hip_roll_link",
        ),
        root_imu_site="imu_in_pelvis",
        torso_imu_site="imu_in_torso",
        torso_body="torso_link",
        wrist_bodies=("left_wrist_yaw_link", "right_wrist_yaw_link"),
        foot_bodies=("left_ankle_roll_link", "right_ankle_roll_link"),
        # The head collision sphere's centre in the torso frame (g1.xml head_collision).
        head_offset_in_torso_m=(0.0, 0.0, 0.43),
    )
