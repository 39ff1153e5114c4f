"""`TrackState`: the kinematic quantities rewards, terminations and observations compare.

The same record holds the robot (from the simulator) or the reference (from the motion
library), on the tracked bodies.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class TrackState:
    """A batch of kinematic states on the tracked bodies (robot.tracked_bodies order)."""

    body_pos_w: torch.Tensor
    """Body origins, (N, B, 3)."""
    body_quat_w: torch.Tensor
    """Body orientations wxyz, (N, B, 4)."""
    body_mat_w: torch.Tensor
    """The same orientations as rotation matrices (columns: local axes), (N, B, 3, 3)."""
    body_lin_vel_w: torch.Tensor
    """Body origin velocities, (N, B, 3)."""
    body_ang_vel_w: torch.Tensor
    """Body angular velocities, (N, B, 3)."""
    joint_pos: torch.Tensor
    """Joint angles in control order, (N, J)."""
    joint_vel: torch.Tensor
    """Joint velocities, (N, J)."""
    root_index: int
    """Index of the root (anchor) body among the tracked bodies."""
    in_root: tuple[torch.Tensor, torch.Tensor] | None = None
    """Body positions (N, B, 3) and rotation matrices (N, B, 3, 3) in the root frame, when
    precomputed (the motion library stores them for every reference frame)."""

    @property
    def root_pos_w(self) -> torch.Tensor:
        """(N, 3)."""
        return self.body_pos_w[:, self.root_index]

    @property
    def root_quat_w(self) -> torch.Tensor:
        """(N, 4)."""
        return self.body_quat_w[:, self.root_index]

    @property
    def root_mat_w(self) -> torch.Tensor:
        """(N, 3, 3)."""
        return self.body_mat_w[:, self.root_index]


@dataclass(frozen=True)
class BodyIndex:
    """Indices into the tracked bodies of the links single reward and termination terms use."""

    root: int
    torso: int
    wrists: torch.Tensor
    """(2,)."""
    feet: torch.Tensor
    """(2,)."""
    end_effectors: torch.Tensor
    """(E,)."""
    head_offset_in_torso_m: torch.Tensor
    """(3,)."""

    @classmethod
    def of(cls, robot, device: torch.device | str = "cpu") -> BodyIndex:
        """Look the links of `robot` (a `bwm.robots.Robot`) up by name once."""
        names = list(robot.tracked_bodies)

        def ids(xs: tuple[str, ...]) -> torch.Tensor:
            return torch.tensor([names.index(x) for x in xs], device=device)

        return cls(
            root=names.index(robot.root_body),
            torso=names.index(robot.torso_body),
            wrists=ids(robot.wrist_bodies),
            feet=ids(robot.foot_bodies),
            end_effectors=ids(robot.end_effector_bodies),
            head_offset_in_torso_m=torch.tensor(
                robot.head_offset_in_torso_m, dtype=torch.float32, device=device
            ),
        )


@dataclass(frozen=True)
class Observation:
    """What the policy and critic see after a step or reset."""

    window: torch.Tensor
    """Reference window c_t with noise and the block-(iv) mask, (N, 440)."""
    state: torch.Tensor
    """Proprioception s_t, (N, 67)."""
    prev_action: torch.Tensor
    """a_{t-1}, (N, 29)."""
    critic: torch.Tensor
    """Privileged critic input, (N, P)."""
    episode_start: torch.Tensor
    """True at the first step of an episode, (N,) bool."""
    window_clean: torch.Tensor
    """The same window without noise and with block (iv) visible: the target of the
    decoder's reconstruction L_recon (paper 3.2), (N, 440). Training only."""
