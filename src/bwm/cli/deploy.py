"""`bwm deploy` (the policy on a G1 over Unitree SDK2's DDS topics) and `bwm sim-bridge`."""

from __future__ import annotations

import os
import sys
import threading
from pathlib import Path
from typing import Literal

from bwm.cli.play import Live, LiveOptions
from bwm.errors import BwmInputError

_DEPLOY_LIVE = LiveOptions(runtime="onnx")
"""`bwm deploy` runs the exported step under ONNX Runtime by default (`--runtime torch`)."""


def sim_bridge(
    interface: str = "lo",
    motion: Path | None = None,
    physics: Literal["training", "eval"] = "training",
    terrain: Path | None = None,
    checkpoint: Path | None = None,
    domain_id: int = 0,
    duration_s: float | None = None,
    gantry_s: float = 0.0,
    record: Path | None = None,
    fault: Literal["none", "drop", "delay", "freeze", "corrupt", "crc", "die"] = "none",
    fault_after_s: float = 1.0,
    drop_share: float = 0.5,
    delay_ms: float = 100.0,
    csv_fps: float = 30.0,
) -> int:
    """Simulate the G1 on rt/lowcmd, rt/lowstate and rt/secondary_imu (docs/deploy.md).

    Args:
        interface: Network interface (lo: loopback only, nothing leaves the machine).
        motion: Start on this clip's first frame with its velocity (default: the stand).
        physics: "training", the scene the policy trained in (position actuators, 200 Hz), or
            "eval", explicit PD torques at 1 kHz with another solver and floor.
        terrain: Terrain boxes (.json) to place, as `bwm play --terrain`.
        checkpoint: Take the trained scene (step, friction, box slots) from this checkpoint.
        domain_id: DDS domain (the G1's is 0).
        duration_s: Stop after this many seconds (default: until Ctrl-C or SIGTERM).
        gantry_s: After the first command, keep the pelvis pinned this long (the ramp).
        record: Write the qpos at every control period from the first command (.npz).
        fault: Inject a fault into the state stream from `fault_after_s` on (docs/deploy.md).
        fault_after_s: Seconds after the first command before the fault.
        drop_share: With `--fault drop`, the share of states dropped.
        delay_ms: With `--fault delay`, how late states are published.
        csv_fps: Frame rate of a .csv motion.
    """
    from bwm.deploy.dds.bridge import BridgeCfg, SimBridge, stop_on_signals
    from bwm.deploy.dds.faults import FaultCfg
    from bwm.deploy.dds.simrobot import SimRobot
    from bwm.deploy.plant import SimPlant
    from bwm.robots import get_robot
    from bwm.sim.scene import SceneCfg, SceneModel, on_profile

    robot = get_robot("g1")
    scene = SceneCfg()
    if checkpoint is not None:
        from bwm.run_config import trained_setup

        scene = trained_setup(checkpoint).scene
    scene = on_profile(scene, physics)
    plant = SimPlant(robot, SceneModel.build(robot, scene))
    if terrain is not None:
        from bwm.terrain.box import load_terrain

        plant.set_terrain(load_terrain(terrain))
    if motion is not None:
        from bwm.motion.io import read_motion

        clip = read_motion(motion, robot.joint_names, fps=1.0 / plant.control_dt_s, csv_fps=csv_fps)
        plant.start_on(clip)
    else:
        plant.set_pose(plant.stand_qpos())
    faults = FaultCfg(kind=fault, after_s=fault_after_s, drop_share=drop_share, delay_ms=delay_ms)
    cfg = BridgeCfg(
        interface=interface,
        domain_id=domain_id,
        duration_s=duration_s,
        gantry_s=gantry_s,
        fault=faults,
    )
    bridge = SimBridge(SimRobot(plant), cfg)
    stop_on_signals(bridge)
    print(
        f"sim-bridge on {interface} (domain {domain_id}), {physics} physics: waiting for rt/lowcmd",
        flush=True,
    )
    stats = bridge.run()
    if record is not None:
        bridge.save_record(record)
    print(
        f"sim-bridge: {stats.commands} commands ({stats.crc_errors} CRC errors ignored), "
        f"{stats.states} states, {stats.physics_steps} physics steps, "
        f"{stats.late_ticks} late ticks",
        flush=True,
    )
    plant.close()
    return 0


