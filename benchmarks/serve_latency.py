"""Serve latency for `benchmarks/retarget.py --serve-s`: `bwm serve --source human` as it runs.

The stream in its own process (retargeting there), the live loop with an untrained network
(timing needs no skill), a client in its own process streaming the capture at 50 Hz; per
frame, arrival to queued, to polled, to the PD target of the first step with it in the
reference window, and to that step's end, per tick mode and step runtime.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from bwm.report import markdown_table
from bwm.retarget.config import default_config
from bwm.retarget.ik import Retargeter
from bwm.robots import get_robot


def _at_50hz(human) -> np.ndarray:
    """The capture's keypoints linearly interpolated to 50 Hz, (T', K, 3)."""
    kp = human.keypoints_w
    t_in = np.arange(len(kp)) / human.fps
    t_out = np.arange(0.0, t_in[-1], 0.02)
    flat = kp.reshape(len(kp), -1)
    cols = [np.interp(t_out, t_in, flat[:, c]) for c in range(flat.shape[1])]
    return np.stack(cols, axis=1).reshape(len(t_out), *kp.shape[1:])


TICKS = ("arrival", "phase", "clock")
"""Tick modes the serve latency runs compare (`bwm.deploy.tick.TickMode` values)."""


RUNTIMES = ("torch", "onnx")
"""What runs the policy step (`bwm serve --runtime`)."""


def serve_latency(
    human,
    height_m: float,
    seconds: float,
    ticks=TICKS,
    runtimes=RUNTIMES,
    preset: str = "cpu-small",
    loop_cpu: int | None = None,
    rt_priority: int | None = None,
) -> dict:
    """`bwm serve --source human` in-process, streamed the capture as human frames and, as the
    baseline, as the robot frames it retargets to: milliseconds from a frame's arrival to the
    PD target of the control step that first has it in the reference window, and to its end;
    one run per tick, stream and runtime (the runtimes alternated). With `loop_cpu` the loop
    runs pinned to that core (and under SCHED_FIFO at `rt_priority`), the stream process and
    the client on the other cores, as `bwm serve --cpu --rt-priority` runs them."""
    import torch

    from bwm.deploy.export import export_onnx
    from bwm.model import BehaviorWorldModel
    from bwm.model.config import MODEL_PRESETS
    from bwm.retarget.skeleton import ALL_KEYPOINTS

    torch.set_num_threads(1)
    torch.manual_seed(0)
    model = BehaviorWorldModel(MODEL_PRESETS[preset]()).eval()  # timing needs no skill
    robot = get_robot("g1")
    frames = _ping_pong(_at_50hz(human), int(seconds * 50))
    rt = Retargeter(robot, default_config(), human_height_m=height_m, fps=50.0)
    rm = rt.rm
    human_msgs, robot_msgs = [], []
    for i, kp in enumerate(frames):
        human_msgs.append(
            {
                "type": "human_frame",
                "seq": i,
                "t": i * 0.02,
                "joints": list(ALL_KEYPOINTS),
                "positions": [None if np.isnan(p).any() else p.tolist() for p in kp],
            }
        )
        q = rt.step(kp, i * 0.02).qpos
        robot_msgs.append({"type": "frame", "seq": i, "root_pos": q[:3].tolist(),
                           "root_quat": q[3:7].tolist(),
                           "joint_pos": q[rm.joint_qpos_adr].tolist()})  # fmt: skip
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        onnx = export_onnx(model, Path(tmp) / "step.onnx", {}) if "onnx" in runtimes else None
        for tick in ticks:
            for kind, msgs in (("human", human_msgs), ("robot", robot_msgs)):
                for runtime in runtimes:
                    step = _controller(model, onnx if runtime == "onnx" else None)
                    run = _serve_run(
                        robot, height_m, msgs, seconds, tick, step, loop_cpu, rt_priority
                    )
                    runs[f"{kind} frames, {tick} tick, {runtime}"] = run
    return runs


def _controller(model, onnx: Path | None):
    """The torch controller, or the exported step under ONNX Runtime (`onnx`), warmed up."""
    from bwm.controller import Controller
    from bwm.deploy.onnx_controller import OnnxController

    ctrl = Controller(model, 3.0) if onnx is None else OnnxController(onnx, 3.0, threads=1)
    ctrl.warm_up()
    return ctrl


def _ping_pong(frames: np.ndarray, n: int) -> np.ndarray:
    """`n` frames going forwards and backwards through `frames` (no jump at the ends)."""
    period = 2 * (len(frames) - 1)
    i = np.arange(n) % period
    return frames[np.where(i < len(frames), i, period - i)]


CLIENT = """
import sys, time
from websockets.sync.client import connect
url, path, hz = sys.argv[1], sys.argv[2], float(sys.argv[3])
lines = open(path).read().splitlines()
with connect(url) as ws:
    start = time.perf_counter()
    for i, line in enumerate(lines):
        ws.send(line)
        time.sleep(max(0.0, start + (i + 1) / hz - time.perf_counter()))
