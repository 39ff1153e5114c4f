"""Speed of terrain annotation: frames per second per worker, times real time, what dominates.

Runs the pipeline on procedural clips (and the real crawl clip when the samples are there)
with the ankle links and with all contact links, then a small corpus with 1 and 2 workers.
Usage: python benchmarks/annotate.py [--clips N]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

from bwm.motion.io import write_npz
from bwm.motion.synth import KINDS, make_clip
from bwm.report import markdown_table
from bwm.robots import get_robot
from bwm.robots.model import RobotModel
from bwm.terrain.annotate import AnnotateCfg, annotate
from bwm.terrain.corpus_run import ClipJob, run_jobs


def _clips(n: int):
    return [make_clip(kind, seed) for kind in KINDS for seed in range(n)]


def per_clip(rm: RobotModel, motions, links: tuple[str, ...]) -> tuple[float, float, dict]:
    """Frames per second, times real time, and seconds per stage over all motions."""
    frames, seconds, stages = 0, 0.0, {}
    for motion in motions:
        t0 = time.perf_counter()
        result = annotate(rm, motion, AnnotateCfg(contact_links=links))
        seconds += time.perf_counter() - t0
        frames += motion.num_frames
        for k, v in result.timings_s.items():
            stages[k] = stages.get(k, 0.0) + v
    fps = frames / seconds
    return fps, fps / motions[0].fps, stages


def pool_speedup(rm: RobotModel, motions, workers: int) -> float:
    """Wall seconds to annotate all motions as a corpus with `workers` processes."""
    with tempfile.TemporaryDirectory() as tmp:
        jobs = []
        for i, m in enumerate(motions):
            path = Path(tmp) / f"c{i}.npz"
            write_npz(path, m, rm)
            jobs.append(ClipJob(f"c{i}", str(path), str(Path(tmp) / f"c{i}_{workers}.json")))
        t0 = time.perf_counter()
        run_jobs(jobs, AnnotateCfg(), workers=workers, progress=False)
        return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--clips", type=int, default=3, help="procedural clips per kind")
    args = parser.parse_args()
    rm = RobotModel.build(get_robot("g1"))
    motions = [c.motion for c in _clips(args.clips)]
    try:
        from bwm.motion.io import read_motion
        from bwm.motion.samples import fetch_samples

        corpus = fetch_samples()
        crawl = corpus.clip("motion_crawl_slope")
        motions.append(read_motion(corpus.path(crawl.motion), rm.robot.joint_names))
    except Exception as exc:  # The benchmark still runs without the real samples.
        print(f"(crawl clip unavailable: {exc})")
    rows = []
    with threadpool_limits(limits=1):
        for name, links in (
            ("ankles", rm.robot.contact_links_default),
            ("all links", rm.robot.contact_links_all),
        ):
            fps, realtime, stages = per_clip(rm, motions, links)
            total = sum(stages.values())
            top = sorted(stages.items(), key=lambda kv: -kv[1])[:3]
            share = ", ".join(f"{k} {100 * v / total:.0f}%" for k, v in top)
            rows.append([name, f"{fps:.0f}", f"{realtime:.1f}x", share])
    frames = sum(m.num_frames for m in motions)
    print(f"{len(motions)} clips, {frames} frames ({frames / 50 / 60:.1f} min) at 50 Hz\n")
    print(markdown_table(["contact links", "frames/s per worker", "real time", "dominant"], rows))
    # Twice the clips, so each worker's start (spawn, import, compiling the model) is shared.
    batch = motions * 2
    one = pool_speedup(rm, batch, 1)
    two = pool_speedup(rm, batch, 2)
    print(
        f"\ncorpus run of {len(batch)} clips (ankles): 1 worker {one:.1f} s, "
        f"2 workers {two:.1f} s, speed-up {one / two:.2f}x"
    )


if __name__ == "__main__":
    main()
