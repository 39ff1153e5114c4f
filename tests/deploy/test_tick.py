"""Arrival ticks: the due-time decision on hand-computed cases, the wait, the sources' signal."""

from __future__ import annotations

import json
import time
from dataclasses import replace

import numpy as np
import pytest
from tests.deploy.test_live_sources import frame_msg
from tests.deploy.test_stream_guard import J, frame
from websockets.sync.client import connect

from bwm.deploy.loop import LoopCfg
from bwm.deploy.sources import WebSocketSource
from bwm.deploy.stream_process import ProcessSource, websocket_source
from bwm.deploy.tick import FrameSignal, TickCfg, arrival_due_s, wait_until_due

T = 0.02
CFG = TickCfg(min_period_s=0.015, max_period_s=0.025)  # the hand-computed cases' bounds


def due(frame_s, had_frame=True, not_before_s=None, last_s=1.0):
    return arrival_due_s(last_s, frame_s, had_frame, T, CFG, not_before_s)


def test_a_regular_stream_steps_on_each_frame():
    assert due(1.020) == pytest.approx(1.020)
    assert due(1.0195) == pytest.approx(1.0195)


def test_a_jittery_stream_steps_on_each_frame_within_the_bounds():
    assert due(1.023) == pytest.approx(1.023)  # 3 ms late: waited for
    assert due(1.017) == pytest.approx(1.017)  # 3 ms early: taken at once
    assert due(1.0249) == pytest.approx(1.0249)
    assert due(None) == pytest.approx(1.025)  # not there by 25 ms: the held command


def test_a_frame_inside_the_minimum_period_waits_for_it():
    assert due(1.005) == pytest.approx(1.015)
    assert due(0.999) == pytest.approx(1.015)  # readied during the last step, after its poll


def test_a_stalled_stream_free_runs_at_the_control_period():
    # The first step without a frame waits the longest (25 ms), later ones one period each.
    first = due(None, had_frame=True)
    second = due(None, had_frame=False, last_s=first)
    third = due(None, had_frame=False, last_s=second)
    assert (first, second, third) == pytest.approx((1.025, 1.045, 1.065))
    # A frame after a step without one is still stepped on, within 15-20 ms.
    assert due(1.012, had_frame=False) == pytest.approx(1.015)
    assert due(1.018, had_frame=False) == pytest.approx(1.018)


def test_an_overrun_moves_the_next_step_to_its_end():
    assert due(1.020, not_before_s=1.050) == pytest.approx(1.050)
    assert due(None, not_before_s=1.050) == pytest.approx(1.050)
    assert due(1.020, not_before_s=1.010) == pytest.approx(1.020)  # ended in time: no effect


def _simulate(ready_s: np.ndarray, cfg: TickCfg = CFG, horizon_s: float | None = None):
    """Steps against frames ready at `ready_s` (sorted): (due times, frames each step took)."""
    horizon_s = ready_s[-1] + 0.1 if horizon_s is None else horizon_s
    dues, took, last, k, had = [0.0], [0], 0.0, 0, False
    while last < horizon_s:
        first = ready_s[k] if k < len(ready_s) else None
        d = arrival_due_s(last, first, had, T, cfg)
        if first is not None and first > d:  # not ready by the latest due time
            first = None
            d = arrival_due_s(last, None, had, T, cfg)
        n = int(np.searchsorted(ready_s, d, side="right")) - k  # the poll takes all ready
        k += n
        dues.append(d)
        took.append(n)
        last, had = d, n > 0
    return np.array(dues), np.array(took)


def test_a_flood_of_frames_cannot_step_faster_than_the_minimum_period():
    flood = np.arange(0.0, 1.0, 0.001)  # 1,000 frames a second
    dues, took = _simulate(flood, horizon_s=1.0)
    assert np.allclose(np.diff(dues), 0.015)  # every step: the minimum period
    assert len(dues) - 1 == 67  # ceil(1.0 / 0.015)
    # 30 frames at once, 17 ms after a free-running tick (0.5), then a regular stream: the
    # burst costs one step, each later frame gets its own step when it is ready.
    burst = np.concatenate([np.full(30, 0.517), 0.517 + 0.02 * np.arange(1, 20)])
    dues, took = _simulate(burst)
    i = int(np.flatnonzero(took)[0])
    assert dues[i] == pytest.approx(0.517) and took[i] == 30
    np.testing.assert_allclose(dues[i + 1 : i + 20], burst[30:])
    assert (took[i + 1 : i + 20] == 1).all()