def _check_interface(checkpoint: Path, model, robot, frames: int) -> None:
    """The policy's inputs must be the ones the G1's messages give, in the motors' order."""
    from bwm.observations import frame_dim, state_dim
    from bwm.robots.g1 import G1_JOINT_NAMES

    nj = robot.num_joints
    if tuple(robot.joint_names) != G1_JOINT_NAMES:
        raise BwmInputError(
            checkpoint,
            f"its robot {robot.name!r} does not have the G1's 29 motors in Unitree's order",
            "deploy a checkpoint trained on the G1",
        )
    want = {"state_dim": state_dim(nj), "action_dim": nj, "window_dim": frames * frame_dim(nj)}
    for key, value in want.items():
        got = getattr(model.cfg, key)
        if got != value:
            raise BwmInputError(
                checkpoint,
                f"its network takes {key} {got}, the G1's messages give {value}",
                "deploy a checkpoint whose observation layout is s_t (67) and c_t (10 x 44)",
            )


class _Keyboard:
    """Stdin while deploying: `stop`, `estop`, `e` or `q` + Enter stops, a number is R_safe."""

    def __init__(self, plant, loop, stream=None) -> None:
        self.plant, self.loop, self.stream = plant, loop, stream or sys.stdin
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        from bwm.deploy.console import parse_console_line

        for line in self.stream:
            word = line.strip().lower()
            if word in ("stop", "e", "q", "estop"):
                self.plant.estop("keyboard")
                return
            value = parse_console_line(line)
            if value is not None:
                self.loop.request_r_safe(value)


def deploy(
    checkpoint: Path,
    /,
    interface: str,
    motion: Path,
    live: Live = _DEPLOY_LIVE,
    domain_id: int = 0,
    dry_run: bool = False,
    ramp_s: float = 2.0,
    stale_ms: float = 50.0,
    overrun_ticks: int = 5,
    csv_fps: float = 30.0,
    keyboard: bool = True,
    report_json: Path | None = None,
    fast_exit: bool = True,
    estop_port: int | None = None,
    estop_host: str = "127.0.0.1",
    token: str | None = None,
) -> int:
    """Run the policy on a G1 (or `bwm sim-bridge`) over DDS at 50 Hz (docs/deploy.md).

    Args:
        checkpoint: A checkpoint written by `bwm train --policy bwm`.
        interface: Network interface the robot is on (lo: a sim bridge on this machine).
        motion: The clip to track (any format `bwm play` reads).
        live: Options `bwm play` shares (radius, duration, runtime: ONNX by default).
        domain_id: DDS domain (the G1's is 0).
        dry_run: Read the robot and compute every step, but never send a command.
        ramp_s: Seconds from the measured pose to the clip's first frame before the policy
            starts (0: at once, for a robot already there).
        stale_ms: A LowState older than this switches to damping.
        overrun_ticks: This many late policy steps in a row switch to damping.
        csv_fps: Frame rate of a .csv motion.
        keyboard: Read stdin: `stop` + Enter is the emergency stop, a number sets R_safe.
        report_json: Also write the run's figures here (latency, counts, the fault).
        fast_exit: End the process as soon as the damping command is out and the report
            written, without the interpreter's teardown of torch and DDS (about 1 s).
        estop_port: Also listen for `{"type": "estop"}` on a WebSocket at this port.
        estop_host: Address the e-stop WebSocket binds (beyond loopback only with a token).
        token: Shared secret an e-stop client sends first (default: $BWM_SERVE_TOKEN).
    """
    from bwm.cli.play import _ModeAnnouncer, _pin, load_controller
    from bwm.deploy.checkpoint import load_bwm
    from bwm.deploy.dds.plant import DdsPlant
    from bwm.deploy.dds.safety import SafetyCfg
    from bwm.deploy.dds.transport import DdsNode
    from bwm.deploy.loop import LiveLoop, LoopCfg
    from bwm.deploy.sources import FileSource
    from bwm.deploy.window import WindowCfg
    from bwm.robots import get_robot
    from bwm.run_config import trained_setup
    from bwm.sim.scene import SceneModel

    setup = trained_setup(checkpoint)
    robot = get_robot(setup.robot)
    # The network's interface against the messages' before anything is exported or sent.
    _check_interface(checkpoint, load_bwm(checkpoint), robot, setup.window_frames)
    controller = load_controller(checkpoint, live, robot, setup.scene.control_dt_s)
    safety = SafetyCfg(stale_ms=stale_ms, ramp_s=ramp_s, overrun_ticks=overrun_ticks)
    node = DdsNode(interface, domain_id)
    plant = DdsPlant(robot, SceneModel.build(robot, setup.scene), node, safety, dry_run)
    estop = None
    try:
        plant.wait_for_state()
        source = FileSource.from_file(
            motion, robot.joint_names, csv_fps=csv_fps, lookahead_frames=live.lookahead_frames
        )
        first_joints = source.motion.joint_pos[0]
        plant.align_heading(source.motion.root_quat_w[0])
        state_dim = plant.observe()[2].shape[-1]
        print(f"{'dry run: ' if dry_run else ''}robot found on {interface}; s_t has {state_dim}")
        if ramp_s > 0 and not dry_run:
            print(f"ramping to the first frame over {ramp_s:g} s", flush=True)
            plant.ramp_to(first_joints, ramp_s)
        window = WindowCfg(lookahead_frames=live.lookahead_frames)
        cfg = LoopCfg(max_duration_s=live.duration_s, window=window)
        loop = LiveLoop(controller, source, plant, cfg, [_ModeAnnouncer()])
        plant.on_fault = loop.stop
        if keyboard:
            _Keyboard(plant, loop)
        if estop_port is not None:
            estop = _estop_server(plant, estop_host, estop_port, token)
            print(f'e-stop: ws://{estop_host}:{estop.port} takes {{"type": "estop"}}')
        _pin(live.cpu, live.rt_priority)
        if plant.fault is None:
            try:
                report = loop.run()
            except KeyboardInterrupt:
                plant.estop("Ctrl-C")
                report = loop.report(loop.now_s())
            loop.close()
            print(report.text())
        fault = plant.fault
        plant.trip("end of the run")  # damping is the last command the robot gets
        _print_dds(plant, fault, report_json, loop)
    finally:
        if estop is not None:
            estop.close()
        plant.close()
        node.close()
    if fault is not None:
        print(f"bwm deploy: damping: {fault}", file=sys.stderr, flush=True)
    rc = 0 if fault is None else 1
    if fast_exit:  # the robot has its damping command and the report is out: nothing is left
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    return rc


