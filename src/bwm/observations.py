"""Observations: the reference window c_t (440), proprioception s_t (67), the critic's input.

Reference window (paper 3.2), for each of the next `W` = 10 reference frames k = t+1 .. t+10
(0.02 s apart), frame-major, 44 values per frame in the paper's order:
  (i)   29 reference joint positions;
  (ii)  6-D rotation of the reference root relative to the current robot root,
        R_robot^T R_ref_k, first two columns row-major (BeyondMimic's layout);
  (iii) reference root translation from frame k-1 to k, in the reference root frame of k-1;
  (iv)  reference root translation relative to the current robot root, R_robot^T (p_ref_k -
        p_robot) (masked: zero whenever hidden, always zero in evaluation and deployment);
  (v)   world down (0, 0, -1) in the reference root frame of k.
Proprioception (paper 3.1), 67 = 3 + 3 + 3 + 29 + 29: projected gravity in the pelvis IMU
frame, pelvis gyro, torso accelerometer, joint positions minus the default, joint velocities.
The policy input e_t = [s_t, a_{t-1}, z_t] has 67 + 29 + 64 = 160 values.

Critic (privileged, never deployed), concatenated in this order, P = 1542 for the G1:
  clean unmasked window (440); reference root position (3) and 6-D rotation (6) relative to the
  robot root at the current frame; tracked body positions (14 x 3) and 6-D orientations
  (14 x 6) in the robot root frame; root linear and angular velocity in the root frame (6);
  root height (1); the last 10 proprioception frames (10 x 67) and actions (10 x 29), newest
  first. The paper's critic has 1756 values of the same kinds; its exact layout is not given.
"""

from __future__ import annotations

import torch

from bwm.state import TrackState
from bwm.tmath import mat_apply_inv, mat_down, mat_relative, mat_rot6d

G1_NUM_JOINTS = 29
"""Joints of the G1, the embodiment the module-level sizes below describe."""


def frame_dim(num_joints: int) -> int:
    """Values per reference frame: joints (i) + 6-D rotation (ii) + three 3-vectors (iii-v)."""
    return num_joints + 6 + 3 + 3 + 3


def block_iv(num_joints: int) -> slice:
    """Where block (iv), the masked root translation, sits inside one frame."""
    start = num_joints + 6 + 3
    return slice(start, start + 3)


def state_dim(num_joints: int) -> int:
    """Proprioception s_t: gravity, gyro, accelerometer (3 each), joint positions, velocities."""
    return 3 + 3 + 3 + 2 * num_joints


FRAME_DIM = frame_dim(G1_NUM_JOINTS)
"""Values per reference frame for the G1: 29 + 6 + 3 + 3 + 3 = 44 (paper 3.2)."""
STATE_DIM = state_dim(G1_NUM_JOINTS)
"""Proprioception s_t for the G1: 67 (paper 3.1)."""
BLOCK_IV = block_iv(G1_NUM_JOINTS)
"""Where block (iv) sits inside one G1 frame."""


def policy_input_dim(num_joints: int = G1_NUM_JOINTS, latent_dim: int = 64) -> int:
    """Size of e_t = [s_t, a_{t-1}, z_t] (paper 3.2: 160)."""
    return state_dim(num_joints) + num_joints + latent_dim


def reference_window(
    ref_joint_pos: torch.Tensor,
    ref_root_pos_w: torch.Tensor,
    ref_root_mat_w: torch.Tensor,
    ref_prev_root_pos_w: torch.Tensor,
    ref_prev_root_mat_w: torch.Tensor,
    robot_root_pos_w: torch.Tensor,
    robot_root_mat_w: torch.Tensor,
) -> torch.Tensor:
    """Clean reference window c_t, frame-major.

    Args:
        ref_joint_pos: (N, W, J).
        ref_root_pos_w: Reference root at frames k, (N, W, 3).
        ref_root_mat_w: Its rotation matrices, (N, W, 3, 3).
        ref_prev_root_pos_w: Reference root at frames k - 1, (N, W, 3).
        ref_prev_root_mat_w: (N, W, 3, 3).
        robot_root_pos_w: Current robot root, (N, 3).
        robot_root_mat_w: (N, 3, 3).

    Returns:
        (N, W * (J + 15)).
    """
    robot_m = robot_root_mat_w[:, None]
    rel_rot = mat_rot6d(mat_relative(robot_m, ref_root_mat_w))
    step = mat_apply_inv(ref_prev_root_mat_w, ref_root_pos_w - ref_prev_root_pos_w)
    rel_pos = mat_apply_inv(robot_m, ref_root_pos_w - robot_root_pos_w[:, None])
    frames = torch.cat([ref_joint_pos, rel_rot, step, rel_pos, mat_down(ref_root_mat_w)], dim=-1)
    return frames.reshape(frames.shape[0], -1)


def window_static_blocks(
    ref_joint_pos: torch.Tensor,
    ref_root_pos_w: torch.Tensor,
    ref_root_mat_w: torch.Tensor,
    ref_prev_root_pos_w: torch.Tensor,
    ref_prev_root_mat_w: torch.Tensor,
) -> torch.Tensor:
    """Per-frame blocks (i), (iii), (v), which depend on the reference only, (..., J + 6)."""
    step = mat_apply_inv(ref_prev_root_mat_w, ref_root_pos_w - ref_prev_root_pos_w)
    return torch.cat([ref_joint_pos, step, mat_down(ref_root_mat_w)], dim=-1)