def test_frames_readied_at_varying_times_are_each_stepped_on_when_ready():
    # A 50 Hz stream whose readiness varies by 1.5-4 ms (a retargeter's IK): every interval
    # lies within 15-25 ms, so each frame gets a step of its own at its ready time, once the
    # loop has caught up with the stream's phase (5 ms a frame: 20 ms frames, 15 ms bound).
    rng = np.random.default_rng(0)
    ready = 1.0 + 0.02 * np.arange(200) + rng.uniform(0.0015, 0.004, 200)
    dues, took = _simulate(ready)
    stepped = dues[took > 0]
    assert (took[took > 0] == 1).all() and len(stepped) == 200
    assert stepped[0] == pytest.approx(1.015)  # 1.0 was a free-running tick: the minimum
    np.testing.assert_allclose(stepped[3:], ready[3:])
    assert (stepped[:3] - ready[:3] > 0.003).all()  # 12, 8, 3 ms: caught up


def test_the_bounds_are_checked():
    with pytest.raises(ValueError, match="min_period_s"):
        TickCfg(min_period_s=0.03, max_period_s=0.025)
    with pytest.raises(ValueError, match="tick's bounds"):
        LoopCfg(tick=replace(CFG, max_period_s=0.018))


class _Signal:
    """A source whose frame is ready at `ready_s` (None: never); counts the waits."""

    def __init__(self, ready_s):
        self.ready_s, self.calls = ready_s, 0

    def wait_frame(self, timeout_s: float) -> float | None:
        self.calls += 1
        if self.ready_s is None or self.ready_s > time.perf_counter() + timeout_s:
            time.sleep(timeout_s)
            return None
        time.sleep(max(0.0, self.ready_s - time.perf_counter()))
        return self.ready_s


def test_wait_until_due_sleeps_out_the_minimum_period_after_an_early_frame():
    now = time.perf_counter()
    signal = _Signal(now)  # ready at once, 10 ms after the last step was due
    assert isinstance(signal, FrameSignal)
    got = wait_until_due(signal, now - 0.010, True, T, CFG)
    assert got == pytest.approx(now + 0.005) and time.perf_counter() >= got
    assert signal.calls == 1


def test_wait_until_due_waits_on_the_signal_not_a_busy_loop():
    now = time.perf_counter()
    signal = _Signal(None)
    got = wait_until_due(signal, now, True, T, CFG)
    assert got == pytest.approx(now + 0.025) and time.perf_counter() >= got
    assert signal.calls <= 2  # one wait to the deadline (a second if it woke a hair early)


def test_the_socket_source_signals_frames_not_other_messages():
    src = WebSocketSource(J, port=0)
    try:
        t0 = time.perf_counter()
        assert src.wait_frame(0.02) is None and time.perf_counter() - t0 >= 0.02
        src.receive(json.dumps({"type": "switch"}))
        assert src.wait_frame(0.0) is None
        src.receive(frame_msg(0))
        src.receive(frame_msg(1))
        ready = src.wait_frame(1.0)
        poll = src.poll()
        assert poll.switch and len(poll.frames) == 2 and ready == poll.times_s[0][1]
        assert src.wait_frame(0.0) is None
    finally:
        src.close()


def test_the_process_source_keeps_what_it_waited_for_for_the_next_poll():
    src = ProcessSource(websocket_source(J, port=0))
    try:
        assert src.wait_frame(0.05) is None
        with connect(src.url) as ws:
            ws.send(json.dumps({"type": "r_safe", "value": 1.5}))
            ws.send(frame(0))
            ready = src.wait_frame(20.0)
            assert ready is not None and ready <= time.perf_counter()
            polls = [src.poll()]
            ws.send(frame(1))
            assert src.wait_frame(20.0) is not None
            polls.append(src.poll())
    finally:
        src.close()
    assert [len(p.frames) for p in polls] == [1, 1] and polls[0].r_safe == 1.5
    assert polls[0].times_s[0][1] == ready
