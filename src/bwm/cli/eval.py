"""`bwm eval`, `bwm eval build-splits`, `bwm sweep`: paper 4.1, Table 3 and Figure 6."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Literal

from bwm.errors import BwmInputError
from bwm.eval.report import summarize, sweep_plot, table3, write_rows
from bwm.eval.rollout import EvalCfg, evaluate
from bwm.eval.splits import SPLITS, SplitCfg, build_splits, load_split
from bwm.filter import R_SAFE
from bwm.motion.corpus import load_corpus


def build_splits_cmd(
    corpus: Path, /, out: Path, seed: int = 0, standard_fraction: float = 0.25
) -> int:
    """Write the Standard, Terrain, OOD and Fall manifests (and the training remainder).

    An unreadable clip is reported and left out, the others are split (exit code 1).

    Args:
        corpus: Corpus manifest.
        out: Folder for the split manifests and the OOD clips.
        seed: Seed of the hold-out and of the OOD generators.
        standard_fraction: Fraction of flat clips held out as Standard.
    """
    skipped = []

    def report(name: str, exc: BwmInputError) -> None:
        skipped.append(name)
        print(f"skipped {name}: {exc}")

    cfg = SplitCfg(seed=seed, standard_fraction=standard_fraction)
    splits = build_splits(load_corpus(corpus), out, cfg, on_skip=report)
    for name, split in splits.items():
        print(f"{name:9} {len(split.clips):4d} clips  {split.duration_s:7.1f} s")
    print(
        f"wrote {out / 'splits.json'}"
        + (f" ({len(skipped)} unreadable clips left out)" if skipped else "")
    )
    return 1 if skipped else 0


def _parse_splits(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    unknown = [s for s in names if s not in SPLITS]
    if unknown:
        raise BwmInputError(None, f"unknown split(s) {unknown}", f"choose from {', '.join(SPLITS)}")
    return names


def run_eval(
    checkpoints: list[Path], split_dir: Path, splits: list[str], cfg: EvalCfg, out: Path
) -> dict[str, dict[str, list[dict]]]:
    """Evaluate each checkpoint on each split; print Table 3; write per-clip CSV and JSON."""
    results: dict[str, dict[str, list[dict]]] = {}
    for ckpt in checkpoints:
        per_split: dict[str, list[dict]] = {}
        for split in splits:
            corpus, fallen = load_split(split_dir, split)
            if corpus.clips:
                per_split[split] = evaluate(ckpt, corpus, fallen, cfg)
        name = per_split[next(iter(per_split))][0]["policy"] if per_split else str(ckpt)
        results[name] = per_split
    print(table3(results))
    csv_path, json_path = write_rows(results, out)
    print(f"per-clip rows: {csv_path}, {json_path}")
    return results


def eval_cmd(
    checkpoints: list[Path],
    /,
    split_dir: Path,
    splits: str = "standard,terrain,ood,fall",
    r_safe: float = R_SAFE,
    workers: int = 2,
    out: Path = Path("runs/eval"),
    backend: Literal["local", "ray"] = "local",
) -> int:
    """Score checkpoints on the splits of `bwm eval build-splits`, in MuJoCo on the CPU.

    Args:
        checkpoints: Checkpoints from `bwm train` (BWM or MLP baseline).
        split_dir: Folder written by `bwm eval build-splits`.
        splits: Comma-separated subset of standard, terrain, ood, fall.
        r_safe: Filter radius of BWM checkpoints (inf: filter off).
        workers: Processes (or Ray tasks).
        out: Folder for the per-clip CSV and JSON.
        backend: A local process pool, or Ray (`RAY_ADDRESS` names a cluster).
    """
    cfg = EvalCfg(r_safe=r_safe, workers=workers, backend=backend)
    run_eval(checkpoints, split_dir, _parse_splits(splits), cfg, out)
    return 0


def sweep_cmd(
    checkpoint: Path,
    /,
    split_dir: Path,
    radii: str = "1,1.5,2,3,4,6,inf",
    workers: int = 2,
    out: Path = Path("runs/sweep"),
) -> int:
    """Figure 6: Standard MPKPE and OOD SR of a BWM checkpoint against R_safe.

    Args:
        checkpoint: A BWM checkpoint.
        split_dir: Folder written by `bwm eval build-splits`.
        radii: Comma-separated radii; `inf` is the unfiltered limit.
        workers: Processes.
        out: Folder for sweep.json and sweep.png.
    """
    values = [float(r) for r in radii.split(",")]
    standard, _ = load_split(split_dir, "standard")
    ood, _ = load_split(split_dir, "ood")
    mpkpe, sr = [], []
    for r in values:
        cfg = EvalCfg(r_safe=r, workers=workers)
        mpkpe.append(summarize(evaluate(checkpoint, standard, False, cfg))["mpkpe_mm"])
        sr.append(summarize(evaluate(checkpoint, ood, False, cfg))["success"])
        label = "inf" if math.isinf(r) else f"{r:g}"
        print(f"R_safe {label:>4}: Standard MPKPE {mpkpe[-1]:7.1f} mm  OOD SR {sr[-1]:5.1f} %")
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(
        json.dumps({"radii": radii.split(","), "standard_mpkpe_mm": mpkpe, "ood_sr": sr}, indent=1)
    )
    print(f"plot: {sweep_plot(values, mpkpe, sr, out / 'sweep.png')}")
    return 0
