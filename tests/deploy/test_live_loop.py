"""The live loop's state machine, filter resets and R_safe changes (free-running, no network)."""

from __future__ import annotations

import io
import math
import subprocess
import sys

import pytest
from tests.conftest import standing_motion
from tests.deploy.test_live_sources import frame_msg

from bwm.controller import Controller, InvalidateReason
from bwm.deploy.console import ConsoleControl, parse_console_line
from bwm.deploy.loop import LiveLoop, LoopCfg, LoopMode, Pacing
from bwm.deploy.sources import FileSource, WebSocketSource

FREE = LoopCfg(pacing=Pacing.FREE_RUN, warmup_steps=0)


@pytest.fixture
def fed(small_model, plant):
    """A loop on a socket source fed by hand (no connection), and a frame feeder."""
    src = WebSocketSource(plant.robot.num_joints, port=0)
    plant.set_pose(plant.stand_qpos())
    loop = LiveLoop(Controller(small_model, 3.0), src, plant, FREE)
    seq = iter(range(10**6))

    def feed(n: int = 1) -> None:
        for _ in range(n):
            src.receive(frame_msg(next(seq)))

    yield loop, src, feed
    loop.close()


def test_file_replay_runs_from_the_first_step_to_the_end(small_model, plant, g1):
    motion = standing_motion(g1, num_frames=40)
    plant.set_pose(plant.qpos_of(motion.root_pos_w[0], motion.root_quat_w[0], motion.joint_pos[0]))
    loop = LiveLoop(Controller(small_model, 3.0), FileSource(motion), plant, FREE)
    report = loop.run()
    log = loop.log
    assert report.stop_reason == "end of the command stream"
    assert log.mode[0] == LoopMode.RUNNING and log.passed_through[0]
    assert not log.passed_through[1 : log.count].any()
    assert log.ref_index[: log.count].tolist() == list(range(log.count))
    assert report.running_steps == 39 and "transformer" in report.timings
    assert (log.period_s[: log.count] == FREE.period_s).all()  # untimed frames: no phase lock


