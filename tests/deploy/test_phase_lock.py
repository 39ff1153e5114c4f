"""The tick's phase lock as pure functions: hand-computed corrections, bounds, fallbacks."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bwm.deploy.phase import (
    PhaseLockCfg,
    PhaseState,
    next_period,
    phase_error_s,
    track_jitter,
)

T = 0.02
CFG = PhaseLockCfg()
LOCKED = PhaseState(last_ready_s=1.0 - T, jitter_s=0.0, intervals=10)
"""A regular stream seen long enough; its next frame is ready at 1.0."""


def test_phase_error_is_lag_minus_margin_wrapped_to_half_a_period():
    # margin 2 ms: lag 11 ms is 9 ms late; 2 ms is on time; 1 ms is 1 ms early.
    assert phase_error_s(0.011, T, 0.002) == pytest.approx(0.009)
    assert phase_error_s(0.002, T, 0.002) == pytest.approx(0.0)
    assert phase_error_s(0.001, T, 0.002) == pytest.approx(-0.001)
    # 19 ms after the frame: 17 ms late for it, i.e. 3 ms early for the next one.
    assert phase_error_s(0.019, T, 0.002) == pytest.approx(-0.003)
    # 22 ms (after a 25 ms period): 20 ms late = on time for the next frame.
    assert phase_error_s(0.022, T, 0.002) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    ("lag_s", "period_s"),
    [
        (0.011, T - 0.5 * 0.009),  # half of 9 ms late: 4.5 ms shorter
        (0.008, T - 0.5 * 0.006),  # 17 ms
        (0.002, T),  # on time: unchanged
        (0.019, T + 0.5 * 0.003),  # 3 ms early for the next frame: 21.5 ms
        (0.0, T + 0.5 * 0.002),  # at the frame, 2 ms before the aim: 21 ms
    ],
)
def test_a_locked_stream_moves_the_next_tick_by_half_the_error(lag_s, period_s):
    got, state = next_period(LOCKED, [1.0], 1.0 + lag_s, T, CFG)
    assert got == pytest.approx(period_s)
    assert state.last_ready_s == 1.0 and state.intervals == 11


def test_the_slew_is_bounded_so_periods_stay_within_15_and_25_ms():
    full = replace(CFG, gain=1.0)
    assert next_period(LOCKED, [1.0], 1.011, T, full)[0] == pytest.approx(0.015)  # 9 ms late
    assert next_period(LOCKED, [1.0], 1.0125, T, full)[0] == pytest.approx(0.025)  # 9.5 early
    rng = np.random.default_rng(0)
    for lag in rng.uniform(0.0, 0.025, 500):
        period, _ = next_period(LOCKED, [1.0], 1.0 + lag, T, full)
        assert 0.015 - 1e-12 <= period <= 0.025 + 1e-12


def test_no_frame_leaves_the_clock_free_running():
    assert next_period(LOCKED, [], 1.5, T, CFG) == (T, LOCKED)
    assert next_period(PhaseState(), [], 1.5, T, CFG) == (T, PhaseState())


def test_the_lock_waits_for_enough_regular_intervals():
    state = PhaseState()
    for k in range(CFG.min_intervals):  # 1 frame, then 4 intervals: still free-running
        period, state = next_period(state, [1.0 + k * T], 1.0 + k * T + 0.011, T, CFG)
        assert period == T
    period, state = next_period(state, [1.1], 1.111, T, CFG)  # the 5th interval
    assert state.intervals == CFG.min_intervals and period == pytest.approx(0.0155)


def test_a_jittery_stream_is_not_followed():
    # Intervals of 10 and 30 ms: every one 10 ms off the period.
    times = [1.0 + 0.04 * (k // 2) + 0.01 * (k % 2) for k in range(12)]
    state = track_jitter(PhaseState(), times, T, CFG)
    assert state.jitter_s == pytest.approx(0.010) and state.intervals == 11
    assert next_period(state, [1.24], 1.251, T, CFG)[0] == T
    assert next_period(state, [1.24], 1.251, T, replace(CFG, max_jitter_s=1.0))[0] < T


def test_jitter_is_a_running_mean_of_capped_deviations():
    state = track_jitter(PhaseState(), [0.0, 0.02, 0.041, 0.060], T, CFG)
    # deviations 0, 1 ms, 1 ms: 0, then 0 + 0.1 * 1 ms, then 0.1 + 0.1 * (1 - 0.1) ms
    assert state.jitter_s == pytest.approx(0.00019) and state.intervals == 3
    state = track_jitter(state, [0.1], T, CFG)  # a 40 ms interval: 20 ms off, capped at 20
    assert state.jitter_s == pytest.approx(0.00019 + 0.1 * (0.02 - 0.00019))


def test_a_gap_restarts_the_estimate():
    state = track_jitter(LOCKED, [1.0 + 3.5 * T], T, CFG)  # 3.5 periods without a frame
    assert state == PhaseState(1.0 + 3.5 * T, 0.0, 0)
    assert next_period(LOCKED, [1.0 + 3.5 * T], 1.1, T, CFG)[0] == T


def test_disabled_never_moves_the_tick():
    off = replace(CFG, enabled=False)
    assert next_period(LOCKED, [1.0], 1.011, T, off)[0] == T


def _simulate(stream_period_s: float, offset_s: float, ticks: int, cfg=CFG):
    """Ticks against frames ready at offset + k * stream period; (lags, periods) per tick."""
    state, tick, last_poll, k = PhaseState(), 0.0, -1.0, 0
    lags, periods = [], []
    for _ in range(ticks):
        ready = []
        while offset_s + k * stream_period_s <= tick:
            if offset_s + k * stream_period_s > last_poll:
                ready.append(offset_s + k * stream_period_s)
            k += 1
        period, state = next_period(state, ready, tick, T, cfg)
        lags.append(tick - ready[-1] if ready else np.nan)
        periods.append(period)
        last_poll, tick = tick, tick + period
    return np.array(lags), np.array(periods)


@pytest.mark.parametrize("offset_s", [0.0005, 0.007, 0.013, 0.0195])
def test_the_closed_loop_settles_at_the_margin(offset_s):
    lags, periods = _simulate(T, offset_s, 200)
    assert np.allclose(lags[-50:], CFG.margin_s, atol=1e-6)
    assert periods.min() >= 0.015 - 1e-12 and periods.max() <= 0.025 + 1e-12
    assert np.allclose(periods[-50:], T)


def test_a_stream_clock_one_percent_fast_is_followed():
    lags, periods = _simulate(T / 1.01, 0.011, 400)
    # The lock keeps a constant lag (a small steady error drives the period to the stream's).
    assert np.nanmax(np.abs(np.diff(lags[-100:]))) < 1e-6 and np.nanmax(lags[-100:]) < 0.004
    assert np.mean(periods[-100:]) == pytest.approx(T / 1.01, rel=1e-3)
    free = _simulate(T / 1.01, 0.011, 400, replace(CFG, enabled=False))[0]
    assert np.nanmax(free[-100:]) > 0.015  # without it the lag walks through the whole period


def test_a_jittery_ready_time_moves_the_aim_later():
    # Jitter 1 ms: the aim is 2 + 4 x 1 = 6 ms after the frame; a tick 11 ms after it is
    # 5 ms late, so the next period is half of that shorter.
    state = LOCKED._replace(jitter_s=0.001)
    cfg = replace(CFG, margin_per_jitter=4.0)
    period, _ = next_period(state, [1.0], 1.011, T, cfg)
    # The frame came exactly one period after the last: the jitter estimate decays a little.
    jitter = 0.001 + cfg.jitter_weight * (0.0 - 0.001)
    assert period == pytest.approx(T - 0.5 * (0.011 - 0.002 - 4.0 * jitter))
    # Off by default: the aim stays at 2 ms whatever the jitter.
    assert next_period(state, [1.0], 1.011, T, CFG)[0] == pytest.approx(T - 0.5 * 0.009)
    with pytest.raises(ValueError, match="margin"):
        PhaseLockCfg(margin_per_jitter=-1.0)
