"""A second process drives the loop over the network: frames, garbage, a pause, a switch.

The loop runs in real time (it sleeps to 50 Hz); the sender is a plain Python process using the
`websockets` client, as a VR rig or planner would.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from bwm.controller import Controller
from bwm.deploy.loop import LiveLoop, LoopCfg, LoopMode
from bwm.deploy.sources import WebSocketSource
from bwm.deploy.tick import TickCfg, TickMode

SENDER = textwrap.dedent(
    """
    import json, math, sys, time
    from websockets.sync.client import connect

    url, height = sys.argv[1], float(sys.argv[3])
    joints = [float(x) for x in sys.argv[2].split(",")]
    seq = 0
    def frame(s):
        return json.dumps({"type": "frame", "seq": s, "root_pos": [0.0, 0.0, height],
                           "root_quat": [1.0, 0.0, 0.0, 0.0], "joint_pos": joints})
    with connect(url) as ws:
        tick = time.perf_counter()
        def frames(n):
            global seq, tick
            for _ in range(n):
                ws.send(frame(seq)); seq += 1
                tick += 0.02
                time.sleep(max(0.0, tick - time.perf_counter()))
        frames(100)
        for bad in ["{not json", "[1, 2]", '{"type": "dance"}', frame(5),
                    json.dumps({"type": "frame", "seq": 1000, "root_pos": [0, 0]}),
                    frame(1001).replace("[1.0, 0.0, 0.0, 0.0]", "[NaN, 0.0, 0.0, 0.0]")]:
            ws.send(bad)
        ws.send(b"binary")
        frames(25)
        time.sleep(0.8)
        tick = time.perf_counter()
        frames(40)
        ws.send(json.dumps({"type": "switch"}))
        frames(40)
        ws.send(json.dumps({"type": "r_safe", "value": 1.5}))
        frames(25)
    """
)
GARBAGE = {
    "json": 1,
    "not_object": 1,
    "type": 1,
    "out_of_order": 1,
    "bad_root_pos": 1,
    "non_finite": 1,
    "binary": 1,
}


def _runs(mask: np.ndarray, value) -> list[tuple[int, int]]:
    """(start, length) of the runs of `value` in `mask`."""
    out, start = [], None
    for i, v in enumerate([*mask.tolist(), None]):
        if v == value and start is None:
            start = i
        elif v != value and start is not None:
            out.append((start, i - start))
            start = None
    return out


@pytest.mark.parametrize("tick", [TickMode.ARRIVAL, TickMode.PHASE])
def test_second_process_frames_garbage_pause_switch(tick, small_model, plant, g1, one_thread):
    src = WebSocketSource(g1.num_joints, port=0)
    plant.set_pose(plant.stand_qpos())
    cfg = LoopCfg(max_duration_s=7.5, tick=TickCfg(mode=tick))
    loop = LiveLoop(Controller(small_model, 3.0), src, plant, cfg)
    joints = ",".join(f"{x:.4f}" for x in g1.default_joint_pos_rad)
    args = [sys.executable, "-c", SENDER, src.url, joints, str(g1.default_root_height_m)]
    sender = subprocess.Popen(args)
    try:
        report = loop.run()
    finally:
        loop.close()
        assert sender.wait(timeout=30) == 0
    print(report.text())
    log, n = loop.log, loop.log.count
    mode, passed = log.mode[:n], log.passed_through[:n]
    # It kept its rate: every step starts on its tick (ticks move with the stream, so they are
    # summed from the logged periods), an overrun skips the ticks it missed (phase lock) or
    # moves the next step to its end (arrival ticks) instead of bursting through them, so the
    # steps' periods plus the skipped ticks fill the run. The overrun bound is loose because a
    # shared CI core preempts; benchmarks measure, tests don't.
    assert report.tick == tick.value
    ticks_s = log.period_s[: n - 1].sum() + report.skipped_ticks * cfg.period_s
    assert abs(ticks_s - 7.5) <= 2 * cfg.period_s, report.text()
    assert report.overruns_after_warmup <= 0.1 * n, report.text()
    # The tick follows the sender, each period within its bounds (15-25 ms); with arrival
    # ticks, a period after an overrun is longer (the next step waited for its end).
    periods, late = log.period_s[: n - 1], log.overrun[: n - 1]
    if tick is TickMode.PHASE:
        lo, hi = cfg.period_s - cfg.phase_lock.max_slew_s, cfg.period_s + cfg.phase_lock.max_slew_s
    else:
        lo, hi = cfg.tick.min_period_s, cfg.tick.max_period_s
        periods = periods[~late]
    # Periods are differences of clock readings of about 1e4 s, each rounded to ~1e-12 s.
    assert periods.min() >= lo - 1e-9 and periods.max() <= hi + 1e-9
    # Garbage rejected and counted by reason, nothing else lost.
    assert src.stats.rejected == GARBAGE
    assert src.stats.accepted == 100 + 25 + 40 + 1 + 40 + 1 + 25
    # The pause: one hold in the middle (0.8 s minus the 0.25 s timeout, plus the fresh look-ahead)
    # and one at the end when the sender is done.
    holds = _runs(mode, LoopMode.HOLD)
    assert report.hold_events == 2 and len(holds) == 2
    assert 25 <= holds[0][1] <= 45, holds
    # Pass-through (G_{t-1} discarded): the first step, leaving the hold, and the switch.
    running_passed = np.flatnonzero(passed & (mode == LoopMode.RUNNING))
    assert len(running_passed) == 3 and report.switches == 1
    first, resume, switch = running_passed.tolist()
    assert mode[first - 1] == LoopMode.IDLE and mode[resume - 1] == LoopMode.HOLD
    assert mode[switch - 1] == LoopMode.RUNNING and 20 <= switch - resume <= 35
    # R_safe by message: from the next step on.
    r = log.r_safe[:n]
    change = int(np.flatnonzero(r == 1.5)[0])
    assert (r[:change] == 3.0).all() and (r[change:] == 1.5).all()
    assert 30 <= change - switch <= 45
