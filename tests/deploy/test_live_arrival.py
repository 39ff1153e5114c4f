"""Arrival ticks in the loop: on a simulated clock, hand-computed schedules (a regular stream,
a flood, a stall, an overrun); over a real socket, a flood of frames or of garbage cannot
drive it faster than its bounds."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import bwm.deploy.loop as loop_module
import bwm.deploy.tick as tick_module
from bwm.controller import Controller
from bwm.deploy.guard import StreamLimits
from bwm.deploy.loop import LiveLoop, LoopCfg, LoopMode, Pacing
from bwm.deploy.sources import Frame, Poll, SourceStats
from bwm.deploy.stream_process import ProcessSource, websocket_source
from bwm.deploy.tick import TickCfg, TickMode

ARRIVAL = TickCfg(mode=TickMode.ARRIVAL, min_period_s=0.015, max_period_s=0.025)

FLOOD = textwrap.dedent(
    """
    import json, sys, time
    from websockets.sync.client import connect

    url, seconds, valid = sys.argv[1], float(sys.argv[2]), sys.argv[3] == "1"
    joints = [0.0] * 29
    with connect(url) as ws:
        start, seq = time.perf_counter(), 0
        while time.perf_counter() - start < seconds:  # about 1,000 messages a second
            if valid:
                ws.send(json.dumps({"type": "frame", "seq": seq, "root_pos": [0, 0, 0.79],
                                    "root_quat": [1, 0, 0, 0], "joint_pos": joints}))
            else:
                ws.send('{"type": "frame", "seq": -1}')
            seq += 1
            time.sleep(0.001)
    """
)


def _flood(source, small_model, plant, seconds: float, valid: bool) -> LiveLoop:
    plant.set_pose(plant.stand_qpos())
    cfg = LoopCfg(max_duration_s=seconds + 0.5, warmup_steps=0, tick=ARRIVAL)
    loop = LiveLoop(Controller(small_model, 3.0), source, plant, cfg)
    assert loop.tick_mode is TickMode.ARRIVAL
    argv = [sys.executable, "-c", FLOOD, source.url, str(seconds), "1" if valid else "0"]
    client = subprocess.Popen(argv)
    try:
        loop.run()
    finally:
        loop.close()
        assert client.wait(timeout=30) == 0
    return loop


def test_a_flood_of_frames_over_the_socket_steps_no_faster_than_the_minimum_period(
    small_model, plant, g1, one_thread
):
    limits = StreamLimits(rate_hz=1e6, burst=10**6)  # let all 1,000 frames a second through
    source = ProcessSource(websocket_source(g1.num_joints, port=0, limits=limits))
    loop = _flood(source, small_model, plant, 1.5, valid=True)
    log, n, tick = loop.log, loop.log.count, loop.cfg.tick
    periods, late = log.period_s[: n - 1], log.overrun[: n - 1]
    print(f"{source.stats.accepted} frames, {n} steps, ms between due times:", 1e3 * periods)
    assert source.stats.accepted > 3 * n  # a flood: several frames a step
    # Due times are never closer than the minimum period, whatever arrives (a flood of 1,000
    # frames a second would otherwise step 1,000 times a second)...
    assert periods.min() >= tick.min_period_s - 1e-9
    assert n <= loop.cfg.max_duration_s / tick.min_period_s + 2
    # ...and the flood drives them to it: with a frame waiting, a step is due exactly the
    # minimum period after the last, unless that one overran (the next then waits for its
    # end; on a starved core most steps do).
    assert np.isclose(periods[~late], tick.min_period_s, rtol=0, atol=1e-9).any()


def test_a_flood_of_garbage_leaves_the_loop_free_running(small_model, plant, g1, one_thread):
    source = ProcessSource(websocket_source(g1.num_joints, port=0))
    loop = _flood(source, small_model, plant, 1.0, valid=False)
    log, n = loop.log, loop.log.count
    print(f"{source.stats.num_rejected} dropped, {n} steps")
    assert source.stats.num_rejected > 3 * n and source.stats.accepted == 0
    assert (log.mode[:n] == LoopMode.IDLE).all()
    # Counter batches wake the loop's wait, but only a frame ends it: every step one control
    # period after the last (a step that overran moves the next to its end, later).
    periods, late = log.period_s[: n - 1], log.overrun[: n - 1]
    assert np.allclose(periods[~late], loop.cfg.period_s, rtol=0, atol=1e-9)
    assert (periods[late] > loop.cfg.period_s).all()
    assert n <= loop.cfg.max_duration_s / loop.cfg.period_s + 2


class FakeTime:
    """A simulated `time` module: `sleep` advances it, each `perf_counter` read by 0.1 ms (the
    loop's own work), `slow` adds more to the next step."""

    def __init__(self) -> None:
        self.now = 100.0

    def perf_counter(self) -> float:
        self.now += 1e-4
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += max(0.0, seconds)


class ScheduledSource:
    """A streaming source whose frames become ready at given (simulated) times."""

    can_see_ahead = False

    def __init__(self, clock: FakeTime, ready_s, frame: Frame, slow_poll: dict | None = None):
        self.clock, self.ready_s, self.frame = clock, np.asarray(ready_s, float), frame
        self.next, self.polls, self.slow_poll = 0, 0, slow_poll or {}
        self.stats = SourceStats()

    def wait_frame(self, timeout_s: float) -> float | None:
        if self.next >= len(self.ready_s):
            self.clock.sleep(timeout_s)
            return None
        ready = self.ready_s[self.next]
        if ready > self.clock.now + timeout_s:
            self.clock.sleep(timeout_s)
            return None
        self.clock.now = max(self.clock.now, ready)
        return float(ready)

    def poll(self) -> Poll:
        self.polls += 1
        self.clock.sleep(self.slow_poll.get(self.polls, 0.0))  # a step that takes long
        stop = int(np.searchsorted(self.ready_s, self.clock.now, side="right"))
        ready = self.ready_s[self.next : stop]
        self.next = max(self.next, stop)
        self.stats.accepted += len(ready)
        return Poll(frames=[self.frame] * len(ready), times_s=[(r, r) for r in ready])

    def close(self) -> None:
        pass


@pytest.fixture
def simulated(monkeypatch, small_model, plant):
    """`run(ready_s, seconds, slow_poll)`: the loop on a simulated clock; (loop, t0)."""
    clock = FakeTime()
    monkeypatch.setattr(loop_module, "time", clock)
    monkeypatch.setattr(tick_module, "time", clock)
    plant.set_pose(plant.stand_qpos())
    g1 = plant.robot
    frame = Frame(np.array([0.0, 0.0, g1.default_root_height_m]), np.array([1.0, 0, 0, 0]),
                  np.asarray(g1.default_joint_pos_rad, float))  # fmt: skip

    def run(ready_after_s, seconds: float, slow_poll: dict | None = None):
        t0 = clock.now
        source = ScheduledSource(clock, t0 + np.asarray(ready_after_s), frame, slow_poll)
        cfg = LoopCfg(max_duration_s=seconds, warmup_steps=0, pacing=Pacing.REALTIME, tick=ARRIVAL)
        loop = LiveLoop(Controller(small_model, 3.0), source, plant, cfg)
        assert loop.tick_mode is TickMode.ARRIVAL
        loop.run()
        loop.close()
        return loop, t0

    return run


def _due_after_s(loop: LiveLoop, t0: float) -> np.ndarray:
    """When each step was due, after the run's start (the first step: at the start)."""
    n = loop.log.count
    return np.concatenate([[0.0], np.cumsum(loop.log.period_s[: n - 1])]) + (loop._t0 - t0)


def test_a_regular_stream_is_stepped_on_each_frame_when_it_is_ready(simulated):
    # Frames every 20 ms from 7 ms after the start: the first waits for the minimum period
    # after the first step (at 15 ms), the loop catches up 5 ms a frame, then steps on each.
    ready = 0.007 + 0.02 * np.arange(60)
    loop, t0 = simulated(ready, 1.0)
    due = _due_after_s(loop, t0)
    np.testing.assert_allclose(due[1:3], [0.0151, 0.0301], atol=2e-4)
    k = int(np.argmin(np.abs(due - ready[2])))  # from the third frame on: due when ready
    np.testing.assert_allclose(due[k : k + 40], ready[2:42], rtol=0, atol=1e-9)
    assert loop.overruns == 0


def test_a_flood_steps_every_minimum_period_and_a_stall_free_runs(simulated):
    # 1,000 frames a second for 0.5 s, then none: 15 ms steps, one of 25 ms, then 20 ms ones.
    loop, _ = simulated(np.arange(0.0, 0.5, 0.001), 1.0)
    periods = loop.log.period_s[: loop.log.count - 1]
    flood = np.flatnonzero(~np.isclose(periods, 0.015, rtol=0, atol=1e-9))[0]
    assert 0.5 / 0.015 - 1 <= flood <= 0.5 / 0.015 + 1  # every step of the flood: 15 ms
    assert periods[flood] == pytest.approx(0.025)  # the first without a frame waits longest
    np.testing.assert_allclose(periods[flood + 1 :], 0.02, rtol=0, atol=1e-9)
    assert loop.overruns == 0 and loop.skipped_ticks == 0


def test_an_overrun_is_counted_once_and_the_next_step_follows_its_end(simulated):
    # A 50 Hz stream; the 20th poll takes 50 ms: that step overruns, the next is due at its
    # end with the frames that came meanwhile, later ones on their frames again.
    ready = 0.0185 + 0.02 * np.arange(50)
    loop, _ = simulated(ready, 1.0, slow_poll={20: 0.05})
    log, n = loop.log, loop.log.count
    assert loop.overruns == 1 and np.flatnonzero(log.overrun[:n]).tolist() == [19]
    assert log.compute_s[19] > 0.05  # the next step is due at its end:
    assert log.period_s[19] == pytest.approx(log.wake_late_s[19] + log.compute_s[19], abs=1e-9)
    assert log.wake_late_s[20] < 1e-3  # (begun at once), and nothing after it overran
    assert (log.period_s[: n - 1] >= 0.015 - 1e-9).all()
    assert loop.report(1.0).skipped_ticks == 0
