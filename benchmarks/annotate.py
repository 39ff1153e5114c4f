"""Speed of terrain annotation: frames per second per worker, times real time, what dominates.

Runs the pipeline on procedural clips (and the real crawl clip when the samples are there)
with the ankle links and with all contact links, then a small corpus with 1 and 2 workers.
Every figure is the median of `--repeats` runs; the load average is printed with them, since
another process on the machine changes them.
Usage: python benchmarks/annotate.py [--clips N] [--repeats R] [--kinds step,seat,...]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

from bwm.motion.io import write_npz
from bwm.report import markdown_table
from bwm.robots import get_robot
from bwm.robots.model import RobotModel
from bwm.synth import KINDS, make_clip
from bwm.terrain.annotate import AnnotateCfg, annotate
from bwm.terrain.corpus_run import ClipJob, run_jobs


def _clips(n: int, kinds: tuple[str, ...]):
    return [make_clip(kind, seed) for kind in kinds for seed in range(n)]


def per_clip(rm: RobotModel, motions, links: tuple[str, ...]) -> tuple[float, dict]:
    """Seconds to annotate all motions one after the other, and seconds per stage."""
    seconds, stages = 0.0, {}
    for motion in motions:
        t0 = time.perf_counter()
        result = annotate(rm, motion, AnnotateCfg(contact_links=links))
        seconds += time.perf_counter() - t0
        for k, v in result.timings_s.items():
            stages[k] = stages.get(k, 0.0) + v
    return seconds, stages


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


def _load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--clips", type=int, default=3, help="procedural clips per kind")
    parser.add_argument("--repeats", type=int, default=3, help="runs per figure (median)")
    parser.add_argument("--kinds", default=",".join(KINDS), help="comma-separated clip kinds")
    args = parser.parse_args()
    rm = RobotModel.build(get_robot("g1"))
    motions = [c.motion for c in _clips(args.clips, tuple(args.kinds.split(",")))]
    try:
        from bwm.motion.io import read_motion
        from bwm.motion.samples import fetch_samples

        corpus = fetch_samples()
        crawl = corpus.clip("motion_crawl_slope")
        motions.append(read_motion(corpus.path(crawl.motion), rm.robot.joint_names))
    except Exception as exc:  # The benchmark still runs without the real samples.
        print(f"(crawl clip unavailable: {exc})")
    frames = sum(m.num_frames for m in motions)
    print(
        f"{len(motions)} clips, {frames} frames ({frames / 50 / 60:.1f} min) at 50 Hz; {_load()}\n"
    )
    rows = []
    with threadpool_limits(limits=1):
        for name, links in (
            ("ankles", rm.robot.contact_links_default),
            ("all links", rm.robot.contact_links_all),
        ):
            annotate(rm, motions[0], AnnotateCfg(contact_links=links))  # warm-up
            runs = [per_clip(rm, motions, links) for _ in range(args.repeats)]
            runs.sort(key=lambda r: r[0])
            seconds, stages = runs[len(runs) // 2]  # the median run, and its stages
            fps = frames / seconds
            total = sum(stages.values())
            top = sorted(stages.items(), key=lambda kv: -kv[1])[:3]
            share = ", ".join(f"{k} {100 * v / total:.0f}%" for k, v in top)
            rows.append([name, f"{fps:.0f}", f"{fps / motions[0].fps:.1f}x", share])
    print(markdown_table(["contact links", "frames/s per worker", "real time", "dominant"], rows))
    # Twice the clips, so each worker's start (fork, or spawn and import) is shared.
    batch = motions * 2
    # Alternated, so a change in the machine's load hits both alike.
    pairs = [(pool_speedup(rm, batch, 1), pool_speedup(rm, batch, 2)) for _ in range(args.repeats)]
    one, two = (statistics.median(p[i] for p in pairs) for i in (0, 1))
    print(
        f"\ncorpus run of {len(batch)} clips (ankles, median of {args.repeats}): "
        f"1 worker {one:.1f} s, 2 workers {two:.1f} s, speed-up {one / two:.2f}x; {_load()}"
    )


if __name__ == "__main__":
    main()
