"""Human-to-G1 retargeting: speed on one core, offline throughput, and quality against holosoma.

- speed: wall and CPU time of `Retargeter.step` per frame (p50 / p99), pinned to one core
  with one BLAS thread, over `--repeats` passes of the capture (the first frame, which starts
  from the default pose, is reported on its own);
- throughput: frames per second of one worker retargeting a whole capture (reading and
  writing excluded) and of `bwm retarget`'s file pipeline (everything included);
- quality (`--reference`): the capture retargeted causally, resampled to 50 Hz and compared
  with another retarget of the same take (holosoma's offline `sub3_largebox_003_mj.npz` from
  bwm's samples): mean keypoint distance over the 14 tracked links after aligning the start,
  per link, foot sliding in contact, floor and self-penetration of both;
- serve latency (`--serve-s`): `bwm serve --source human` as it runs (the stream in its own
  process, retargeting there) with an untrained network of `--model-preset` (timing needs no
  skill), a client streaming the capture at 50 Hz over the WebSocket; milliseconds from a
  frame's arrival to the PD target of the first control step that has it in the reference
  window (retargeting, queueing until the loop polls, the step up to its PD target), and to
  that step's end (after the physics), for human frames and, as the baseline, the robot
  frames they retarget to, for each tick mode of `--tick` (arrival ticks, the phase-locked
  clock, the fixed clock; `bwm.deploy.tick`) and each step runtime of `--runtime` (the torch
  controller, the exported step under ONNX Runtime), the runtimes alternated run by run;
- `--picture PNG`: both retargets side by side at a few instants (MuJoCo offscreen render),
  the scaled human keypoints drawn as dots on ours.

Usage: python benchmarks/retarget.py --human sub3_largebox_003.pt --height-m 1.941
       [--reference ~/.cache/bwm/samples/raw/sub3_largebox_003_mj.npz] [--picture out.png]
       [--serve-s 30] [--tick arrival phase clock] [--runtime torch onnx] [--serve-only]
       [--model-preset cpu-small|paper]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from bwm.motion.io import read_motion
from bwm.motion.resample import resample
from bwm.report import markdown_table
from bwm.retarget.batch import retarget_file
from bwm.retarget.clip import retarget_human
from bwm.retarget.config import default_config
from bwm.retarget.ik import Retargeter
from bwm.retarget.quality import clip_quality, keypoint_distance_m, per_link_distance_m
from bwm.retarget.readers import read_human
from bwm.robots import get_robot
from bwm.robots.model import RobotModel


def speed(human, height_m: float, repeats: int) -> dict:
    """Per-frame wall and CPU milliseconds of the causal retargeter."""
    robot = get_robot("g1")
    wall, cpu, first = [], [], []
    for _ in range(repeats):
        rt = Retargeter(robot, default_config(), human_height_m=height_m, fps=human.fps)
        for t, kp in enumerate(human.keypoints_w):
            w0, c0 = time.perf_counter(), time.thread_time()
            rt.step(kp)
            w, c = time.perf_counter() - w0, time.thread_time() - c0
            if t == 0:
                first.append(w)
            else:
                wall.append(w)
                cpu.append(c)
    wall_ms, cpu_ms = 1e3 * np.array(wall), 1e3 * np.array(cpu)
    return {
        "wall_p50_ms": np.median(wall_ms),
        "wall_p99_ms": np.percentile(wall_ms, 99),
        "cpu_p50_ms": np.median(cpu_ms),
        "cpu_p99_ms": np.percentile(cpu_ms, 99),
        "first_frame_ms": 1e3 * np.median(first),
        "frames": len(wall_ms),
    }


def throughput(path: Path, human, height_m: float) -> dict:
    """Frames per second of one worker: the retargeter alone, and the whole file pipeline."""
    robot = get_robot("g1")
    t0 = time.perf_counter()
    retarget_human(robot, human, default_config(), height_m=height_m)
    core = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = retarget_file(path, Path(tmp), default_config(), height_m, 50.0)
        whole = time.perf_counter() - t0
    assert result.error is None, result.error
    n = len(human.keypoints_w)
    return {"retarget_fps": n / core, "file_fps": n / whole, "frames": n}


def quality(human, height_m: float, reference: Path):
    """Our clip at 50 Hz, the reference, and the comparison table rows."""
    robot = get_robot("g1")
    rm = RobotModel.build(robot)
    ours, _ = retarget_human(robot, human, default_config(), height_m=height_m)
    ours = resample(ours, 50.0)
    ref = read_motion(reference, robot.joint_names, fps=50.0)
    q_ours, q_ref = clip_quality(rm, ours), clip_quality(rm, ref)
    rows = [
        ["mean keypoint distance, 14 links, start aligned (cm)",
         f"{100 * keypoint_distance_m(rm, ref, ours):.2f}", "0 (reference)"],
        ["same, not aligned (cm)",
         f"{100 * keypoint_distance_m(rm, ref, ours, align=False):.2f}", "0 (reference)"],
        ["foot sliding in contact (cm/s)", f"{100 * q_ours.foot_sliding_m_s:.1f}",
         f"{100 * q_ref.foot_sliding_m_s:.1f}"],
        ["foot-frames in contact (%)", f"{100 * q_ours.contact_fraction:.0f}",
         f"{100 * q_ref.contact_fraction:.0f}"],
        ["floor penetration, deepest (cm)", f"{100 * q_ours.floor_penetration_m:.2f}",
         f"{100 * q_ref.floor_penetration_m:.2f}"],
        ["self-penetration, deepest (cm)", f"{100 * q_ours.self_penetration_m:.2f}",
         f"{100 * q_ref.self_penetration_m:.2f}"],
    ]  # fmt: skip
    links = per_link_distance_m(rm, ref, ours)
    link_rows = [[n, f"{100 * d:.1f}"] for n, d in zip(robot.tracked_bodies, links, strict=True)]
    return ours, ref, rows, link_rows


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
) -> dict:
    """`bwm serve --source human` in-process, streamed the capture as human frames and, as the
    baseline, as the robot frames it retargets to: milliseconds from a frame's arrival to the
    PD target of the control step that first has it in the reference window, and to its end;
    one run per tick, stream and runtime (the runtimes alternated)."""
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
                    run = _serve_run(robot, height_m, msgs, seconds, tick, step)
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
    robot, height_m: float, messages: list[dict], seconds: float, tick: str, controller
) -> dict:
    import json
    import subprocess
    import sys

    from bwm.deploy.human_source import LatencyProbe
    from bwm.deploy.loop import LiveLoop, LoopCfg
    from bwm.deploy.plant import SimPlant
    from bwm.deploy.stream_process import ProcessSource, human_source
    from bwm.deploy.tick import TickCfg, TickMode

    plant = SimPlant(robot)
    plant.set_pose(plant.stand_qpos())
    source = ProcessSource(human_source(robot.name, human_height_m=height_m, port=0))
    cfg = LoopCfg(max_duration_s=seconds, tick=TickCfg(mode=TickMode(tick)))
    loop = LiveLoop(controller, source, plant, cfg)
    probe = LatencyProbe(source, loop.log)
    loop.observers.append(probe)
    assert loop.tick_mode.value == tick

    with tempfile.TemporaryDirectory() as tmp:
        lines = Path(tmp) / "messages.jsonl"
        lines.write_text("".join(json.dumps(m) + "\n" for m in messages))
        argv = [sys.executable, "-c", CLIENT, source.url, str(lines), str(CLIENT_HZ)]
        client = subprocess.Popen(argv)
        report = loop.run()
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


def picture(ours, ref, human, height_m: float, out: Path, times_s=(0.5, 2.0, 3.5, 5.0)) -> None:
    """Ours (top, with the scaled human keypoints) and the reference (bottom) at `times_s`."""
    import imageio.v2 as imageio
    import mujoco

    from bwm.deploy.render import select_gl_backend
    from bwm.robots.model import build_spec

    select_gl_backend()
    robot = get_robot("g1")
    spec = build_spec(robot, visual_meshes=True)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1],
                            rgba=[0.85, 0.85, 0.8, 1])  # fmt: skip
    spec.worldbody.add_light(pos=[0, 0, 4], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    model = spec.compile()
    rm = RobotModel(robot, model)
    size = 360
    model.vis.global_.offwidth, model.vis.global_.offheight = size, size
    renderer = mujoco.Renderer(model, size, size)
    data = mujoco.MjData(model)
    cam = mujoco.MjvCamera()
    cam.distance, cam.elevation, cam.azimuth = 2.4, -15.0, 200.0
    scale = 1.32 / height_m
    rows = []
    for clip, dots in ((ours, True), (ref, False)):
        tiles = []
        qpos = rm.qpos(clip.root_pos_w, clip.root_quat_w, clip.joint_pos)
        for t_s in times_s:
            i = min(round(t_s * clip.fps), clip.num_frames - 1)
            data.qpos[:] = qpos[i]
            mujoco.mj_forward(model, data)
            cam.lookat[:] = [*qpos[i, :2], 0.6]
            renderer.update_scene(data, cam)
            if dots:
                h = min(round(t_s * human.fps), len(human.keypoints_w) - 1)
                _add_dots(renderer.scene, human.keypoints_w[h] * scale)
            tiles.append(renderer.render())
        rows.append(np.concatenate(tiles, axis=1))
    renderer.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(out, np.concatenate(rows, axis=0))


def _add_dots(scene, points: np.ndarray) -> None:
    import mujoco

    for p in points[np.isfinite(points).all(axis=1)]:
        if scene.ngeom >= scene.maxgeom:
            return
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE,
                            np.array([0.025, 0, 0]), p, np.eye(3).reshape(-1),
                            np.array([0.9, 0.2, 0.1, 1.0], dtype=np.float32))  # fmt: skip
        scene.ngeom += 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--human", type=Path, required=True, help="capture (.pt, .npz, .bvh)")
    ap.add_argument("--height-m", type=float, default=None, help="performer height")
    ap.add_argument("--reference", type=Path, default=None, help="other retarget (.npz)")
    ap.add_argument("--picture", type=Path, default=None, help="write the side-by-side PNG")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--core", type=int, default=0, help="CPU core to pin to")
    ap.add_argument("--serve-s", type=float, default=8.0, help="serve latency run (0: skip)")
    ap.add_argument("--tick", nargs="+", choices=TICKS, default=list(TICKS),
                    help="tick modes of the serve latency runs")  # fmt: skip
    ap.add_argument("--runtime", nargs="+", choices=RUNTIMES, default=["torch"],
                    help="step runtimes of the serve latency runs (alternated)")  # fmt: skip
    ap.add_argument("--model-preset", choices=("cpu-small", "paper"), default="cpu-small",
                    help="network size of the serve latency runs (untrained)")  # fmt: skip
    ap.add_argument("--serve-only", action="store_true", help="skip speed and throughput")
    args = ap.parse_args()
    cores = os.sched_getaffinity(0) if hasattr(os, "sched_setaffinity") else None
    if cores is not None:
        os.sched_setaffinity(0, {args.core})
    human = read_human(args.human)
    height = args.height_m or human.height_m
    if height is None:
        ap.error("the capture stores no height: pass --height-m")
    print(f"load average {os.getloadavg()[0]:.2f}, pinned to core {args.core}, 1 BLAS thread")
    with threadpool_limits(1):
        if not args.serve_only:
            _speed_and_throughput(args, human, height)
        if args.serve_s > 0:
            if cores is not None:  # the loop, the stream's thread and the client: all cores
                os.sched_setaffinity(0, cores)
            lat = serve_latency(
                human, height, args.serve_s, args.tick, args.runtime, args.model_preset
            )
            _print_serve(lat, args.tick, args.runtime)
        if args.reference is not None:
            ours, ref, rows, link_rows = quality(human, height, args.reference)
            print(markdown_table(["measure", "bwm (causal)", "reference"], rows))
            print(markdown_table(["tracked link", "mean distance (cm)"], link_rows))
            if args.picture is not None:
                picture(ours, ref, human, height, args.picture)
                print(f"wrote {args.picture}")


def _speed_and_throughput(args, human, height: float) -> None:
    s = speed(human, height, args.repeats)
    print(markdown_table(
        ["frames", "wall p50 (ms)", "wall p99 (ms)", "CPU p50 (ms)", "CPU p99 (ms)",
         "first frame (ms)"],
        [[s["frames"], f"{s['wall_p50_ms']:.2f}", f"{s['wall_p99_ms']:.2f}",
          f"{s['cpu_p50_ms']:.2f}", f"{s['cpu_p99_ms']:.2f}", f"{s['first_frame_ms']:.0f}"]],
    ))  # fmt: skip
    th = throughput(args.human, human, height)
    print(markdown_table(
        ["frames", "retargeter (frames/s/worker)", "file pipeline (frames/s/worker)"],
        [[th["frames"], f"{th['retarget_fps']:.0f}", f"{th['file_fps']:.0f}"]],
    ))  # fmt: skip


def _print_serve(lat: dict, ticks, runtimes) -> None:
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


if __name__ == "__main__":
    main()