"""
"""The streaming client: its own process, as a rig is, sending one message per 1 / hz."""

CLIENT_HZ = 50.25
"""The client's clock runs 0.5 % fast against the loop's, as an unsynchronised rig's may (less):
its phase against the tick sweeps the whole 20 ms every 4 s, so a run sees every phase."""


def _serve_run(
    robot,
    height_m: float,
    messages: list[dict],
    seconds: float,
    tick: str,
    controller,
    loop_cpu: int | None,
    rt_priority: int | None,
) -> dict:
    import json
    import os
    import subprocess
    import sys

    from bwm.deploy.cores import available_cores, other_cores, pin_loop, unpin
    from bwm.deploy.human_source import LatencyProbe
    from bwm.deploy.loop import LiveLoop, LoopCfg
    from bwm.deploy.plant import SimPlant
    from bwm.deploy.stream_process import ProcessSource, human_source
    from bwm.deploy.tick import TickCfg, TickMode

    plant = SimPlant(robot)
    plant.set_pose(plant.stand_qpos())
    others = other_cores(loop_cpu)
    build = human_source(robot.name, human_height_m=height_m, port=0)
    source = ProcessSource(build, cpus=others)
    cfg = LoopCfg(max_duration_s=seconds, tick=TickCfg(mode=TickMode(tick)))
    loop = LiveLoop(controller, source, plant, cfg)
    probe = LatencyProbe(source, loop.log)
    loop.observers.append(probe)
    assert loop.tick_mode.value == tick

    with tempfile.TemporaryDirectory() as tmp:
        lines = Path(tmp) / "messages.jsonl"
        lines.write_text("".join(json.dumps(m) + "\n" for m in messages))
        argv = [sys.executable, "-c", CLIENT, source.url, str(lines), str(CLIENT_HZ)]
        pin_client = None if others is None else (lambda: os.sched_setaffinity(0, others))
        client = subprocess.Popen(argv, preexec_fn=pin_client)
        cores = available_cores()
        pin_loop(loop_cpu, rt_priority)
        try:
            report = loop.run()
        finally:
            unpin(cores)
        client.wait(timeout=30)
    loop.close()
    plant.close()
    spans_ms = 1e3 * np.array(probe.spans_s[50:])  # after the loop's warm-up
    lat_ms, end_ms = spans_ms[:, 2], spans_ms[:, 3]
    period_ms = 1e3 * loop.log.period_s[cfg.warmup_steps : loop.log.count]
    return {
        "periods_ms": f"{period_ms.min():.1f}-{period_ms.max():.1f}",
        "frames": len(lat_ms),
        "p50_ms": np.median(lat_ms),
        "p99_ms": np.percentile(lat_ms, 99),
        "end_p50_ms": np.median(end_ms),
        "end_p99_ms": np.percentile(end_ms, 99),
        "queued_p50_ms": np.median(spans_ms[:, 0]),
        "queued_p99_ms": np.percentile(spans_ms[:, 0], 99),
        "polled_p50_ms": np.median(spans_ms[:, 1]),
        "polled_p99_ms": np.percentile(spans_ms[:, 1], 99),
        "rejected": dict(source.stats.rejected),
        "overruns": report.overruns_after_warmup,
    }


def print_serve(lat: dict, ticks, runtimes) -> None:
    """The runs of `serve_latency` as a table, and the human / robot ratios."""
    header = [
        "stream, tick, step runtime",
        "frames",
        "to queued p50 / p99 (ms)",
        "to polled p50 / p99 (ms)",
        "to PD target p50 (ms)",
        "to PD target p99 (ms)",
        "to step end p50 / p99 (ms)",
        "periods (ms)",
        "rejected",
        "loop overruns",
    ]
    rows = [
        [
            kind,
            r["frames"],
            f"{r['queued_p50_ms']:.1f} / {r['queued_p99_ms']:.1f}",
            f"{r['polled_p50_ms']:.1f} / {r['polled_p99_ms']:.1f}",
            f"{r['p50_ms']:.1f}",
            f"{r['p99_ms']:.1f}",
            f"{r['end_p50_ms']:.1f} / {r['end_p99_ms']:.1f}",
            r["periods_ms"],
            r["rejected"] or "none",
            r["overruns"],
        ]
        for kind, r in lat.items()
    ]
    print(markdown_table(header, rows))
    print("to PD target: arrival to the PD target of the first step with the frame in its window")
    print("(the 20 ms goal's quantity); to step end: the same step's end, after its physics")
    for tick in ticks:
        for rt in runtimes:
            human, robot = (
                lat[f"human frames, {tick} tick, {rt}"],
                lat[f"robot frames, {tick} tick, {rt}"],
            )
            ratio = human["p50_ms"] / robot["p50_ms"]
            print(f"human / robot frames, {tick} tick, {rt}, to PD target p50: {ratio:.2f}")
