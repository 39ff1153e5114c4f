"""Retarget many captures into a corpus folder, over a process pool.

Each worker reads one capture, retargets it causally, resamples it to the corpus rate and
writes bwm's NPZ (atomically). The parent collects the results in input order, adds the clips
to the folder's `manifest.json` and writes `retarget_report.json`: per input, the height
used (and where it came from), rejected frames by reason, the clip's validation findings
(joint limits, floor penetration) or why the file could not be used. One bad file is reported
and the others go on.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from bwm.atomic import atomic_write_text
from bwm.errors import BwmInputError
from bwm.motion.corpus import ClipEntry, Corpus, load_corpus, save_corpus
from bwm.parallel import process_pool
from bwm.retarget.config import RetargetConfig

REPORT_NAME = "retarget_report.json"
"""The per-input findings file written beside the manifest."""


@dataclass(frozen=True)
class FileResult:
    """What became of one input file."""

    path: str
    """The input."""
    clip: ClipEntry | None = None
    """The written clip, or None when the file could not be used."""
    error: str | None = None
    """Why the file could not be used."""
    height_m: float | None = None
    """Person height used for scaling."""
    height_from: str = ""
    """Where the height came from: "file", "argument" or "estimated"."""
    findings: list[str] = field(default_factory=list)
    """Rejected frames and validation findings."""
    num_frames_in: int = 0
    """Frames in the capture."""
    seconds: float = 0.0
    """Retargeting time (not counting reading and writing)."""


def capture_group(path: Path, *, climb: bool) -> str:
    """The split group of a retarget: every retarget of one known capture shares it.

    OMOMO sequences are `omomo:<sequence>` (the group of holosoma's own retarget of the same
    take among the sample clips), climb captures `climb:<folder>`; other files are their own
    group (empty).
    """
    if climb:
        return f"climb:{path.name}"
    if path.suffix.lower() == ".pt":
        return f"omomo:{path.stem}"
    return ""


def _read(path: Path, height_m: float | None):
    """The capture, the height to scale it by and where that came from, and its boxes if any."""
    from bwm.retarget.captures import (
        CLIMB_HEIGHT_M,
        capture_boxes,
        is_climb_capture,
        read_climb_capture,
    )
    from bwm.retarget.readers import estimate_height_m, read_human

    climb = is_climb_capture(path)
    human = read_climb_capture(path) if climb else read_human(path)
    boxes = capture_boxes(path) if climb else None  # read first: a bad box fails fast
    if human.height_m is not None:
        return human, human.height_m, "file", boxes
    if height_m is not None:
        return human, height_m, "argument", boxes
    if climb:
        return human, CLIMB_HEIGHT_M, "format", boxes
    return human, estimate_height_m(human.keypoints_w), "estimated", boxes


def retarget_file(
    path: Path, out_dir: Path, config: RetargetConfig, height_m: float | None, fps: float
) -> FileResult:
    """Read, retarget, resample and write one capture; bad input becomes `FileResult.error`.

    A climb capture's boxes, scaled as the human is, are written beside the clip as its
    terrain (`bwm.retarget.captures`), and the clip is labelled a platform clip.
    """
    import time

    from bwm.motion.io import write_npz
    from bwm.motion.kinematics import forward_kinematics
    from bwm.motion.resample import resample
    from bwm.motion.validate import findings
    from bwm.retarget.captures import scaled_terrain
    from bwm.retarget.clip import retarget_human
    from bwm.robots import get_robot
    from bwm.robots.model import RobotModel
    from bwm.terrain import save_terrain

    try:
        human, height, source, boxes = _read(path, height_m)
        robot = get_robot("g1")
        start = time.perf_counter()
        motion, report = retarget_human(robot, human, config, height_m=height)
        seconds = time.perf_counter() - start
        motion = resample(motion, fps) if motion.fps != fps else motion
        rm = RobotModel.build(robot)
        terrain = None
        if boxes is not None:
            terrain = f"{motion.name}.terrain.json"
            scaled = scaled_terrain(boxes, config.robot_height_m / height)
            save_terrain(scaled, out_dir / terrain)
        write_npz(out_dir / f"{motion.name}.npz", motion, rm)
    except BwmInputError as exc:
        return FileResult(str(path), error=str(exc))
    except Exception as exc:  # one broken file must not stop the others
        problem = f"{type(exc).__name__}: {exc}"
        return FileResult(str(path), error=f"{path}: retargeting failed ({problem})")
    lines = report.lines() + findings(rm, motion, forward_kinematics(rm, motion)).lines()
    clip = ClipEntry(
        name=motion.name,
        motion=f"{motion.name}.npz",
        num_frames=motion.num_frames,
        duration_s=motion.duration_s,
        terrain=terrain,
        label="platform" if boxes is not None else None,
        source=f"retargeted from {path.name} ({human.skeleton}, height {height:.3f} m)",
        group=capture_group(path, climb=boxes is not None),
    )
    return FileResult(str(path), clip, None, height, source, lines, report.num_frames, seconds)


def _one_thread() -> None:
    """Workers are the parallelism: one BLAS / OpenMP thread each."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def _report(results: list[FileResult]) -> str:
    rows = [
        {
            "input": r.path,
            "clip": r.clip.name if r.clip else None,
            "error": r.error,
            "height_m": r.height_m,
            "height_from": r.height_from,
            "frames_in": r.num_frames_in,
            "frames_out": r.clip.num_frames if r.clip else 0,
            "retarget_s": round(r.seconds, 4),
            "findings": r.findings,
        }
        for r in results
    ]
    return json.dumps({"version": 1, "files": rows}, indent=2) + "\n"


def retarget_files(
    paths: list[Path],
    out_dir: Path,
    config: RetargetConfig,
    *,
    height_m: float | None = None,
    fps: float = 50.0,
    workers: int | None = None,
    progress: bool = True,
) -> list[FileResult]:
    """Retarget `paths` into the corpus folder `out_dir` (see the module docstring)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    workers = max(1, min(workers or os.cpu_count() or 1, len(paths)))
    args = [(p, out_dir, config, height_m, fps) for p in paths]
    from tqdm import tqdm

    bar = tqdm(total=len(paths), desc="retarget", unit="file", disable=not progress)
    results: list[FileResult] = []
    if workers == 1:
        for a in args:
            results.append(retarget_file(*a))
            bar.update()
    else:
        with process_pool(workers, initializer=_one_thread) as pool:
            for result in pool.map(retarget_file, *zip(*args, strict=True)):
                results.append(result)
                bar.update()
    bar.close()
    _save(out_dir, results)
    return results


def _save(out_dir: Path, results: list[FileResult]) -> None:
    manifest = out_dir / "manifest.json"
    corpus = (
        load_corpus(manifest) if manifest.is_file() else Corpus(root=out_dir, robot="g1", clips=())
    )
    for r in results:
        if r.clip is not None:
            corpus = corpus.with_clip(r.clip)
    save_corpus(corpus, manifest)
    atomic_write_text(out_dir / REPORT_NAME, _report(results))