def test_compiled_step_replays_the_same_run_without_recompiling(small_model, g1):
    import numpy as np
    from torch._dynamo.utils import counters

    from bwm.deploy.plant import SimPlant

    motion = standing_motion(g1, num_frames=30)
    runs = []
    for compile in (False, True):
        plant = SimPlant(g1)  # a fresh plant each: it keeps solver warmstarts and sensors
        plant.set_pose(
            plant.qpos_of(motion.root_pos_w[0], motion.root_quat_w[0], motion.joint_pos[0])
        )
        ctrl = Controller(small_model, 3.0, compile=compile)
        ctrl.warm_up()
        graphs = counters["stats"]["unique_graphs"]
        loop = LiveLoop(ctrl, FileSource(motion), plant, FREE)
        loop.run()
        assert counters["stats"]["unique_graphs"] == graphs
        runs.append((loop.log.m2[: loop.log.count].copy(), plant.sim.datas[0].qpos.copy()))
        loop.close()
        plant.close()
    (m2_eager, qpos_eager), (m2_compiled, qpos_compiled) = runs
    np.testing.assert_allclose(m2_compiled, m2_eager, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(qpos_compiled, qpos_eager, atol=1e-5)


def test_idle_until_lookahead_then_switch_hold_and_resume(fed):
    loop, _src, feed = fed
    feed(10)
    loop.step()
    assert loop.mode is LoopMode.IDLE
    feed(1)
    r = loop.step()
    assert loop.mode is LoopMode.RUNNING and loop.log.passed_through[r]
    for _ in range(5):
        feed()
        r = loop.step()
    assert not loop.log.passed_through[r]
    loop.source.receive('{"type": "switch"}')
    feed()
    r = loop.step()
    assert loop.log.passed_through[r] and loop.switches == 1
    assert loop.controller.last_invalidation is InvalidateReason.BEHAVIOUR_SWITCH
    modes = []
    for _ in range(20):  # the stream stops: 0.4 s > hold_timeout_s
        modes.append(loop.mode)
        loop.step()
    assert loop.mode is LoopMode.HOLD and loop.hold_events == 1
    assert loop.controller.last_invalidation is InvalidateReason.PD_HANDOFF
    for _ in range(10):  # frames again, but not yet a fresh look-ahead
        feed()
        loop.step()
        assert loop.mode is LoopMode.HOLD
    feed()
    r = loop.step()
    assert loop.mode is LoopMode.RUNNING and loop.log.passed_through[r]


def test_r_safe_takes_effect_at_the_next_step(fed):
    loop, src, feed = fed
    loop.request_r_safe(math.inf)
    feed(11)
    loop.step()
    feed()
    r = loop.step()
    assert math.isinf(loop.log.r_safe[r]) and not loop.log.fired[r]
    loop.request_r_safe(0.0)
    feed()
    r = loop.step()
    assert loop.log.r_safe[r] == 0.0 and loop.log.fired[r] and loop.log.m2[r] > 0
    src.receive('{"type": "r_safe", "value": 1e12}')
    feed()
    r = loop.step()
    assert loop.log.r_safe[r] == 1e12 and not loop.log.fired[r]
    with pytest.raises(ValueError):
        loop.request_r_safe(-1.0)


def test_console_lines_set_r_safe(fed):
    loop, _src, feed = fed
    assert [parse_console_line(s) for s in ("2.5", "r_safe 1", "inf", "x", "-1")] == [
        2.5,
        1.0,
        math.inf,
        None,
        None,
    ]
    out = io.StringIO()
    console = ConsoleControl(loop, io.StringIO("junk\n1.25\n"), out).start()
    console.join()
    feed(11)
    r = loop.step()
    assert console.applied == [1.25] and loop.log.r_safe[r] == 1.25
    assert "ignored 'junk'" in out.getvalue()


def test_deployment_modules_do_not_import_the_training_stack():
    code = (
        "import sys, bwm.deploy.loop, bwm.deploy.sources, bwm.deploy.viewer, "
        "bwm.deploy.render, bwm.deploy.console, bwm.deploy.onnx_controller, "
        "bwm.eval.peers.runtime, bwm.cli.play; "
        "bad = [m for m in sys.modules if m.startswith(('bwm.train', 'tensorboard'))]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_latency_probe_ends_at_the_pd_target_before_a_slow_physics(fed, monkeypatch):
    import time

    import numpy as np

    from bwm.deploy.human_source import LatencyProbe
    from bwm.deploy.timing import STAGES

    loop, src, feed = fed
    probe = LatencyProbe(src, loop.log)
    loop.observers.append(probe)
    physics = loop.plant.step
    monkeypatch.setattr(loop.plant, "step", lambda q: (time.sleep(0.05), physics(q)))
    for _ in range(14):
        feed()
        loop.step()
    assert loop.mode is LoopMode.RUNNING and len(probe.spans_s) == 14
    spans = np.array(probe.spans_s)
    assert (spans[:, 0] > 0).all() and (spans[:, 0] <= spans[:, 1]).all()
    assert (spans[:, 1] <= spans[:, 2]).all()  # polled before the step's PD target
    physics_s = loop.log.stage_s[:14, STAGES.index("physics")]
    assert (physics_s >= 0.05).all()
    np.testing.assert_allclose(spans[:, 3] - spans[:, 2], physics_s, rtol=0, atol=1e-9)
    assert probe.latencies_s == spans[:, 2].tolist()


def test_a_short_stall_rebuilds_the_lookahead(fed):
    loop, _src, feed = fed
    feed(11)
    loop.step()
    for _ in range(5):
        feed()
        loop.step()
    lead = loop.buffer.newest - loop.current
    assert lead == 10
    for _ in range(8):  # 0.16 s without frames: shorter than the hold timeout
        loop.step()
    assert loop.mode is LoopMode.RUNNING
    assert loop.buffer.newest - loop.current == 5  # waited at the minimum lead
    for _ in range(20):
        feed()
        loop.step()
    assert loop.buffer.newest - loop.current == 5  # stays there: no sawtooth, no extra delay
