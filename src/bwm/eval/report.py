"""Table 3 style reports, per-clip CSV / JSON, and the Figure 6 radius sweep plot."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from bwm.report import markdown_table

SPLIT_NAMES = {"standard": "Standard", "terrain": "Terrain", "ood": "OOD", "fall": "Fall"}

# Which metrics decide which split (paper 4.1 and Table 3).
SPLIT_COLUMNS: dict[str, tuple[tuple[str, str], ...]] = {
    "standard": (("mpkpe_mm", "MPKPE"), ("root_vel_mm_s", "RootVel"), ("success", "SR")),
    "terrain": (("mpkpe_mm", "MPKPE"), ("root_pos_mm", "RootPos"), ("success", "SR")),
    "ood": (("mpkpe_mm", "MPKPE"), ("success", "SR")),
    "fall": (("success", "SR†"), ("jerk_rad_s3", "Jerk")),
}


def summarize(rows: list[dict]) -> dict[str, float]:
    """Means over clips of every numeric metric; SR in percent."""
    if not rows:
        return {}
    keys = [k for k, v in rows[0].items() if isinstance(v, float)]
    out = {k: sum(r[k] for r in rows) / len(rows) for k in keys}
    out["success"] *= 100.0
    out["clips"] = float(len(rows))
    return out


def table3(results: dict[str, dict[str, list[dict]]]) -> str:
    """Markdown table: one row per policy, the deciding metrics of each split evaluated."""
    splits = [s for s in SPLIT_COLUMNS if any(s in r for r in results.values())]
    header = ["policy"] + [
        f"{SPLIT_NAMES[s]} {label}" for s in splits for _, label in SPLIT_COLUMNS[s]
    ]
    rows = []
    for policy, per_split in results.items():
        row: list[object] = [policy]
        for s in splits:
            means = summarize(per_split.get(s, []))
            row += [means.get(key, math.nan) for key, _ in SPLIT_COLUMNS[s]]
        rows.append(row)
    note = (
        "MPKPE, RootPos in mm, RootVel in mm/s, Jerk in rad/s^3, SR in %. SR† on Fall is a "
        "recovery rate."
    )
    return markdown_table(header, rows) + "\n" + note


def write_rows(results: dict[str, dict[str, list[dict]]], out: Path) -> tuple[Path, Path]:
    """Per-clip rows of every policy and split as CSV and JSON."""
    out.mkdir(parents=True, exist_ok=True)
    flat = [{"split": s, **r} for per in results.values() for s, rows in per.items() for r in rows]
    json_path, csv_path = out / "eval_clips.json", out / "eval_clips.csv"
    json_path.write_text(json.dumps(flat, indent=1) + "\n")
    if flat:
        with open(csv_path, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(flat[0]))
            writer.writeheader()
            writer.writerows(flat)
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
