"""holosoma's released G1 velocity-command walker (`ppo_g1_29dof.onnx`, PPO, Apache-2.0).

The walker follows a command (forward and sideways speed in its heading frame, yaw rate); here
the command is the reference's root velocity at the current frame, so it walks where the clip
walks but sees nothing of the clip's pose. Its 100-d input, in alphabetical order of the term
names: actions (previous raw action, 29), base_ang_vel (pelvis gyro x 0.25, 3),
command_ang_vel (yaw rate, 1), command_lin_vel (vx, vy, 2), cos_phase (2), dof_pos
(q - default, 29), dof_vel (x 0.05, 29), projected_gravity (gravity in the pelvis frame, 3),
sin_phase (2). The gait phase of the two feet starts at (0, pi) and advances by 2 pi / 50 per
step (1 s period) before each observation; while the command is below 0.01 (m/s, rad/s) both
phases sit at pi, and they restart at (0, pi) when the command resumes. PD target
q* = default + 0.25 * clip(a, -100, 100) for every joint.

`HolosomaStand` is the same walker with its command held at zero: its standing mode (phases
pinned at pi), a balanced stand on the spot whatever the clip does, the stand-still baseline.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
from torch import Tensor

from bwm.eval.peers.base import (
    from_bwm_action,
    joint_permutation,
    to_bwm_action,
)
from bwm.eval.peers.files import LOCO_PPO, peer_path
from bwm.eval.peers.holosoma_wbt import concat_alphabetical, mat_yaw, yaw_mat
from bwm.eval.peers.runtime import BatchedOnnx
from bwm.robots import Robot
from bwm.state import Observation, TrackState
from bwm.tmath import mat_apply_inv, mat_down

LOCO_TERM_DIMS = {
    "actions": 29,
    "base_ang_vel": 3,
    "command_ang_vel": 1,
    "command_lin_vel": 2,
    "cos_phase": 2,
    "dof_pos": 29,
    "dof_vel": 29,
    "projected_gravity": 3,
    "sin_phase": 2,
}
LOCO_SCALES = {"base_ang_vel": 0.25, "dof_vel": 0.05}
"""Observation scales other than 1 (holosoma's G1 locomotion configuration)."""
LOCO_ACTION_SCALE = 0.25
GAIT_PERIOD_S = 1.0
STAND_BELOW = 0.01
"""Command norm (m/s and rad/s) under which the walker is told to stand."""


def advance_phase(
    phase: Tensor, standing: Tensor, moving: Tensor, dt_s: float
) -> tuple[Tensor, Tensor]:
    """One step of holosoma's gait clock for (B, 2) phases and (B,) standing flags.

    The phase advances by 2 pi dt / period, wrapped into [-pi, pi); a standing command pins it
    at (pi, pi); the first moving step after standing restarts it at (0, pi).
    """
    step = 2.0 * math.pi * dt_s / GAIT_PERIOD_S
    nxt = torch.fmod(phase + step + math.pi, 2.0 * math.pi) - math.pi
    start = torch.tensor([0.0, math.pi]).expand_as(phase)
    nxt = torch.where((moving & standing)[:, None], start, nxt)
    nxt = torch.where((~moving)[:, None], math.pi, nxt)
    return nxt, ~moving


def velocity_command(ref: TrackState) -> tuple[Tensor, Tensor]:
    """The reference root's (vx, vy) in its heading frame (B, 2) and yaw rate (B, 1)."""
    root = ref.root_index
    heading = yaw_mat(mat_yaw(ref.body_mat_w[:, root]))
    lin = mat_apply_inv(heading, ref.body_lin_vel_w[:, root])
    return lin[:, :2], ref.body_ang_vel_w[:, root, 2:3]


class HolosomaLoco:
    """holosoma's velocity-command walker driven by the reference's root velocity."""

    def __init__(
        self, robot: Robot, num_envs: int, path: Path | None = None, name: str = "holosoma-loco"
    ) -> None:
        """Open the network (default: the cached `ppo_g1_29dof.onnx`).

        Raises:
            BwmInputError: When the network is not in the cache (`bwm data peers`).
        """
        self.name, self.num_envs, self.robot = name, num_envs, robot
        self.net = BatchedOnnx(path or peer_path(LOCO_PPO))
        self.ours_from_theirs = torch.as_tensor(
            joint_permutation(self.net.metadata["dof_names"], robot.joint_names)
        )
        self.theirs_from_ours = torch.argsort(self.ours_from_theirs)
        self.peer_scale = torch.full((robot.num_joints,), LOCO_ACTION_SCALE)
        self.bwm_scale = torch.tensor(robot.action_scale, dtype=torch.float32)
        self.default = torch.tensor(robot.default_joint_pos_rad, dtype=torch.float32)
        self.dt_s = 0.02
        self._pending = torch.ones(num_envs, dtype=torch.bool)
        self._phase = torch.tensor([0.0, math.pi]).repeat(num_envs, 1)
        self._standing = torch.zeros(num_envs, dtype=torch.bool)

    def reset(self, mask: Tensor) -> None:
        """Restart the gait clock of the environments in `mask` (B,) at their next call."""
        self._pending |= mask.cpu()

    def command(self, ref: TrackState) -> tuple[Tensor, Tensor]:
        """The command: (vx, vy) in the heading frame (B, 2) and the yaw rate (B, 1)."""
        return velocity_command(ref)

    def observation(self, obs: Observation, robot: TrackState, ref: TrackState) -> Tensor:
        """The walker's 100-d input (B, 100).

        It advances the gait clock: `act` calls it once per step (call it instead, not as well).
        """
        start = (self._pending | obs.episode_start.cpu()).clone()
        self._pending[:] = False
        self._phase = torch.where(start[:, None], torch.tensor([0.0, math.pi]), self._phase)
        self._standing = self._standing & ~start
        lin, yaw_rate = (t.cpu() for t in self.command(ref))
        moving = (lin.norm(dim=-1) >= STAND_BELOW) | (yaw_rate[:, 0].abs() >= STAND_BELOW)
        self._phase, self._standing = advance_phase(self._phase, self._standing, moving, self.dt_s)
        prev = from_bwm_action(obs.prev_action.cpu(), self.peer_scale, self.bwm_scale)
        theirs, root = self.theirs_from_ours, robot.root_index
        mat = robot.body_mat_w[:, root]
        terms = {
            "actions": torch.where(start[:, None], 0.0, prev)[:, theirs],
            "base_ang_vel": LOCO_SCALES["base_ang_vel"]
            * mat_apply_inv(mat, robot.body_ang_vel_w[:, root]),
            "command_ang_vel": yaw_rate,
            "command_lin_vel": lin,
            "cos_phase": torch.cos(self._phase),
            "dof_pos": (robot.joint_pos - self.default)[:, theirs],
            "dof_vel": LOCO_SCALES["dof_vel"] * robot.joint_vel[:, theirs],
            "projected_gravity": mat_down(mat),
            "sin_phase": torch.sin(self._phase),
        }
        return concat_alphabetical({k: v.float().cpu() for k, v in terms.items()}, LOCO_TERM_DIMS)

    @torch.no_grad()
    def act(self, obs: Observation, robot: TrackState, ref: TrackState) -> Tensor:
        """The action (B, 29) in bwm's action space."""
        (raw,) = self.net.run(["action"], {"actor_obs": self.observation(obs, robot, ref).numpy()})
        a = torch.from_numpy(raw)[:, self.ours_from_theirs]
        return to_bwm_action(a, self.peer_scale, self.bwm_scale).to(obs.prev_action.device)


class HolosomaStand(HolosomaLoco):
    """holosoma's walker commanded to stand (zero velocity): it balances on the spot."""

    def __init__(self, robot: Robot, num_envs: int, path: Path | None = None) -> None:
        """Open the walker's network (default: the cached `ppo_g1_29dof.onnx`).

        Raises:
            BwmInputError: When the network is not in the cache (`bwm data peers`).
        """
        super().__init__(robot, num_envs, path, name="stand")

    def command(self, ref: TrackState) -> tuple[Tensor, Tensor]:
        """Zero (B, 2) and (B, 1): below the standing threshold, so the phases stay pinned."""
        n = ref.body_lin_vel_w.shape[0]
        return torch.zeros(n, 2), torch.zeros(n, 1)