def reference_window_from_static(
    static: torch.Tensor,
    ref_root_pos_w: torch.Tensor,
    ref_root_mat_w: torch.Tensor,
    robot_root_pos_w: torch.Tensor,
    robot_root_mat_w: torch.Tensor,
) -> torch.Tensor:
    """`reference_window` from precomputed `window_static_blocks` (N, W, J + 6).

    Only blocks (ii) and (iv) depend on the robot; the library stores the rest per frame.
    """
    robot_m = robot_root_mat_w[:, None]
    rel_rot = mat_rot6d(mat_relative(robot_m, ref_root_mat_w))
    rel_pos = mat_apply_inv(robot_m, ref_root_pos_w - robot_root_pos_w[:, None])
    j = static.shape[-1] - 6
    frames = torch.cat(
        [static[..., :j], rel_rot, static[..., j : j + 3], rel_pos, static[..., j + 3 :]], dim=-1
    )
    return frames.reshape(frames.shape[0], -1)


def mask_block_iv(
    window: torch.Tensor, visible: torch.Tensor, num_joints: int = G1_NUM_JOINTS
) -> torch.Tensor:
    """Zero block (iv) of every frame where `visible` (N,) is False; window (N, W * frame_dim).

    The frame layout follows from the robot's joint count, so another embodiment is masked
    at its own block (iv); a window that is not a whole number of frames is refused.
    """
    f = frame_dim(num_joints)
    if window.shape[-1] % f:
        raise ValueError(f"window of {window.shape[-1]} values is not frames of {f} values")
    frames = window.reshape(window.shape[0], -1, f).clone()
    frames[:, :, block_iv(num_joints)] *= visible[:, None, None].to(window.dtype)
    return frames.reshape(window.shape)


def noisy_masked_window(
    window: torch.Tensor,
    noise: torch.Tensor,
    visible: torch.Tensor,
    num_joints: int = G1_NUM_JOINTS,
) -> torch.Tensor:
    """Window plus additive noise (N, W * frame_dim), then block (iv) zeroed where hidden."""
    return mask_block_iv(window + noise, visible, num_joints)


def imu_gyro(
    root_mat_w: torch.Tensor, imu_mat_b: torch.Tensor, root_ang_vel_w: torch.Tensor
) -> torch.Tensor:
    """Pelvis angular velocity in the IMU frame, as the gyro reads it, (N, 3)."""
    return mat_apply_inv(root_mat_w @ imu_mat_b, root_ang_vel_w)


def proprioception(
    root_mat_w: torch.Tensor,
    imu_mat_b: torch.Tensor,
    root_ang_vel_w: torch.Tensor,
    torso_acc: torch.Tensor,
    joint_pos_rel: torch.Tensor,
    joint_vel: torch.Tensor,
) -> torch.Tensor:
    """s_t (N, 67) from the root pose and velocity, the IMU mounting and the joints.

    Args:
        root_mat_w: Pelvis rotation matrix, (N, 3, 3).
        imu_mat_b: Pelvis IMU site orientation in the pelvis frame, (3, 3).
        root_ang_vel_w: Pelvis angular velocity in the world, (N, 3).
        torso_acc: Torso accelerometer reading (includes gravity), (N, 3).
        joint_pos_rel: Joint angles minus the (randomized) default, (N, J).
        joint_vel: Joint velocities, (N, J).
    """
    imu_m = root_mat_w @ imu_mat_b
    gyro = mat_apply_inv(imu_m, root_ang_vel_w)
    return torch.cat([mat_down(imu_m), gyro, torso_acc, joint_pos_rel, joint_vel], dim=-1)


def critic_observation(
    clean_window: torch.Tensor,
    robot: TrackState,
    ref: TrackState,
    proprio_history: torch.Tensor,
    action_history: torch.Tensor,
    robot_in_root: tuple[torch.Tensor, torch.Tensor],
) -> torch.Tensor:
    """Privileged critic input (N, P); composition in the module docstring.

    Args:
        clean_window: Unmasked, noise-free window, (N, 440).
        robot: Robot state on the tracked bodies.
        ref: Reference state at the current frame.
        proprio_history: (N, H, 67), newest first.
        action_history: (N, H, J), newest first.
        robot_in_root: Tracked body positions (N, B, 3) and orientations in the
            robot root frame as rotation matrices (N, B, 3, 3)
            (`bwm.env.rewards.in_root_frame`).
    """
    n = clean_window.shape[0]
    m_root = robot.root_mat_w
    rel_pos = mat_apply_inv(m_root, ref.root_pos_w - robot.root_pos_w)
    rel_rot = mat_rot6d(mat_relative(m_root, ref.root_mat_w))
    body_pos, body_mat = robot_in_root
    body_rot = mat_rot6d(body_mat)
    vel_w = torch.stack(
        [robot.body_lin_vel_w[:, robot.root_index], robot.body_ang_vel_w[:, robot.root_index]], 1
    )
    root_vel = mat_apply_inv(m_root[:, None], vel_w).reshape(n, 6)
    parts = [
        clean_window,
        rel_pos,
        rel_rot,
        body_pos.reshape(n, -1),
        body_rot.reshape(n, -1),
        root_vel,
        robot.root_pos_w[:, 2:3],
        proprio_history.reshape(n, -1),
        action_history.reshape(n, -1),
    ]
    return torch.cat(parts, dim=-1)
