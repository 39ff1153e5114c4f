"""Settings of the human-to-robot retargeter, with the weights of every IK task documented.

Costs are the weights of mink's least-squares tasks: a task's residual (metres for positions,
radians for orientations) is multiplied by its cost before squaring, so a position cost of 10
and an orientation cost of 2 make 1 cm of position error weigh as much as 0.05 rad (2.9 deg) of
orientation error. Pelvis and feet weigh most (they carry balance and contact), hands next
(they carry the task), elbows and knees least (they only resolve the arms' and legs' swivel).

The robot side of each keypoint (`KEYPOINT_POINTS`) follows holosoma-retargeting's G1
correspondence (the joint centres at the same link origins), so retargets from the two tools
are comparable link by link.
"""

from __future__ import annotations

from dataclasses import dataclass

KEYPOINT_POINTS: dict[str, tuple[str, tuple[float, float, float]]] = {
    "pelvis": ("pelvis", (0.0, 0.0, 0.0)),
    "left_hip": ("left_hip_pitch_link", (0.0, 0.0, 0.0)),
    "right_hip": ("right_hip_pitch_link", (0.0, 0.0, 0.0)),
    "left_knee": ("left_knee_link", (0.0, 0.0, 0.0)),
    "right_knee": ("right_knee_link", (0.0, 0.0, 0.0)),
    # The ankle centre sits 28 cm down the shank, above the ankle joints (as in holosoma).
    "left_ankle": ("left_knee_link", (0.0, 0.0, -0.28)),
    "right_ankle": ("right_knee_link", (0.0, 0.0, -0.28)),
    "left_toe": ("left_ankle_roll_link", (0.14, 0.0, -0.03)),
    "right_toe": ("right_ankle_roll_link", (0.14, 0.0, -0.03)),
    # The G1 has no spine joints between waist and neck: points on the torso stand in.
    "spine": ("torso_link", (0.0, 0.0, 0.10)),
    "neck": ("torso_link", (0.0, 0.0, 0.30)),
    "left_shoulder": ("left_shoulder_roll_link", (0.0, 0.0, 0.0)),
    "right_shoulder": ("right_shoulder_roll_link", (0.0, 0.0, 0.0)),
    "left_elbow": ("left_elbow_link", (0.0, 0.0, 0.0)),
    "right_elbow": ("right_elbow_link", (0.0, 0.0, 0.0)),
    "left_wrist": ("left_wrist_yaw_link", (0.0415, 0.003, 0.0)),
    "right_wrist": ("right_wrist_yaw_link", (0.0415, -0.003, 0.0)),
    # Knuckles of a thumb-up hand (the G1's palms face inwards at zero wrist angles).
    "left_index": ("left_wrist_yaw_link", (0.10, 0.0, 0.03)),
    "left_pinky": ("left_wrist_yaw_link", (0.10, 0.0, -0.03)),
    "right_index": ("right_wrist_yaw_link", (0.10, 0.0, 0.03)),
    "right_pinky": ("right_wrist_yaw_link", (0.10, 0.0, -0.03)),
}
"""Keypoint -> (G1 body, point in that body's frame, metres) the keypoint is matched to."""

FOOT_SOLE_POINTS: tuple[tuple[float, float, float], ...] = (
    (-0.054, 0.0, -0.035),
    (0.132, 0.0, -0.035),
    (-0.044, 0.018, -0.035),
    (-0.044, -0.018, -0.035),
    (0.123, 0.018, -0.035),
    (0.123, -0.018, -0.035),
    (0.1, 0.026, -0.035),
    (0.1, -0.026, -0.035),
    (0.05, 0.026, -0.035),
    (0.05, -0.026, -0.035),
)
"""Sole points in each ankle-roll frame (the ends of the G1's seven foot capsules, 1 cm radius,
at z = -0.025): the floor limit keeps them above z = 0."""

_ARM = ("shoulder_yaw", "elbow_yaw", "wrist", "hand")
_LEG = ("hip", "thigh", "shin", "linkage_brace")
_FOOT = tuple(f"foot{i}" for i in range(1, 8))


def _geoms(side: str, parts: tuple[str, ...]) -> list[str]:
    return [f"{side}_{p}_collision" for p in parts]


SELF_COLLISION_PAIRS: tuple[tuple[list[str], list[str]], ...] = (
    (
        _geoms("left", _ARM) + _geoms("right", _ARM),
        _geoms("left", _LEG) + _geoms("right", _LEG) + ["pelvis_collision", "torso_collision"],
    ),
    (_geoms("left", _LEG[2:] + _FOOT), _geoms("right", _LEG[2:] + _FOOT)),
    (_geoms("left", _ARM[1:]), _geoms("right", _ARM[1:])),
)
"""Groups of G1 collision geoms the IK keeps apart: arms from legs and body, leg from leg, hand
from hand (the pairs that meet when a person squats to pick something up or crosses legs)."""


