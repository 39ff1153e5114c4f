"""The metrics of 4.1 on hand-made trajectories with known answers."""

from __future__ import annotations

import pytest
import torch

from bwm.eval.metrics import (
    FailureCfg,
    failed_frames,
    jerk_rad_s3,
    mpkpe_mm,
    recovered,
    root_pos_mm,
    root_relative_mpkpe_mm,
    root_vel_mm_s,
    success,
)

T, K = 50, 14


def _valid(b=1, t=T):
    return torch.ones(b, t, dtype=torch.bool)


def test_constant_10cm_offset_gives_100mm():
    ref = torch.randn(1, T, K, 3, generator=torch.Generator().manual_seed(0))
    robot = ref + torch.tensor([0.06, 0.0, 0.08])  # |(6, 0, 8) cm| = 10 cm
    assert mpkpe_mm(robot, ref, _valid()).item() == pytest.approx(100.0, rel=1e-5)
    # The same offset everywhere vanishes relative to the root.
    assert root_relative_mpkpe_mm(robot, ref, _valid()).item() == pytest.approx(0.0, abs=1e-3)
    assert root_pos_mm(robot[:, :, 0], ref[:, :, 0], _valid()).item() == pytest.approx(100.0)


def test_padding_is_ignored_and_batched_equals_looped():
    g = torch.Generator().manual_seed(1)
    ref, robot = torch.randn(2, 3, T, K, 3, generator=g).unbind(0)
    valid = _valid(3)
    valid[1, 30:] = False
    robot_padded = robot.clone()
    robot_padded[1, 30:] = 1e6  # garbage in the padding
    batched = mpkpe_mm(robot_padded, ref, valid)
    looped = torch.stack(
        [
            mpkpe_mm(
                robot[i : i + 1, : (30 if i == 1 else T)],
                ref[i : i + 1, : (30 if i == 1 else T)],
                _valid(1, 30 if i == 1 else T),
            )[0]
            for i in range(3)
        ]
    )
    torch.testing.assert_close(batched, looped)


def test_root_velocity_error():
    ref = torch.zeros(1, T, 3)
    robot = ref + torch.tensor([0.0, 0.3, 0.4])  # 0.5 m/s off
    assert root_vel_mm_s(robot, ref, _valid()).item() == pytest.approx(500.0)


def test_jerk_of_a_cubic_is_six_a():
    dt = 0.02
    t = torch.arange(T, dtype=torch.float64) * dt
    a = torch.linspace(-2.0, 3.0, 29, dtype=torch.float64)
    q = (a * t[:, None] ** 3 + 0.5 * t[:, None] ** 2)[None]  # third derivative 6a exactly
    expected = (6 * a.abs()).mean()
    assert jerk_rad_s3(q, _valid(), dt).item() == pytest.approx(expected.item(), rel=1e-6)


def test_a_fall_at_frame_k_fails_but_is_scored_to_the_end():
    cfg = FailureCfg()
    ref_z = torch.full((1, T), 0.75)
    robot_z = ref_z.clone()
    robot_z[0, 20:] = 0.2  # falls at frame 20 and stays down
    g = -torch.ones(1, T)
    ee = torch.zeros(1, T, 4)
    failed = failed_frames(robot_z, ref_z, g, g, ee, ee, cfg)
    assert failed[0, :20].sum() == 0 and failed[0, 20:].all()
    assert not success(failed, _valid()).item()
    # The error metric still covers every frame: 30 of 50 frames 0.55 m off.
    err = root_pos_mm(
        torch.stack([0 * robot_z, 0 * robot_z, robot_z], -1),
        torch.stack([0 * ref_z, 0 * ref_z, ref_z], -1),
        _valid(),
    )
    assert err.item() == pytest.approx(1000 * 0.55 * 30 / 50)


def test_tilt_and_end_effector_criteria():
    cfg = FailureCfg()
    z = torch.zeros(1, 3)
    g_ref = -torch.ones(1, 3)
    g_robot = torch.tensor([[-1.0, -0.15, -1.0]])  # 0.85 > 0.8 at frame 1
    ee_ref = torch.zeros(1, 3, 2)
    ee_robot = torch.tensor([[[0.0, 0.0], [0.0, 0.0], [0.0, 0.3]]])  # frame 2
    failed = failed_frames(z, z, g_robot, g_ref, ee_robot, ee_ref, cfg)
    assert failed.tolist() == [[False, True, True]]


def test_fall_split_recovery_needs_two_seconds_of_tracking_to_the_end():
    valid = _valid(3, 300)
    failed = torch.zeros(3, 300, dtype=torch.bool)
    failed[0, :150] = True  # down for 3 s, then 3 s of tracking: recovered
    failed[1, :250] = True  # up only for the last second: not recovered
    failed[2, :100] = True
    failed[2, 260] = True  # fell again 0.8 s before the end: not recovered
    assert recovered(failed, valid, hold_frames=100).tolist() == [True, False, False]
    # Padding frames never count as tracking.
    valid[0, 200:] = False
    assert not recovered(failed, valid, hold_frames=100)[0]
