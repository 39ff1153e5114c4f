"""`bwm retarget`: human captures to G1 clips in a corpus folder."""

from __future__ import annotations

from pathlib import Path

from bwm.errors import BwmInputError
from bwm.retarget.batch import REPORT_NAME, retarget_files
from bwm.retarget.config import default_config


def retarget(
    inputs: list[Path],
    /,
    out: Path,
    height_m: float | None = None,
    fps: float = 50.0,
    workers: int | None = None,
    progress: bool = True,
) -> int:
    """Retarget human motion to the G1 (causal differential IK) and write a corpus.

    Inputs: joint-position .npz (`global_joint_positions` (T, J, 3) + `height`), OMOMO .pt
    (SMPL-H tensors, read tensors-only) and .bvh. Writes one bwm .npz per input, extends
    OUT/manifest.json and writes OUT/retarget_report.json with the findings. A file that
    cannot be used is reported; the others go on (exit status 1 if any failed).

    Args:
        inputs: Human capture files.
        out: Corpus folder.
        height_m: The performer's height, for files that do not store one (default: an
            estimate from the skeleton).
        fps: Frame rate of the written clips.
        workers: Processes (default: one per CPU, at most one per file).
        progress: Show a progress bar.
    """
    if not inputs:
        raise BwmInputError(None, "no input files", "pass one or more .npz, .pt or .bvh files")
    if height_m is not None and not 0.5 < height_m < 2.5:
        raise BwmInputError(None, f"--height-m {height_m}", "give the height in metres")
    if not 1.0 <= fps <= 1000.0:
        raise BwmInputError(None, f"--fps {fps}", "give a frame rate in Hz, e.g. 50")
    results = retarget_files(
        list(inputs),
        out,
        default_config(),
        height_m=height_m,
        fps=fps,
        workers=workers,
        progress=progress,
    )
    failed = 0
    for r in results:
        if r.error is not None:
            failed += 1
            print(f"skipped {r.error}")
            continue
        assert r.clip is not None  # a result without an error has its clip
        note = f" ({'; '.join(r.findings)})" if r.findings else ""
        print(
            f"{r.path} -> {r.clip.motion}: {r.clip.num_frames} frames, height "
            f"{r.height_m:.2f} m ({r.height_from}){note}"
        )
    print(
        f"{len(results) - failed} of {len(results)} retargeted into {out / 'manifest.json'}; "
        f"findings in {out / REPORT_NAME}"
    )
    return 1 if failed else 0
