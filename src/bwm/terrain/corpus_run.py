"""Annotate many clips: one pure per-clip function, a local process pool or Ray around it.

`annotate_clip` writes the terrain JSON (and its MJCF twin, and a picture on request). It is
idempotent: its output is skipped when it is newer than the motion and was made with the
same parameters. A clip that fails is reported in the summary and the rest go
on. The corpus manifest, when given, gets each clip's terrain file and label.
"""

from __future__ import annotations

import json
import os
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass, replace
from functools import cache
from pathlib import Path

from bwm.atomic import atomic_write_text
from bwm.errors import BwmInputError
from bwm.motion.corpus import Corpus, save_corpus
from bwm.motion.io import read_motion
from bwm.parallel import process_pool, ray_remote
from bwm.report import markdown_table
from bwm.robots import get_robot
from bwm.robots.model import RobotModel
from bwm.terrain import load_terrain, save_terrain
from bwm.terrain.annotate import AnnotateCfg, annotate


@dataclass(frozen=True)
class ClipJob:
    """One clip to annotate."""

    name: str
    motion_path: str
    out_path: str
    plot_path: str | None = None
    truth_path: str | None = None
    """The clip's known boxes (its manifest terrain JSON: a capture's real boxes, a generator's
    truth), drawn beside the recovered ones in the picture."""


@dataclass(frozen=True)
class ClipOutcome:
    """What happened to one clip."""

    name: str
    status: str
    """"done", "skipped" (up to date), "overflow" (more boxes than `AnnotateCfg.max_boxes`:
    written, not entered in the manifest) or "failed"."""
    label: str | None = None
    boxes: int = 0
    frames: int = 0
    seconds: float = 0.0
    error: str = ""
    out_path: str = ""


@cache
def _robot_model(robot: str) -> RobotModel:
    return RobotModel.build(get_robot(robot))


def _cfg_key(cfg: AnnotateCfg) -> str:
    return json.dumps(asdict(cfg), sort_keys=True, default=list)


def up_to_date(job: ClipJob, cfg: AnnotateCfg) -> bool:
    """The output exists, is newer than the motion and was made with `cfg`."""
    out, src = Path(job.out_path), Path(job.motion_path)
    if not out.is_file() or not src.is_file() or out.stat().st_mtime < src.stat().st_mtime:
        return False
    try:
        params = load_terrain(out).params
    except BwmInputError:
        return False
    return json.dumps(params.get("cfg", {}), sort_keys=True) == _cfg_key(cfg)


def annotate_clip(job: ClipJob, cfg: AnnotateCfg, robot: str = "g1") -> ClipOutcome:
    """Annotate one clip file and write its terrain JSON (and picture); never raises."""
    import time

    if up_to_date(job, cfg):
        terrain = load_terrain(job.out_path)
        if terrain.params.get("overflow"):
            return ClipOutcome(
                job.name,
                "overflow",
                terrain.params.get("label"),
                len(terrain.boxes),
                error=f"{len(terrain.boxes)} boxes, {cfg.max_boxes} slots",
            )
        return ClipOutcome(
            job.name,
            "skipped",
            terrain.params.get("label"),
            len(terrain.boxes),
            out_path=job.out_path,
        )
    t0 = time.perf_counter()
    try:
        rm = _robot_model(robot)
        motion = read_motion(job.motion_path, rm.robot.joint_names, fps=50.0)
        res = annotate(rm, motion, cfg)
        params = {
            "cfg": json.loads(_cfg_key(cfg)),
            "label": res.label,
            "timings_s": res.timings_s,
            "overflow": res.overflow,
        }
        terrain = replace(res.terrain, params=params)
        if job.plot_path:
            from bwm.terrain.plot import plot_annotation

            truth = load_terrain(job.truth_path) if job.truth_path else None
            plot_annotation(motion, res, job.plot_path, truth)
        write_text_atomic(terrain.to_mjcf(), mjcf_path(job.out_path))
        save_terrain(terrain, job.out_path)
    except Exception as exc:  # One bad clip must not stop a corpus run; it is reported.
        detail = exc.problem if isinstance(exc, BwmInputError) else repr(exc)
        return ClipOutcome(job.name, "failed", error=detail or traceback.format_exc(limit=1))
    if res.overflow:
        # Written for a person to look at, but kept out of the manifest: the simulator has
        # no slot for the extra boxes, and dropping some would leave supports out.
        return ClipOutcome(
            job.name,
            "overflow",
            res.label,
            len(terrain.boxes),
            motion.num_frames,
            time.perf_counter() - t0,
            f"{len(terrain.boxes)} boxes, {cfg.max_boxes} slots",
        )
    return ClipOutcome(
        job.name,
        "done",
        res.label,
        len(terrain.boxes),
        motion.num_frames,
        time.perf_counter() - t0,
        out_path=job.out_path,
    )


