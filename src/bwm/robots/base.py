"""The `Robot` record: everything about one embodiment that the rest of bwm needs.

Arrays are in control order (the order of `joint_names`). Names are stored, never indices:
indices into a compiled model are looked up once by `RobotModel` (see `model.py`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True, kw_only=True)
class Robot:
    """One embodiment: its MJCF, joints in control order, PD gains and the links bwm uses."""

    name: str
    """Registry key, e.g. "g1"."""
    mjcf_path: Path
    """MJCF of the robot alone (no floor, no actuators): collision primitives plus meshes."""
    joint_names: tuple[str, ...]
    """Actuated hinge joints in the robot's control (SDK) order."""
    default_joint_pos_rad: np.ndarray
    """Default pose per joint; the PD target is default + action_scale * action."""
    stiffness_nm_per_rad: np.ndarray
    """PD proportional gain per joint."""
    damping_nms_per_rad: np.ndarray
    """PD derivative gain per joint."""
    effort_limit_nm: np.ndarray
    """Actuator torque limit per joint."""
    velocity_limit_rad_s: np.ndarray
    """Motor velocity limit per joint (reported, not enforced by the simulator)."""
    armature_kgm2: np.ndarray
    """Reflected rotor inertia per joint, added to the joint's armature."""
    action_scale: np.ndarray
    """Per-joint scale from a unit action to radians of PD-target offset."""
    default_root_height_m: float
    """Pelvis height of the default pose standing on flat ground."""
    root_body: str
    """The floating-base body (the anchor of the tracking rewards)."""
    tracked_bodies: tuple[str, ...]
    """Links whose poses rewards and metrics track (MPKPE keypoints)."""
    end_effector_bodies: tuple[str, ...]
    """Links whose height error terminates an episode (feet and hands)."""
    contact_links_default: tuple[str, ...]
    """Links whose surfaces terrain annotation samples by default."""
    contact_links_optional: tuple[str, ...]
    """Further links annotation may sample on request."""
    root_imu_site: str
    """Site of the IMU that gives projected gravity and base angular velocity."""
    torso_imu_site: str
    """Site of the IMU that gives the torso linear acceleration."""
    torso_body: str
    """The torso link (carries the torso IMU, the head proxy and the torso force)."""
    wrist_bodies: tuple[str, ...]
    """The two wrist links (local wrist terms of Table 2; wrist forces)."""
    foot_bodies: tuple[str, ...]
    """The two feet (local feet term of Table 2)."""
    head_offset_in_torso_m: tuple[float, float, float]
    """Head proxy point in the torso frame (the VR headset point of the local terms)."""

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        if len(set(self.joint_names)) != n:
            raise ValueError(f"robot {self.name!r}: duplicate joint names")
        for field in (
            "default_joint_pos_rad",
            "stiffness_nm_per_rad",
            "damping_nms_per_rad",
            "effort_limit_nm",
            "velocity_limit_rad_s",
            "armature_kgm2",
            "action_scale",
        ):
            value = getattr(self, field)
            if value.shape != (n,):
                raise ValueError(
                    f"robot {self.name!r}: {field} has shape {value.shape}, not ({n},)"
                )
            value.setflags(write=False)
        if self.root_body not in self.tracked_bodies:
            raise ValueError(f"robot {self.name!r}: the root body must be tracked")

    @property
    def num_joints(self) -> int:
        """Number of actuated joints."""
        return len(self.joint_names)

    @property
    def contact_links_all(self) -> tuple[str, ...]:
        """Default and optional contact links together."""
        return self.contact_links_default + self.contact_links_optional

    def pd_target(self, action: np.ndarray) -> np.ndarray:
        """PD joint targets from a normalised action, shape (..., num_joints)."""
        return self.default_joint_pos_rad + self.action_scale * action
