"""Table 3 style reports, per-clip CSV / JSON, and the Figure 6 radius sweep plot."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path

from bwm.atomic import atomic_write, atomic_write_text
from bwm.eval.config import CRITERIA, success_key
from bwm.report import markdown_table

SPLIT_NAMES = {"standard": "Standard", "terrain": "Terrain", "ood": "OOD", "fall": "Fall"}

# Which metrics decide which split (paper 4.1 and Table 3).
SPLIT_COLUMNS: dict[str, tuple[tuple[str, str], ...]] = {
    "standard": (("mpkpe_mm", "MPKPE"), ("root_vel_mm_s", "RootVel"), ("success", "SR")),
    "terrain": (("mpkpe_mm", "MPKPE"), ("root_pos_mm", "RootPos"), ("success", "SR")),
    "ood": (("mpkpe_mm", "MPKPE"), ("success", "SR")),
    "fall": (("success", "SR†"), ("jerk_rad_s3", "Jerk")),
}


PAPER_TABLE3: dict[str, dict[str, dict[str, float]]] = {
    # paper Table 3: MuJoCo sim-to-sim on the paper's own corpus (AMASS, Bones-Seed,
    # MotionMillion), simulator settings and success criterion; the scale of the goal only.
    "GigaBrain-WBC-0.5": {
        "standard": {"mpkpe_mm": 76.6, "root_vel_mm_s": 211.1, "success": 96.3},
        "terrain": {"mpkpe_mm": 93.3, "root_pos_mm": 100.7, "success": 81.3},
        "ood": {"mpkpe_mm": 158.0, "success": 83.1},
        "fall": {"success": 99.3, "jerk_rad_s3": 1050.6},
    },
    "SONIC": {
        "standard": {"mpkpe_mm": 82.3, "root_vel_mm_s": 189.6, "success": 94.1},
        "terrain": {"mpkpe_mm": 331.2, "root_pos_mm": 294.7, "success": 15.3},
        "ood": {"mpkpe_mm": 327.6, "success": 50.0},
        "fall": {"success": 5.9, "jerk_rad_s3": 1295.5},
    },
    "HoloMotion-1": {
        "standard": {"mpkpe_mm": 109.4, "root_vel_mm_s": 121.3, "success": 89.0},
        "terrain": {"mpkpe_mm": 330.0, "root_pos_mm": 280.7, "success": 18.7},
        "ood": {"mpkpe_mm": 248.7, "success": 67.7},
        "fall": {"success": 0.7, "jerk_rad_s3": 2000.0},
    },
    "Humanoid-GPT": {
        "standard": {"mpkpe_mm": 90.9, "root_vel_mm_s": 205.8, "success": 91.9},
        "terrain": {"mpkpe_mm": 283.3, "root_pos_mm": 326.7, "success": 14.0},
        "ood": {"mpkpe_mm": 208.0, "success": 70.6},
        "fall": {"success": 2.9, "jerk_rad_s3": 3598.1},
    },
}
"""The paper's own Table 3 rows, printed under the measured ones."""
PAPER_SPLIT_CLIPS = {"standard": 136, "terrain": 150, "ood": 136, "fall": 136}  # paper 4.1
"""Clips per split in the paper's benchmark (AMASS, Bones-Seed, MotionMillion test sets)."""
PAPER_MARK = "(paper, other corpus and simulator)"
CRITERION_LABELS = {"bwm": "", "sonic": " (SONIC)", "humanoid-gpt": " (H-GPT)"}
"""What follows `SR` in a column judged by each criterion (bwm's own is plain `SR`)."""
PERCENT_KEYS = (*(success_key(c) for c in CRITERIA), "fell", "frozen")


def summarize(rows: list[dict]) -> dict[str, float]:
    """Means over clips of every metric numeric in all rows; SR and fall rate in percent."""
    if not rows:
        return {}
    keys = [k for k, v in rows[0].items() if isinstance(v, float)]
    keys = [k for k in keys if all(isinstance(r.get(k), float) for r in rows)]
    out = {k: sum(r[k] for r in rows) / len(rows) for k in keys}
    for k in PERCENT_KEYS:
        if k in out:
            out[k] *= 100.0
    out["clips"] = float(len(rows))
    return out


def split_columns(split: str, criteria: Sequence[str] = CRITERIA) -> list[tuple[str, str]]:
    """(row key, column label) of a split's Table 3 columns, SR once per criterion."""
    out = []
    for key, label in SPLIT_COLUMNS[split]:
        if key != "success":
            out.append((key, label))
            continue
        out += [(success_key(c), label + CRITERION_LABELS[c]) for c in criteria]
    return out