def _local(jobs, cfg, robot, workers) -> Iterator[ClipOutcome]:
    if workers <= 1:
        yield from (annotate_clip(j, cfg, robot) for j in jobs)
        return
    # A fork server that has imported the pipeline once: spawned workers would import NumPy,
    # SciPy, scikit-learn, MuJoCo and bwm each (about 1.3 s of CPU, as long as a few clips).
    with process_pool(
        workers, ["bwm.terrain.corpus_run"], initializer=_robot_model, initargs=(robot,)
    ) as pool:
        futures = [pool.submit(annotate_clip, j, cfg, robot) for j in longest_first(jobs)]
        yield from (f.result() for f in as_completed(futures))


def longest_first(jobs: list[ClipJob]) -> list[ClipJob]:
    """Jobs by decreasing motion file size, so a long clip does not run alone at the end."""

    def size(job: ClipJob) -> int:
        path = Path(job.motion_path)
        return path.stat().st_size if path.is_file() else 0

    return sorted(jobs, key=size, reverse=True)


def _ray(jobs, cfg, robot, workers) -> Iterator[ClipOutcome]:
    remote = ray_remote(annotate_clip, workers)  # says how to install Ray when it is absent
    import ray

    pending = [remote.remote(j, cfg, robot) for j in longest_first(jobs)]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        yield ray.get(done[0])


BACKENDS: dict[str, Callable[..., Iterator[ClipOutcome]]] = {"local": _local, "ray": _ray}


def run_jobs(
    jobs: list[ClipJob],
    cfg: AnnotateCfg,
    *,
    robot: str = "g1",
    workers: int = 1,
    backend: str = "local",
    progress: bool = True,
) -> list[ClipOutcome]:
    """Annotate all jobs with the chosen backend, with a progress bar."""
    from tqdm import tqdm

    if backend not in BACKENDS:
        raise BwmInputError(backend, "unknown backend", f"use one of {sorted(BACKENDS)}")
    it: Iterable[ClipOutcome] = BACKENDS[backend](jobs, cfg, robot, workers)
    outcomes = list(tqdm(it, total=len(jobs), disable=not progress, desc="annotate"))
    order = {j.name: i for i, j in enumerate(jobs)}
    return sorted(outcomes, key=lambda o: order[o.name])


def summary(outcomes: list[ClipOutcome]) -> str:
    """A markdown table of the outcomes and one line of totals."""
    rows = [
        [
            o.name,
            o.status,
            o.label or "",
            o.boxes,
            o.frames,
            f"{o.frames / 50.0 / o.seconds:.0f}x" if o.seconds else "",
            o.error[:60],
        ]
        for o in outcomes
    ]
    table = markdown_table(
        ["clip", "status", "label", "boxes", "frames", "real time", "error"], rows
    )
    statuses = ("done", "skipped", "overflow", "failed")
    counts = {s: sum(o.status == s for o in outcomes) for s in statuses}
    return table + "\n" + ", ".join(f"{v} {k}" for k, v in counts.items())


def known_boxes(corpus: Corpus, clip: str) -> bool:
    """True when the clip's manifest terrain is boxes someone knew, not an annotation of ours.

    A capture's real boxes (written by `bwm retarget` from the boxes the person climbed) or a
    generator's truth are what the physics must load; an annotation's output carries its
    configuration in `params["cfg"]` and may be replaced by the next annotation.
    """
    entry = corpus.clip(clip)
    if not entry.terrain or not entry.terrain.endswith(".json"):
        return False
    try:
        return "cfg" not in load_terrain(corpus.path(entry.terrain)).params
    except BwmInputError:
        return False


def update_manifest(corpus: Corpus, outcomes: list[ClipOutcome], manifest: Path) -> Corpus:
    """Record terrain files (relative to the manifest) and labels of successful clips.

    A clip whose manifest already names known boxes (`known_boxes`) keeps them and its label:
    the annotation is written beside them for comparison, never in their place.
    """
    for o in outcomes:
        if o.status in ("failed", "overflow") or not o.out_path or known_boxes(corpus, o.name):
            continue
        rel = os.path.relpath(o.out_path, manifest.parent)
        corpus = corpus.with_clip(replace(corpus.clip(o.name), terrain=rel, label=o.label))
    save_corpus(corpus, manifest)
    return corpus


def mjcf_path(terrain_path: str | Path) -> Path:
    """Where the MJCF twin of a terrain JSON goes: `x.terrain.json` -> `x.terrain.xml`."""
    return Path(terrain_path).with_suffix(".xml")


def write_text_atomic(text: str, path: Path) -> None:
    """Write text to `path` through a temporary file and a rename."""
    atomic_write_text(path, text)
