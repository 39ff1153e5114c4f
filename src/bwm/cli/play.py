"""`bwm play` and `bwm serve`: the deployed policy live against MuJoCo at 50 Hz (sim-to-sim)."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from bwm.errors import BwmInputError
from bwm.filter import R_SAFE


@dataclass(frozen=True, kw_only=True)
class LiveOptions:
    """What `bwm play` and `bwm serve` share: the policy's radius, the robot, the loop's budget."""

    r_safe: float = R_SAFE
    """Initial safety radius (type a number while running to change it; inf: filter off)."""
    robot: str = "g1"
    """Robot the policy drives."""
    duration_s: float | None = None
    """Stop after this many seconds (default: the end of the motion, or Ctrl-C)."""
    lookahead_frames: int = 10
    """Frames between the newest received (or replayed) frame and the one the robot plays."""
    threads: int = 1
    """Torch threads (1: the one-core deployment budget)."""
    cpu: int | None = None
    """Pin the loop to this CPU core (default: let the OS schedule it); `bwm serve`'s stream
    process then runs on the other cores, so its IK never waits for a step."""
    rt_priority: int | None = None
    """Run the loop under SCHED_FIFO at this priority (1-99; needs root), so other work on the
    machine cannot preempt it (default: normal scheduling)."""
    compile: bool = False
    """Compile the step with torch.compile before the loop starts (about 25% less time per
    step on a CPU; the first compile takes 20-45 s)."""
    runtime: Literal["torch", "onnx"] = "torch"
    """What runs the step: "torch" (`bwm.controller.Controller`), or "onnx", the exported
    step (`bwm export`) under ONNX Runtime (`bwm.deploy.onnx_controller`; `threads` intra-op
    threads), exported from the checkpoint on first use and cached in $BWM_CACHE/onnx
    (default ~/.cache/bwm/onnx) unless `onnx` names the file."""
    onnx: Path | None = None
    """With `--runtime onnx`: run this file written by `bwm export CKPT` instead of exporting."""

    def __post_init__(self) -> None:
        if self.threads < 1 or self.lookahead_frames < 0:
            raise ValueError("threads must be >= 1 and lookahead_frames >= 0")
        if self.runtime == "onnx" and self.compile:
            raise ValueError("--compile is for the torch runtime; --runtime onnx runs the export")
        if self.onnx is not None and self.runtime != "onnx":
            raise ValueError("--onnx needs --runtime onnx")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ValueError(f"duration_s must be positive, not {self.duration_s}")
        if self.rt_priority is not None and not 1 <= self.rt_priority <= 99:
            raise ValueError(f"rt_priority must be in 1..99, not {self.rt_priority}")


Live = Annotated[LiveOptions, tyro.conf.OmitArgPrefixes]
"""The shared options as flat flags (`--r-safe`, `--duration-s`, ...)."""


def _check_cpu(cpu: int | None) -> None:
    """Refuse a core the loop cannot be pinned to, before anything is loaded or started."""
    from bwm.deploy.cores import check_core

    if cpu is not None:
        try:
            check_core(cpu)
        except ValueError as exc:
            raise BwmInputError("--cpu", str(exc), "name an available core or drop --cpu") from None


def _pin(cpu: int | None, rt_priority: int | None) -> None:
    """Optional one-core pinning and real-time (SCHED_FIFO) priority, as a robot PC runs it."""
    from bwm.deploy.cores import pin_loop

    try:
        pin_loop(cpu, rt_priority)
    except PermissionError as exc:
        raise BwmInputError("--rt-priority", str(exc), "run as root or drop it") from None


def _setup(checkpoint: Path, live: LiveOptions):
    from bwm.deploy.plant import SimPlant

    _check_cpu(live.cpu)
    # The scene the policy trained in (its control period, friction, box slots), not defaults.
    plant = SimPlant.trained(checkpoint, live.robot)
    return load_controller(checkpoint, live, plant.robot, plant.control_dt_s), plant


def load_controller(checkpoint: Path, live: LiveOptions, robot, control_dt_s: float):
    """The step `live` asks for (torch or ONNX), for a policy trained at `control_dt_s`.

    Raises:
        BwmInputError: The policy steps at another rate than the live loop.
    """
    import torch

    from bwm.controller import Controller
    from bwm.deploy.checkpoint import load_bwm
    from bwm.deploy.loop import LoopCfg

    loop_hz = LoopCfg().control_hz
    if abs(control_dt_s * loop_hz - 1.0) > 1e-9:
        raise BwmInputError(
            checkpoint,
            f"its policy steps at {1 / control_dt_s:g} Hz, the live loop at {loop_hz:g} Hz",
            "play a checkpoint trained at the loop's control rate",
        )
    # One core for the whole loop: intra-op threads only add scheduling jitter at batch 1.
    torch.set_num_threads(live.threads)
    model = load_bwm(checkpoint)
    if live.runtime == "onnx":
        return _onnx_controller(checkpoint, model, live, robot)
    controller = Controller(model, live.r_safe, compile=live.compile)
    if live.compile:
        print("compiling the step (20-45 s the first time, cached after)", flush=True)
        controller.warm_up()
    return controller


def _onnx_controller(checkpoint: Path, model, live: LiveOptions, robot):
    """The step under ONNX Runtime: `live.onnx`, or the cached export, checked against the model.

    A given file that computes another step is refused; a cached one is written again.
    """
    from bwm.deploy.export import cached_export
    from bwm.deploy.onnx_controller import OnnxController

    def matches(controller: OnnxController) -> bool:
        same = controller.metadata.get("joint_names") == list(robot.joint_names)
        return same and controller.action_gap(model) < 1e-4

    if live.onnx is not None:
        controller = OnnxController(live.onnx, live.r_safe, threads=live.threads)
        if not matches(controller):
            raise BwmInputError(
                live.onnx,
                f"does not compute the step of {checkpoint} (other joints or weights)",
                f"export it with `bwm export {checkpoint} --onnx FILE`",
            )
    else:
        meta = {"r_safe_default": R_SAFE, "joint_names": list(robot.joint_names)}
        path = cached_export(model, checkpoint, meta)
        controller = OnnxController(path, live.r_safe, threads=live.threads)
        if not matches(controller):  # a stale cache entry (an older exporter): export again
            path.unlink()
            path = cached_export(model, checkpoint, meta)
            controller = OnnxController(path, live.r_safe, threads=live.threads)
            if not matches(controller):
                raise RuntimeError(f"the ONNX export of {checkpoint} does not compute its step")
    controller.warm_up()
    return controller


def _loop_cfg(live: LiveOptions):
    from bwm.deploy.loop import LoopCfg
    from bwm.deploy.window import WindowCfg

    return LoopCfg(
        max_duration_s=live.duration_s, window=WindowCfg(lookahead_frames=live.lookahead_frames)
    )


class _ModeAnnouncer:
    """Prints each mode change (the hold when a stream stops, and the resume)."""

    def __init__(self, policy_waits: bool = False) -> None:
        self.mode, self.policy_waits = None, policy_waits

    def __call__(self, snap) -> None:
        if snap.mode != self.mode:
            self.mode = snap.mode
            what = {
                "idle": "waiting for the first frames",
                "running": "policy running",
                "hold": "stream stopped: holding the stand"
                + (" with the policy" if self.policy_waits else " on direct PD"),
                "stopped": "stopped",
            }[snap.mode.name.lower()]
            print(f"[{snap.time_s:7.2f} s] {snap.mode.name.lower()}: {what}", flush=True)


def _run(loop, viewer_port: int | None, host: str) -> None:
    from bwm.deploy.console import ConsoleControl

    loop.observers.append(_ModeAnnouncer(loop.standing is not None))
    viewer = None
    if viewer_port is not None:
        from bwm.deploy.viewer import LiveViewer, ViewerCfg

        viewer = LiveViewer(loop, ViewerCfg(host=host, port=viewer_port)).start()
        print(f"viewer: {viewer.url}")
    print("type a safety radius (e.g. 2.5, inf) + Enter to change R_safe; Ctrl-C stops")
    ConsoleControl(loop, sys.stdin, sys.stdout).start()
    try:
        report = loop.run()
    except KeyboardInterrupt:
        loop.stop("interrupted")
        report = loop.report(loop.now_s())
    finally:
        if viewer is not None:
            viewer.close()
        loop.close()
    print(report.text())
    print(_wait_text(loop), flush=True)


def _wait_text(loop) -> str:
    """Seconds per mode, and the falls counted when the policy holds the waits."""
    import numpy as np

    modes = np.asarray(loop.log.column("mode"))
    parts = [
        f"{mode.name.lower()} {np.count_nonzero(modes == mode) * loop.cfg.period_s:.1f} s"
        for mode in type(loop.mode)
        if mode.name != "STOPPED"
    ]
    falls = f"; falls {loop.falls}" if loop.standing is not None else ""
    return "time per mode: " + ", ".join(parts) + falls


def play(
    checkpoint: Path,
    /,
    motion: Path,
    live: Live = LiveOptions(),
    record: Path | None = None,
    still: Path | None = None,
    terrain: Path | None = None,
    viewer_port: int | None = None,
    csv_fps: float = 30.0,  # bwm.motion.io.LAFAN_CSV_FPS (a literal keeps --help import-free)
) -> int:
    """Replay a motion file through the policy in real time and print stage timings.

    Args:
        checkpoint: A checkpoint written by `bwm train --policy bwm`.
        motion: Any motion file the readers accept (.npz, .csv, .pkl).
        live: Options `bwm serve` shares (radius, robot, duration, threads, pinning).
        record: Also write an MP4 of the rollout with the reference ghost (rendered after).
        still: With `record`, also write the video's middle frame as a PNG.
        terrain: Terrain boxes (.json) the motion was annotated with.
        viewer_port: Also serve the web viewer on this port.
        csv_fps: Frame rate of a .csv motion (the LAFAN1-G1 convention is 30).
    """
    from bwm.deploy.loop import LiveLoop
    from bwm.deploy.render import QposRecorder, render_rollout
    from bwm.deploy.sources import FileSource

    controller, plant = _setup(checkpoint, live)
    names = plant.robot.joint_names
    source = FileSource.from_file(
        motion, names, csv_fps=csv_fps, lookahead_frames=live.lookahead_frames
    )
    if terrain is not None:
        from bwm.terrain.box import load_terrain

        plant.set_terrain(load_terrain(terrain))
    m = source.motion
    # Start on the first reference frame, as training episodes do (startup order matters).
    plant.start_on(m)
    recorder = QposRecorder()
    observers: list = [recorder] if record is not None else []
    loop = LiveLoop(controller, source, plant, _loop_cfg(live), observers)
    _pin(live.cpu, live.rt_priority)
    print(f"playing {motion} ({m.num_frames} frames, {m.duration_s:.1f} s) at 50 Hz")
    _run(loop, viewer_port, "127.0.0.1")
    if record is not None:
        import numpy as np

        out = render_rollout(
            plant.sim.models[0],
            np.stack(recorder.robot),
            np.stack(recorder.ref),
            record,
            mocap=(plant.sim.datas[0].mocap_pos, plant.sim.datas[0].mocap_quat),
            still_path=still,
        )
        print(f"wrote {out}" + (f" and {still}" if still is not None else ""))
    plant.close()
    return 0


def serve(
    checkpoint: Path,
    /,
    live: Live = LiveOptions(),
    port: int = 8765,
    viewer_port: int | None = 8080,
    host: str = "127.0.0.1",
    token: str | None = None,
    viewer_host: str = "127.0.0.1",
    source: Literal["g1", "human"] = "g1",
    human_height_m: float = 1.75,
    stream_in: Literal["process", "thread"] = "process",
    tick: Literal["auto", "arrival", "phase", "clock"] = "auto",
    wait: Literal["policy", "pd"] = "policy",
) -> int:
    """Drive the policy from a WebSocket command stream (docs/live_control.md), with the viewer.

    Args:
        checkpoint: A checkpoint written by `bwm train --policy bwm`.
        live: Options `bwm play` shares (radius, robot, duration, threads, pinning).
        port: WebSocket port the command stream connects to.
        viewer_port: Web viewer port (None: no viewer).
        host: Address the command stream binds (loopback by default; a LAN address to accept
            a rig needs a token).
        token: Shared secret every client sends first (`{"type": "hello", "token": ...}`);
            default: $BWM_SERVE_TOKEN. Required when `host` is not loopback.
        viewer_host: Address the viewer binds. It has no token and its slider changes R_safe:
            open it beyond loopback only on a network you trust.
        source: "human" also accepts `human_frame` messages (a human skeleton), retargeted to
            the robot live (docs/retargeting.md); "g1" takes robot frames only.
        human_height_m: The performer's standing height (with `--source human`).
        stream_in: Where the stream is received, parsed, checked and (human frames)
            retargeted: a process of its own that hands the loop only valid frames and the
            drop counts (nothing sent can take the loop's interpreter lock), or threads of
            the loop's process.
        tick: When the loop steps (docs/live_control.md): "arrival", when a new frame is
            ready, 15-30 ms after the previous step (20 ms while no frame comes); "phase", on
            a 20 ms clock whose phase is slewed towards the stream's (each period within
            15-25 ms); "clock", on a fixed 20 ms clock; "auto": arrival ticks for
            `--source human` (frames ready after an IK of varying time, which a phase-locked
            clock misses; docs/retargeting.md), the phase lock for robot frames.
        wait: What holds the robot before the first frames and while the stream pauses:
            "policy", the policy tracking a standing reference that settles from where the
            robot is into the default stand (`bwm.deploy.standing`); "pd", the default stand
            on direct PD (the robot falls within a second).
    """
    import dataclasses

    from bwm.deploy.cores import other_cores
    from bwm.deploy.guard import BIND_FIX, check_bind, resolve_token
    from bwm.deploy.loop import LiveLoop
    from bwm.deploy.tick import TickMode

    token = resolve_token(token)
    try:
        check_bind(host, token)  # before loading anything
    except ValueError as exc:
        raise BwmInputError("--host", str(exc), BIND_FIX) from None
    controller, plant = _setup(checkpoint, live)
    try:
        cpus = other_cores(live.cpu)  # the stream process off the loop's core
        stream = _stream(plant.robot, source, stream_in, human_height_m, host, port, token, cpus)
    except OSError as exc:
        raise BwmInputError(
            f"{host}:{port}", f"cannot listen ({exc})", "pick a free --port"
        ) from None
    plant.set_pose(plant.stand_qpos())
    cfg = _loop_cfg(live)
    if tick == "auto":
        tick = "arrival" if source == "human" else "phase"
    ticks = dataclasses.replace(cfg.tick, mode=TickMode(tick))
    loop = LiveLoop(controller, stream, plant, dataclasses.replace(cfg, tick=ticks, wait=wait))
    _pin(live.cpu, live.rt_priority)
    greeting = ", clients send the token first" if token else ""
    print(f"command stream: {stream.url} (idle until frames arrive{greeting})")
    _run(loop, viewer_port, viewer_host)
    plant.close()
    return 0


def _stream(robot, source: str, stream_in: str, height_m: float, host: str, port: int, token, cpus):
    """The command source `serve` asked for (OSError: the address cannot be bound)."""
    if stream_in == "process":
        from bwm.deploy.stream_process import ProcessSource, human_source, websocket_source

        if source == "human":
            build = human_source(
                robot.name, human_height_m=height_m, host=host, port=port, token=token
            )
        else:
            build = websocket_source(robot.num_joints, host=host, port=port, token=token)
        return ProcessSource(build, cpus=cpus)
    if source == "human":
        from bwm.deploy.human_source import HumanSource

        return HumanSource(robot, human_height_m=height_m, host=host, port=port, token=token)
    from bwm.deploy.sources import WebSocketSource

    return WebSocketSource(robot.num_joints, host=host, port=port, token=token)