def _estop_server(plant, host: str, port: int, token: str | None):
    from bwm.deploy.dds.estop import EstopServer
    from bwm.deploy.guard import BIND_FIX, resolve_token

    try:
        return EstopServer(plant.estop, host, port, resolve_token(token))
    except ValueError as exc:
        raise BwmInputError("--estop-host", str(exc), BIND_FIX) from None
    except OSError as exc:
        raise BwmInputError(
            f"{host}:{port}", f"cannot listen ({exc})", "pick a free port"
        ) from None


def _print_dds(plant, fault: str | None, path: Path | None, loop) -> None:
    import json

    import numpy as np

    from bwm.deploy.timing import percentiles_ms

    p50, p99 = percentiles_ms(1e-3 * np.asarray(plant.latency_ms[50:] or plant.latency_ms))
    clipped = ", ".join(f"{k} {v}" for k, v in plant.limits.clipped.items())
    print(
        f"dds: {plant.commands_sent} commands sent, {plant.lost_states} states lost; "
        f"LowState to LowCmd p50 {p50:.2f} ms, p99 {p99:.2f} ms; clipped: {clipped}",
        flush=True,
    )
    if path is not None:
        step_p50, step_p99 = percentiles_ms(loop.log.column("compute_s", loop.cfg.warmup_steps))
        report = {
            "overruns": int(loop.overruns),
            "step_ms_p50": step_p50,
            "step_ms_p99": step_p99,
            "fault": fault,
            "fault_time_unix": plant.fault_time_unix if fault is not None else None,
            "policy_steps": int(loop.log.count),
            "latency_ms_p50": p50,
            "latency_ms_p99": p99,
            "commands_sent": plant.commands_sent,
            "lost_states": plant.lost_states,
            "clipped": plant.limits.clipped,
        }
        path.write_text(json.dumps(report, indent=1))


def play_qpos(checkpoint: Path, motion: Path, physics: str, steps: int):
    """`bwm play`'s loop (ONNX Runtime, one thread), free running: (qpos (T, nq), step s (T,))."""
    import numpy as np

    from bwm.cli.play import load_controller
    from bwm.deploy.loop import LiveLoop, LoopCfg, Pacing
    from bwm.deploy.plant import SimPlant
    from bwm.deploy.render import QposRecorder
    from bwm.deploy.sources import FileSource
    from bwm.robots import get_robot
    from bwm.run_config import trained_setup
    from bwm.sim.scene import SceneModel, on_profile

    setup = trained_setup(checkpoint)
    robot = get_robot(setup.robot)
    plant = SimPlant(robot, SceneModel.build(robot, on_profile(setup.scene, physics)))
    live = LiveOptions(runtime="onnx")
    controller = load_controller(checkpoint, live, robot, setup.scene.control_dt_s)
    source = FileSource.from_file(motion, robot.joint_names)
    plant.start_on(source.motion)
    recorder = QposRecorder()
    cfg = LoopCfg(pacing=Pacing.FREE_RUN, max_duration_s=steps * plant.control_dt_s)
    loop = LiveLoop(controller, source, plant, cfg, [recorder])
    loop.run()
    step_s = np.asarray(loop.log.column("compute_s"))
    loop.close()
    plant.close()
    return np.stack(recorder.robot), step_s
