"""The live loop driving the simulated G1 through DDS: tracking, e-stop, the interface check."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from tests.conftest import standing_motion
from tests.deploy.dds_fixtures import bridge_thread, dds_plant, fresh_domain, wait_for

from bwm.controller import Controller
from bwm.deploy.loop import LiveLoop, LoopCfg
from bwm.deploy.plant import SimPlant
from bwm.deploy.sources import FileSource
from bwm.errors import BwmInputError
from bwm.sim.scene import SceneCfg, SceneModel


@pytest.fixture(scope="module")
def scene(g1):
    return SceneModel.build(g1, SceneCfg())


def _loop(small_model, g1, plant, seconds: float):
    motion = standing_motion(g1, num_frames=200)
    source = FileSource(motion)
    cfg = LoopCfg(max_duration_s=seconds, warmup_steps=5)
    loop = LiveLoop(Controller(small_model), source, plant, cfg)
    plant.on_fault = loop.stop
    return loop, motion


def test_loop_drives_the_bridge_at_the_robots_rate(g1, scene, small_model, one_thread):
    # The bridge shares this process's interpreter lock with the loop here, so its states can
    # pause for a first step's length: the watchdog's window is wide (its own tests are apart).
    sim = SimPlant(g1, scene)
    domain = fresh_domain()
    motion = standing_motion(g1, num_frames=200)
    sim.start_on(motion)
    with bridge_thread(sim, domain_id=domain, gantry_s=60.0) as bridge:
        plant = dds_plant(g1, scene, domain, stale_ms=3000.0, overrun_ticks=1000)
        try:
            plant.wait_for_state()
            plant.align_heading(motion.root_quat_w[0])
            loop, _ = _loop(small_model, g1, plant, 1.0)
            report = loop.run()
            loop.close()
        finally:
            plant.close()
        wait_for(lambda: bridge.stats.commands >= plant.commands_sent, 2.0)  # the last in flight
        stats = dataclasses.replace(bridge.stats)
    sim.close()
    assert plant.fault is None, plant.fault
    assert report.running_steps >= 20
    # Every policy step wrote its command, and the held one answered the states in between.
    assert plant.commands_sent > report.steps
    assert stats.commands == plant.commands_sent and stats.crc_errors == 0
    assert len(plant.latency_ms) == report.steps
    # The robot's joints followed the (clipped) policy targets: the last command was applied.
    np.testing.assert_allclose(bridge.robot.command.q, plant._target, atol=1e-6)
    assert np.all(bridge.robot.command.kp > 0)


def test_estop_damps_and_stops_the_loop(g1, scene, small_model, one_thread):
    sim = SimPlant(g1, scene)
    sim.set_pose(sim.stand_qpos())
    domain = fresh_domain()
    with bridge_thread(sim, domain_id=domain, gantry_s=60.0) as bridge:
        plant = dds_plant(g1, scene, domain, stale_ms=3000.0, overrun_ticks=1000)
        try:
            plant.wait_for_state()
            loop, _ = _loop(small_model, g1, plant, 5.0)
            import threading

            threading.Timer(0.4, plant.estop, args=("keyboard",)).start()
            report = loop.run()
            loop.close()
            import time

            time.sleep(0.05)
        finally:
            plant.close()
        last = bridge.robot.command
    sim.close()
    assert report.stop_reason == "emergency stop (keyboard)"
    assert report.steps < 5.0 * 50 / 2  # stopped long before the 5 s
    assert np.all(last.kp == 0) and np.all(last.kd > 0) and np.all(last.tau == 0)


def test_interface_mismatch_is_refused_before_any_command(g1, small_model, checkpoint_path):
    from bwm.cli.deploy import _check_interface

    _check_interface(checkpoint_path, small_model, g1, 10)  # the G1's layout: fine
    bad = dataclasses.replace(small_model.cfg, state_dim=60)

    class Net:
        cfg = bad

    with pytest.raises(BwmInputError, match="state_dim 60"):
        _check_interface(checkpoint_path, Net(), g1, 10)
    other = dataclasses.replace(g1, joint_names=tuple(reversed(g1.joint_names)))
    with pytest.raises(BwmInputError, match="Unitree's order"):
        _check_interface(checkpoint_path, small_model, other, 10)


def test_keyboard_sets_r_safe_and_stop_is_the_estop():
    import io

    from bwm.cli.deploy import _Keyboard

    calls = []

    class Plant:
        def estop(self, source):
            calls.append(("estop", source))

    class Loop:
        def request_r_safe(self, value):
            calls.append(("r_safe", value))

    keys = _Keyboard(Plant(), Loop(), io.StringIO("2.5\nhello\nstop\n3.0\n"))
    keys.thread.join(5.0)
    assert calls == [("r_safe", 2.5), ("estop", "keyboard")]  # nothing read after the stop


def test_websocket_estop_needs_the_token_then_stops():
    import json

    from websockets.sync.client import connect

    from bwm.deploy.dds.estop import EstopServer, is_estop

    assert is_estop('{"type": "estop"}') and not is_estop('{"type": "frame"}')
    assert not is_estop("not json") and not is_estop(b'{"type": "estop"}')
    stops = []
    server = EstopServer(stops.append, "127.0.0.1", 0, token="secret")
    try:
        url = f"ws://127.0.0.1:{server.port}"
        with connect(url) as ws:  # no greeting: the stop is not taken
            ws.send('{"type": "estop"}')
        with connect(url) as ws:
            ws.send(json.dumps({"type": "hello", "token": "secret"}))
            ws.send(json.dumps({"type": "r_safe", "value": 1.0}))  # ignored
            ws.send(json.dumps({"type": "estop"}))
            assert json.loads(ws.recv(timeout=5.0)) == {"type": "estop", "ok": True}
    finally:
        server.close()
    assert stops == ["WebSocket"]
    with pytest.raises(ValueError, match="without a token"):
        EstopServer(stops.append, "0.0.0.0", 0, token=None)
