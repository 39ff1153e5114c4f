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
  `--loop-cpu` pins the loop to one core (`--rt-priority`: under SCHED_FIFO, needs root) and
  the stream process and the client to the others, as `bwm serve --cpu --rt-priority` does;
- `--picture PNG`: both retargets side by side at a few instants (MuJoCo offscreen render),
  the scaled human keypoints drawn as dots on ours.

Usage: python benchmarks/retarget.py --human sub3_largebox_003.pt --height-m 1.941
       [--reference ~/.cache/bwm/samples/raw/sub3_largebox_003_mj.npz] [--picture out.png]
       [--serve-s 30] [--tick arrival phase clock] [--runtime torch onnx] [--serve-only]
       [--model-preset cpu-small|paper] [--loop-cpu 0 [--rt-priority 50]]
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
from serve_latency import RUNTIMES, TICKS, print_serve, serve_latency  # beside this file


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
    ap.add_argument("--loop-cpu", type=int, default=None,
                    help="serve runs: the loop on this core, the rest on others")  # fmt: skip
    ap.add_argument("--rt-priority", type=int, default=None,
                    help="serve runs: the loop under SCHED_FIFO at this priority")  # fmt: skip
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
                human,
                height,
                args.serve_s,
                args.tick,
                args.runtime,
                args.model_preset,
                args.loop_cpu,
                args.rt_priority,
            )
            print_serve(lat, args.tick, args.runtime)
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


if __name__ == "__main__":
    main()
