"""The live window equals training's window, look-ahead and extrapolation behave as documented."""

from __future__ import annotations

import numpy as np
import torch
from tests.conftest import standing_motion

from bwm.deploy.sources import FileSource, Frame
from bwm.deploy.window import FrameBuffer, WindowBuilder, WindowCfg
from bwm.env.sampling import ClipSpec, MotionLibrary
from bwm.observations import FRAME_DIM, reference_window_from_static
from bwm.sim.scene import SceneModel
from bwm.tmath import quat_to_mat


def _buffer_from(motion, n: int | None = None) -> FrameBuffer:
    buf = FrameBuffer(256, motion.joint_pos.shape[1])
    src = FileSource(motion, lookahead_frames=motion.num_frames)
    for f in src.poll().frames[:n]:
        buf.push(f)
    return buf


def test_window_matches_the_training_library(g1):
    motion = standing_motion(g1, num_frames=40)
    lib = MotionLibrary([ClipSpec(motion)], SceneModel.build(g1), torch.device("cpu"))
    buf, builder = _buffer_from(motion), WindowBuilder(WindowCfg(), g1.num_joints)
    robot_pos = torch.tensor([[0.2, -0.1, 0.7]])
    robot_mat = quat_to_mat(torch.tensor([[0.96, 0.0, 0.1, 0.26]]) / 1.0)
    robot_mat = torch.linalg.qr(robot_mat)[0]
    for current in (0, 7, 29):
        frames = torch.arange(current + 1, current + 11)
        root = lib.root_index
        expected = reference_window_from_static(
            lib.window_static[frames][None],
            lib.body_pos_w[frames, root][None],
            lib.body_mat_w[frames, root][None],
            robot_pos,
            robot_mat,
        )
        expected = expected.reshape(1, 10, FRAME_DIM)
        expected[:, :, 38:41] = 0.0  # block (iv) is held at zero at deployment
        got = builder.build(buf, current, robot_pos, robot_mat)
        assert got.shape == (1, 440)
        torch.testing.assert_close(got.reshape(1, 10, FRAME_DIM), expected, atol=2e-5, rtol=0)


def test_past_the_newest_frame_joints_hold_and_the_root_keeps_its_speed(g1):
    motion = standing_motion(g1, num_frames=30)
    buf = _buffer_from(motion, n=12)
    out = Frame(np.zeros(3), np.zeros(4), np.zeros(g1.num_joints))
    buf.gather(11 + 5, *out)
    step = motion.root_pos_w[11] - motion.root_pos_w[10]
    np.testing.assert_allclose(out.root_pos_w, motion.root_pos_w[11] + 5 * step)
    np.testing.assert_allclose(out.joint_pos, motion.joint_pos[11])
    np.testing.assert_allclose(out.root_quat_w, motion.root_quat_w[11])
    buf.gather(-3, *out)  # before the first frame: clamped, as training clamps at a clip start
    np.testing.assert_allclose(out.root_pos_w, motion.root_pos_w[0])


def test_ring_buffer_keeps_the_last_frames(g1):
    buf = FrameBuffer(16, g1.num_joints)
    for i in range(40):
        buf.push(Frame(np.full(3, float(i)), np.array([1.0, 0, 0, 0]), np.zeros(g1.num_joints)))
    assert (buf.oldest, buf.newest) == (24, 39)
    out = Frame(np.zeros(3), np.zeros(4), np.zeros(g1.num_joints))
    buf.gather(30, *out)
    assert out.root_pos_w[0] == 30.0
    buf.gather(3, *out)
    assert out.root_pos_w[0] == 24.0


def test_take_of_a_range_equals_frame_by_frame_gathers(g1):
    motion = standing_motion(g1, num_frames=30)
    rng = np.random.default_rng(0)
    buf = FrameBuffer(16, g1.num_joints)
    for i in range(20):  # wraps the ring: frames 4 .. 19 kept
        quat = rng.normal(size=4)
        buf.push(
            Frame(motion.root_pos_w[i] + i * 0.01, quat / np.linalg.norm(quat), motion.joint_pos[i])
        )
    for first in (0, 6, 15, 18):  # before the oldest, inside, across the newest, past it
        pos, mat, joints = np.zeros((11, 3)), np.zeros((11, 3, 3)), np.zeros((11, g1.num_joints))
        buf.take(first, pos, mat, joints)
        for row in range(11):
            out = Frame(np.zeros(3), np.zeros(4), np.zeros(g1.num_joints))
            buf.gather(first + row, *out)
            np.testing.assert_array_equal(pos[row], out.root_pos_w)
            np.testing.assert_array_equal(joints[row], out.joint_pos)
            expected = quat_to_mat(torch.from_numpy(out.root_quat_w)).numpy()
            np.testing.assert_allclose(mat[row], expected, atol=1e-12)