@dataclass(frozen=True, kw_only=True)
class TaskWeights:
    """Costs of the IK tasks (see the module docstring for the units)."""

    pelvis_position: float = 10.0
    """Pelvis position (the root: sets where the robot is)."""
    pelvis_orientation: float = 1.0
    """Pelvis orientation from the hips and the pelvis joint."""
    torso_orientation: float = 2.0
    """Torso orientation from the shoulders, spine and neck."""
    foot_position: float = 10.0
    """Ankle centre position; doubled while the foot is locked in contact."""
    foot_orientation: float = 0.0
    """Foot orientation from ankle and toe in the air. Off by default: the two points give no
    roll, and pulling the foot to zero roll twists the whole leg (hip yaw to its limit) when
    the ankle's +-15 deg of roll cannot follow; the toe position already sets pitch and yaw."""
    foot_orientation_contact: float = 3.0
    """Foot orientation while locked in contact (flat, with the heading it landed with)."""
    toe_position: float = 1.0
    """Toe position (mostly sets the foot's yaw)."""
    hand_position: float = 6.0
    """Wrist position."""
    hand_orientation: float = 0.5
    """Hand orientation from wrist and knuckles (only when the skeleton has fingers)."""
    elbow_knee_position: float = 2.0
    """Elbow and knee positions (the limbs' swivel)."""
    hip_shoulder_position: float = 2.0
    """Hip and shoulder joint centres (body proportions)."""
    posture: float = 0.02
    """Pull towards the robot's default pose in directions no task fixes (null space)."""
    damping: float = 0.2
    """Smoothness: cost on the change of every joint from the previous frame's solution."""

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if value < 0.0:
                raise ValueError(f"TaskWeights.{name} must be >= 0, got {value}")


@dataclass(frozen=True, kw_only=True)
class ContactConfig:
    """Causal foot-contact detection on the scaled human and the foot lock it triggers."""

    height_above_lowest_m: float = 0.02
    """A foot touches when its ankle is within this of the lowest height it has had so far;
    it is released above 1.5 times this (hysteresis)."""
    max_speed_m_s: float = 0.3
    """... and its ankle moves slower than this horizontally (scaled human, frame to frame)."""
    release_speed_m_s: float = 0.6
    """A locked foot is released when its ankle moves faster than this (hysteresis)."""
    floor_snap_max_m: float = 0.08
    """A lock pins the ankle at its flat-foot height above the floor, unless the ankle is more
    than this above that height when the lock starts: then the foot stands on something (a
    capture that starts on a box) and keeps its own height instead of sinking into it."""

    def __post_init__(self) -> None:
        if self.floor_snap_max_m <= 0:
            raise ValueError("ContactConfig.floor_snap_max_m must be positive")
        if self.height_above_lowest_m <= 0 or self.max_speed_m_s <= 0:
            raise ValueError("ContactConfig thresholds must be positive")
        if self.release_speed_m_s < self.max_speed_m_s:
            raise ValueError("release_speed_m_s must be >= max_speed_m_s (hysteresis)")


@dataclass(frozen=True, kw_only=True)
class FrameChecks:
    """When a human frame is rejected (the previous output is held instead)."""

    max_speed_m_s: float = 12.0
    """A keypoint moving faster than this between accepted frames is a teleport."""
    bone_tolerance: float = 0.35
    """A limb length off by more than this fraction of its first value is a broken skeleton."""
    rebase_after_frames: int = 25
    """After this many limb-length rejections in a row the limbs are measured anew."""

    def __post_init__(self) -> None:
        if self.max_speed_m_s <= 0 or not 0 < self.bone_tolerance < 1:
            raise ValueError("FrameChecks: max_speed_m_s > 0 and 0 < bone_tolerance < 1")
        if self.rebase_after_frames < 1:
            raise ValueError("FrameChecks.rebase_after_frames must be >= 1")


@dataclass(frozen=True, kw_only=True)
class RetargetConfig:
    """Everything the retargeter needs besides the robot."""

    robot_height_m: float = 1.32
    """Standing height of the robot the human is scaled to (G1, as in holosoma / GMR)."""
    weights: TaskWeights = TaskWeights()
    """IK task costs."""
    contact: ContactConfig = ContactConfig()
    """Foot-contact detection and locking."""
    checks: FrameChecks = FrameChecks()
    """Bad-frame rejection."""
    iterations: int = 2
    """IK iterations per frame (warm-started from the previous frame's solution). Against
    holosoma's retarget of an OMOMO take, 2 gave the same keypoint distance, floor and self
    penetration as 3 (4.35 cm, 0.52 cm, 0; sliding 3.2 against 3.3 cm/s) in two thirds of the
    time, and 1 nearly the same (4.37 cm, sliding 3.9 cm/s; docs/retargeting.md)."""
    first_frame_iterations: int = 60
    """Iterations on the first frame, which starts from the default pose."""
    floor_margin_m: float = 0.0
    """Sole points are kept at least this high above z = 0."""
    self_collision_margin_m: float = 0.005
    """Arms and legs (and the two legs) are kept at least this far apart."""
    velocity_limit_scale: float = 1.0
    """Joint speeds are bounded by this times the motors' velocity limits (0 disables)."""
    solver: str = "daqp"
    """Quadratic-program solver (a qpsolvers name)."""

    def __post_init__(self) -> None:
        if self.robot_height_m <= 0:
            raise ValueError("robot_height_m must be positive")
        if self.iterations < 1 or self.first_frame_iterations < 1:
            raise ValueError("iterations must be >= 1")
        if self.velocity_limit_scale < 0:
            raise ValueError("velocity_limit_scale must be >= 0")


def default_config() -> RetargetConfig:
    """The settings `bwm retarget` and `bwm serve --source human` use."""
    return RetargetConfig()
