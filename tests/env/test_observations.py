"""Reference window layout, block (iv) masking, proprioception and sizes."""

import math

import pytest
import torch

from bwm.observations import (
    BLOCK_IV,
    FRAME_DIM,
    STATE_DIM,
    mask_block_iv,
    policy_input_dim,
    proprioception,
    reference_window,
)
from bwm.tmath import quat_to_mat, yaw_quat

W, J = 10, 29


def _window(ref_pos, ref_quat, prev_pos, prev_quat, robot_pos, robot_quat):
    joints = torch.arange(J, dtype=torch.float32).repeat(1, W, 1)
    m = quat_to_mat
    return reference_window(
        joints, ref_pos, m(ref_quat), prev_pos, m(prev_quat), robot_pos, m(robot_quat)
    )


def _upright(n=1):
    q = torch.zeros(n, W, 4)
    q[..., 0] = 1.0
    return q


def test_sizes():
    assert FRAME_DIM * W == 440
    assert STATE_DIM == 67
    assert policy_input_dim(29, 64) == 160


def test_blocks_hand_computed():
    """Robot turned 90 deg left of an upright reference that walks 0.02 m/frame along x."""
    ref_pos = torch.stack(
        [torch.arange(1, W + 1) * 0.02, torch.zeros(W), torch.full((W,), 0.8)], -1
    )[None]
    prev_pos = ref_pos - torch.tensor([0.02, 0.0, 0.0])
    robot_quat = yaw_quat(torch.tensor([math.pi / 2]))
    robot_pos = torch.tensor([[0.0, 0.0, 0.8]])
    frames = _window(ref_pos, _upright(), prev_pos, _upright(), robot_pos, robot_quat).reshape(
        W, FRAME_DIM
    )
    torch.testing.assert_close(frames[:, :J], torch.arange(J, dtype=torch.float32).repeat(W, 1))
    # (ii) R_robot^T R_ref = yaw(-90 deg): first two columns (0, -1, 0), (1, 0, 0), row-major.
    torch.testing.assert_close(
        frames[0, 29:35], torch.tensor([0.0, 1.0, -1.0, 0.0, 0.0, 0.0]), atol=1e-6, rtol=0
    )
    # (iii) one frame's step in the earlier reference root frame.
    torch.testing.assert_close(frames[:, 35:38], torch.tensor([0.02, 0.0, 0.0]).repeat(W, 1))
    # (iv) reference root ahead along world x is to the robot's right (-y in its frame).
    torch.testing.assert_close(
        frames[:, 38:41],
        torch.stack([torch.zeros(W), -ref_pos[0, :, 0], torch.zeros(W)], -1),
        atol=1e-6,
        rtol=0,
    )
    # (v) upright reference: world down is (0, 0, -1).
    torch.testing.assert_close(frames[:, 41:44], torch.tensor([0.0, 0.0, -1.0]).repeat(W, 1))


def test_block_v_upright_for_any_yaw():
    q = yaw_quat(torch.linspace(-3, 3, W))[None]
    frames = _window(
        torch.zeros(1, W, 3), q, torch.zeros(1, W, 3), q, torch.zeros(1, 3), q[:, 0]
    ).reshape(W, FRAME_DIM)
    torch.testing.assert_close(frames[:, 41:44], torch.tensor([0.0, 0.0, -1.0]).repeat(W, 1))


def test_block_iv_zero_exactly_where_masked(rng):
    window = torch.as_tensor(rng.normal(size=(5, 440)), dtype=torch.float32)
    visible = torch.tensor([True, False, True, False, False])
    out = mask_block_iv(window, visible).reshape(5, W, FRAME_DIM)
    assert torch.all(out[~visible][:, :, BLOCK_IV] == 0)
    torch.testing.assert_close(out[visible], window.reshape(5, W, FRAME_DIM)[visible])
    keep = torch.ones(FRAME_DIM, dtype=torch.bool)
    keep[BLOCK_IV] = False
    torch.testing.assert_close(out[:, :, keep], window.reshape(5, W, FRAME_DIM)[:, :, keep])


def test_proprioception_layout():
    root_q = quat_to_mat(yaw_quat(torch.tensor([0.3])))
    imu_b = torch.eye(3)
    ang_w = torch.tensor([[0.0, 0.0, 2.0]])
    acc = torch.tensor([[0.0, 0.0, 9.81]])
    s = proprioception(root_q, imu_b, ang_w, acc, torch.full((1, J), 0.1), torch.full((1, J), -0.2))
    assert s.shape == (1, 67)
    torch.testing.assert_close(s[0, :3], torch.tensor([0.0, 0.0, -1.0]))
    torch.testing.assert_close(s[0, 3:6], torch.tensor([0.0, 0.0, 2.0]))
    torch.testing.assert_close(s[0, 6:9], acc[0])
    assert torch.all(s[0, 9:38] == 0.1) and torch.all(s[0, 38:] == -0.2)


def test_window_from_static_blocks_matches_direct(rng):
    from bwm.observations import reference_window_from_static, window_static_blocks
    from bwm.tmath import quat_from_rotvec

    n = 3
    rv = lambda *s: torch.as_tensor(rng.normal(size=s), dtype=torch.float32)  # noqa: E731
    joints, pos, prev = rv(n, W, J), rv(n, W, 3), rv(n, W, 3)
    mat, prev_mat = (
        quat_to_mat(quat_from_rotvec(rv(n, W, 3))),
        quat_to_mat(quat_from_rotvec(rv(n, W, 3))),
    )
    robot_pos, robot_mat = rv(n, 3), quat_to_mat(quat_from_rotvec(rv(n, 3)))
    direct = reference_window(joints, pos, mat, prev, prev_mat, robot_pos, robot_mat)
    static = window_static_blocks(joints, pos, mat, prev, prev_mat)
    fast = reference_window_from_static(static, pos, mat, robot_pos, robot_mat)
    torch.testing.assert_close(fast, direct)


def test_frame_layout_follows_the_joint_count():
    from bwm.observations import block_iv, frame_dim, policy_input_dim, state_dim

    assert (frame_dim(29), state_dim(29), policy_input_dim()) == (44, 67, 160)
    assert frame_dim(23) == 38 and block_iv(23) == slice(32, 35) and state_dim(23) == 55
    # A 23-joint robot is masked at its own block (iv), not the G1's.
    window = torch.ones(2, 3 * 38)
    out = mask_block_iv(window, torch.tensor([False, True]), num_joints=23).reshape(2, 3, 38)
    assert torch.all(out[0, :, 32:35] == 0) and torch.all(out[0, :, :32] == 1)
    assert torch.all(out[1] == 1)
    with pytest.raises(ValueError, match="not frames of 44"):
        mask_block_iv(torch.ones(2, 100), torch.tensor([True, True]))
