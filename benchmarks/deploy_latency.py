"""`bwm deploy` through DDS on loopback beside `bwm play` in process: latency and tracking.

One run of bridge and deploy (`bwm.deploy.dds.loopback.run_pair`, the released distilled
checkpoint under ONNX Runtime, one thread) on a sample clip, then the in-process loop of
`bwm play` (free running) on the same clip and physics for as many steps. Prints deploy's
latency from a LowState's publication to the LowCmd written (p50, p99; the first 50 steps
left out), its loop step, the in-process play step (p50, p99) and the ratio of the two, and
the MPKPE of both runs (global and about the pelvis) against the clip. Loopback only.

    .venv/bin/python benchmarks/deploy_latency.py [--clip NAME] [--duration-s 8]
        [--physics training|eval]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bwm.cli.deploy import play_qpos
from bwm.deploy.dds.loopback import run_pair
from bwm.deploy.dds.tracking import tracked_mpkpe_mm
from bwm.motion.io import read_motion
from bwm.motion.samples import fetch_samples
from bwm.robots import get_robot
from bwm.sim.scene import SceneCfg, SceneModel

PRETRAINED = Path(__file__).parents[1] / "src/bwm/pretrained/g1_distilled_holosoma_wbt.pt"


def main() -> None:
    """One measured run; prints the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clip", default="idle_turn_270_001__A048")
    ap.add_argument("--duration-s", type=float, default=8.0)
    ap.add_argument("--physics", default="training", choices=("training", "eval"))
    args = ap.parse_args()
    clip = fetch_samples().root / f"{args.clip}.npz"
    r = run_pair(
        PRETRAINED,
        clip,
        domain_id=149,
        duration_s=args.duration_s,
        physics=args.physics,
        deploy_args=("--ramp-s", "0", "--overrun-ticks", "50"),
    )
    rep = r.report
    steps = rep["policy_steps"]
    play, step_s = play_qpos(PRETRAINED, clip, args.physics, steps)
    p50, p99 = (float(v) for v in np.percentile(1e3 * step_s[50:], [50, 99]))
    g1 = get_robot("g1")
    scene = SceneModel.build(g1, SceneCfg())
    motion = read_motion(clip, g1.joint_names, fps=50.0)
    n = min(steps, len(play), len(r.robot_qpos))
    print(
        f"clip {args.clip}, {args.physics} physics, {steps} deploy steps, "
        f"{rep['overruns']} overruns, fault {rep['fault']}, clipped {rep['clipped']}"
    )
    print(
        f"deploy LowState -> LowCmd ms: p50 {rep['latency_ms_p50']:.2f} "
        f"p99 {rep['latency_ms_p99']:.2f}; its loop step p50 {rep['step_ms_p50']:.2f} "
        f"p99 {rep['step_ms_p99']:.2f}"
    )
    print(
        f"bwm play step ms: p50 {p50:.2f} p99 {p99:.2f}; "
        f"ratio deploy latency / play step: p50 {rep['latency_ms_p50'] / p50:.2f}, "
        f"p99 {rep['latency_ms_p99'] / p99:.2f}"
    )
    for rel in (False, True):
        what = "about the pelvis" if rel else "global"
        dds = tracked_mpkpe_mm(scene, r.robot_qpos[:n], motion, rel)
        ref = tracked_mpkpe_mm(scene, play[:n], motion, rel)
        print(f"MPKPE {what} over {n} steps: DDS {dds:.1f} mm, play {ref:.1f} mm")


if __name__ == "__main__":
    main()
