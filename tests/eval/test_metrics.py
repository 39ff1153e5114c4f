"""The metrics of 4.1 on hand-made trajectories with known answers."""

from __future__ import annotations

import pytest
import torch

from bwm.eval.metrics import (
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


def test_a_failed_frame_fails_the_clip():
    failed = torch.zeros(2, T, dtype=torch.bool)
    failed[0, 20:] = True
    valid = _valid(2)
    valid[1, 40:] = False
    failed[1, 45] = True  # in the padding: does not count
    assert success(failed, valid).tolist() == [False, True]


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
