"""What the privileged expert sees beyond the student, and its path rewards, as pure functions.

The student (c_t, s_t, a_{t-1}) cannot measure its root velocity or where the reference root is;
the simulator can. The expert's extra input is, per step, in the robot's heading frame (the
world frame turned by the root's yaw, z up): the root's linear velocity (3) and angular
velocity (3), the reference root's position minus the robot's (3) and the reference root's
linear velocity minus the robot's (3); 12 values, stacked over the last few steps, newest first.
"""

from __future__ import annotations

import torch
from torch import Tensor

PATH_FEATURES = 12
"""Values per step: robot root velocity (3), angular velocity (3), position error (3), velocity
error (3), all in the heading frame."""


def heading_yaw(root_mat_w: Tensor) -> Tensor:
    """Yaw of the root's x axis projected on the ground, (N,) rad, from (N, 3, 3)."""
    return torch.atan2(root_mat_w[..., 1, 0], root_mat_w[..., 0, 0])


def world_to_heading(v_w: Tensor, yaw: Tensor) -> Tensor:
    """World vectors (N, 3) in the heading frame of yaw (N,): rotated by -yaw about z."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    x, y = v_w[..., 0], v_w[..., 1]
    return torch.stack([c * x + s * y, -s * x + c * y, v_w[..., 2]], -1)


def path_features(
    robot_root_pos_w: Tensor,
    robot_root_mat_w: Tensor,
    robot_root_lin_vel_w: Tensor,
    robot_root_ang_vel_w: Tensor,
    ref_root_pos_w: Tensor,
    ref_root_lin_vel_w: Tensor,
) -> Tensor:
    """One step's privileged path input, (N, 12) (layout in the module docstring).

    Args:
        robot_root_pos_w: (N, 3) m.
        robot_root_mat_w: (N, 3, 3) root orientation.
        robot_root_lin_vel_w: (N, 3) m/s.
        robot_root_ang_vel_w: (N, 3) rad/s.
        ref_root_pos_w: (N, 3) m, the reference root at the frame being compared.
        ref_root_lin_vel_w: (N, 3) m/s.
    """
    yaw = heading_yaw(robot_root_mat_w)
    parts = (
        robot_root_lin_vel_w,
        robot_root_ang_vel_w,
        ref_root_pos_w - robot_root_pos_w,
        ref_root_lin_vel_w - robot_root_lin_vel_w,
    )
    return torch.cat([world_to_heading(p, yaw) for p in parts], -1)


def push_history(history: Tensor, newest: Tensor) -> Tensor:
    """(N, H, F) newest first: `newest` (N, F) in front, the oldest step dropped."""
    return torch.cat([newest[:, None], history[:, :-1]], 1)


def path_errors(
    robot_root_pos_w: Tensor,
    robot_root_lin_vel_w: Tensor,
    ref_root_pos_w: Tensor,
    ref_root_lin_vel_w: Tensor,
) -> tuple[Tensor, Tensor]:
    """Horizontal root position error (N,) m and velocity error (N,) m/s to the reference.

    The norm of the xy error, which is the same in the world and in the heading frame.
    """
    pos = (ref_root_pos_w[..., :2] - robot_root_pos_w[..., :2]).norm(dim=-1)
    vel = (ref_root_lin_vel_w[..., :2] - robot_root_lin_vel_w[..., :2]).norm(dim=-1)
    return pos, vel


def path_rewards(
    pos_err_m: Tensor, vel_err_m_s: Tensor, pos_sigma_m: float, vel_sigma_m_s: float
) -> dict[str, Tensor]:
    """The unweighted path terms, (N,) each.

    `path_pos` = exp(-e^2 / sigma^2) and `path_vel` likewise on the velocity error (Eq. 5's
    kernel, wider than Table 2's anchor); `path_pos_linear` = e itself, so the reward (with a
    negative weight) keeps a slope however far the robot has drifted.
    """
    return {
        "path_pos": torch.exp(-(pos_err_m / pos_sigma_m).square()),
        "path_vel": torch.exp(-(vel_err_m_s / vel_sigma_m_s).square()),
        "path_pos_linear": pos_err_m,
    }