def table3(
    results: dict[str, dict[str, list[dict]]],
    notes: Sequence[str] = (),
    paper_rows: bool = False,
    criteria: Sequence[str] = CRITERIA,
) -> str:
    """Markdown table: one row per policy, the deciding metrics of each split evaluated.

    SR is printed once per criterion of `criteria` (in `CRITERIA` order: ours first). With
    `paper_rows` the paper's own rows follow the measured ones, marked as such, their SR in
    the plain `SR` column; `notes` are printed under the table (thresholds, physics, what was
    not held out).
    """
    criteria = [c for c in CRITERIA if c in criteria]
    splits = [s for s in SPLIT_COLUMNS if any(s in r for r in results.values())]
    columns = {s: split_columns(s, criteria) for s in splits}
    header = ["policy"] + [f"{SPLIT_NAMES[s]} {label}" for s in splits for _, label in columns[s]]
    rows = []
    for policy, per_split in results.items():
        row: list[object] = [policy]
        for s in splits:
            means = summarize(per_split.get(s, []))
            row += [means.get(key, math.nan) for key, _ in columns[s]]
        rows.append(row)
    if paper_rows:
        for name, per_split in PAPER_TABLE3.items():
            row = [f"{name} {PAPER_MARK}"]
            for s in splits:
                # The paper reports one SR per split, under its own criterion: "-" elsewhere.
                row += [per_split[s].get(key, "-") for key, _ in columns[s]]
            rows.append(row)
    note = (
        "MPKPE (about each side's root; on OOD about the plausible reference), RootPos in mm, "
        "RootVel in mm/s, Jerk in rad/s^3, SR in %. SR is bwm's criterion; on OOD it is "
        "survival (never down, never frozen while the reference moves). SR (SONIC) and "
        "SR (H-GPT) are those trackers' own evaluation terminations (on OOD against the "
        "reference as given). SR† on Fall is a recovery rate under each criterion."
    )
    return "\n".join([markdown_table(header, rows), note, *notes])


def perturb_table(results: dict[str, list[dict]], criteria: Sequence[str] = CRITERIA) -> str:
    """Falls (absolute: the robot down) under random pelvis pushes, one row per policy."""
    criteria = [c for c in CRITERIA if c in criteria]
    sr = [(success_key(c), f"SR{CRITERION_LABELS[c]} %") for c in criteria]
    header = ["policy", "rollouts", "falls", "fall %", *(label for _, label in sr), "MPKPE"]
    rows = []
    for policy, clips in results.items():
        means = summarize(clips)
        falls = sum(int(r["fell"]) for r in clips)
        row = [policy, len(clips), falls, means.get("fell", math.nan)]
        row += [means.get(key, math.nan) for key, _ in sr]
        rows.append([*row, means.get("mpkpe_mm", math.nan)])
    return markdown_table(header, rows)


def write_rows(
    results: dict[str, dict[str, list[dict]]], out: Path, meta: dict | None = None
) -> tuple[Path, Path]:
    """Per-clip rows of every policy and split as CSV and JSON.

    `eval_clips.json` is the flat list of rows; with `meta`, `eval.json` holds the same rows
    under "rows" beside "meta" (physics, thresholds, what each policy trained in).
    """
    out.mkdir(parents=True, exist_ok=True)
    flat = [{"split": s, **r} for per in results.values() for s, rows in per.items() for r in rows]
    json_path, csv_path = out / "eval_clips.json", out / "eval_clips.csv"
    atomic_write_text(json_path, json.dumps(flat, indent=1) + "\n")
    if meta is not None:
        atomic_write_text(out / "eval.json", json.dumps({"meta": meta, "rows": flat}, indent=1))
    if flat:
        fields = list(dict.fromkeys(k for r in flat for k in r))

        def write(path: Path) -> None:
            with open(path, "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=fields)
                writer.writeheader()
                writer.writerows(flat)

        atomic_write(csv_path, write)
    return csv_path, json_path


def sweep_plot(radii: list[float], mpkpe: list[float], ood_sr: list[float], path: Path) -> Path:
    """Figure 6: Standard MPKPE and OOD SR against R_safe; the unfiltered limit dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    finite = [i for i, r in enumerate(radii) if math.isfinite(r)]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([radii[i] for i in finite], [mpkpe[i] for i in finite], "o-", color="C0")
    ax.set_xlabel("R_safe")
    ax.set_ylabel("Standard MPKPE (mm)", color="C0")
    ax2 = ax.twinx()
    ax2.plot([radii[i] for i in finite], [ood_sr[i] for i in finite], "s-", color="C3")
    ax2.set_ylabel("OOD SR (%)", color="C3")
    for i, r in enumerate(radii):
        if not math.isfinite(r):
            ax.axhline(mpkpe[i], color="C0", ls="--", lw=1, label="unfiltered MPKPE")
            ax2.axhline(ood_sr[i], color="C3", ls="--", lw=1, label="unfiltered OOD SR")
    if 3.0 in radii:
        ax.axvline(3.0, color="gray", lw=0.8, ls=":")
    ax.set_title("Robustness vs precision (Figure 6)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
