"""Helpers shared by the simulator and environment tests: standing states and box slots."""

from __future__ import annotations

import numpy as np
import torch

from bwm.sim.scene import SceneModel

BOX_TOP_M = 0.30


def standing_qpos(scene: SceneModel, z_offset_m: float = 0.0) -> torch.Tensor:
    """The default pose standing on flat ground (lifted by `z_offset_m`), shape (nq,)."""
    from bwm.sim.kinematics import SceneKinematics

    r = scene.robot
    q = scene.qpos(np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), r.default_joint_pos_rad[None])[0]
    q = SceneKinematics(scene).place_on_ground(q)
    q[2] += z_offset_m
    return torch.as_tensor(q)


def box_arrays(num_envs: int, k: int, box_env: int) -> tuple[torch.Tensor, ...]:
    """All slots parked but slot 0 of `box_env`: a 4 m x 4 m box, 30 cm high, at the origin.

    It is wide so that the robot, whatever its balance does, falls onto the box.
    """
    from bwm.sim.scene import PARK_HALF_EXTENT_M, PARK_Z_M

    centers = torch.zeros(num_envs, k, 3)
    centers[..., 2] = PARK_Z_M
    quats = torch.zeros(num_envs, k, 4)
    quats[..., 0] = 1.0
    half = torch.full((num_envs, k, 3), PARK_HALF_EXTENT_M)
    centers[box_env, 0] = torch.tensor([0.0, 0.0, BOX_TOP_M / 2])
    half[box_env, 0] = torch.tensor([2.0, 2.0, BOX_TOP_M / 2])
    return centers, quats, half
