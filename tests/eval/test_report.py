"""Table 3 layout, the per-split summaries, per-clip files and the sweep plot."""

from __future__ import annotations

import json
import math

import pytest

from bwm.eval.report import summarize, sweep_plot, table3, write_rows


def _row(mpkpe, success, **kw):
    return {
        "clip": "c",
        "policy": "p",
        "mpkpe_mm": mpkpe,
        "success": success,
        "root_vel_mm_s": 10.0,
        "root_pos_mm": 20.0,
        "jerk_rad_s3": 5.0,
        **kw,
    }


def test_summary_means_and_sr_in_percent():
    means = summarize([_row(100.0, 1.0), _row(50.0, 0.0)])
    assert means["mpkpe_mm"] == 75.0 and means["success"] == 50.0 and means["clips"] == 2.0


def test_table3_shows_the_deciding_metrics_of_each_split():
    results = {
        "bwm": {"standard": [_row(80.0, 1.0)], "ood": [_row(150.0, 0.0)]},
        "mlp": {"standard": [_row(90.0, 0.0)]},
    }
    lines = table3(results, criteria=("bwm",)).splitlines()
    header = [c.strip() for c in lines[0].split("|")[1:-1]]
    assert header == [
        "policy",
        "Standard MPKPE",
        "Standard RootVel",
        "Standard SR",
        "OOD MPKPE",
        "OOD SR",
    ]
    bwm, mlp = (line.split("|")[1:-1] for line in lines[2:4])
    assert [c.strip() for c in bwm] == ["bwm", "80.0", "10.0", "100.0", "150.0", "0"]
    assert mlp[4].strip() == "nan"  # not evaluated on OOD


def test_table3_prints_sr_under_each_criterion_ours_first():
    row = _row(80.0, 1.0, success_sonic=0.0, success_humanoid_gpt=1.0)
    results = {"bwm": {"standard": [row, _row(80.0, 0.0, success_sonic=1.0)], "fall": [row]}}
    lines = table3(results, criteria=("humanoid-gpt", "bwm", "sonic")).splitlines()
    header = [c.strip() for c in lines[0].split("|")[1:-1]]
    assert header[3:6] == ["Standard SR", "Standard SR (SONIC)", "Standard SR (H-GPT)"]
    assert header[6:] == ["Fall SR†", "Fall SR† (SONIC)", "Fall SR† (H-GPT)", "Fall Jerk"]
    cells = [c.strip() for c in lines[2].split("|")[1:-1]]
    assert cells[3:6] == ["50.0", "50.0", "nan"]  # the second row has no H-GPT verdict
    sonic_only = table3(results, criteria=("sonic",)).splitlines()[0]
    assert "SR (SONIC)" in sonic_only and "Standard SR |" not in sonic_only


def test_per_clip_rows_and_plot(tmp_path):
    results = {"bwm": {"standard": [_row(80.0, 1.0)]}}
    csv_path, json_path = write_rows(results, tmp_path)
    assert json.loads(json_path.read_text())[0]["split"] == "standard"
    assert csv_path.read_text().splitlines()[0].startswith("split,clip,policy")
    png = sweep_plot(
        [1.0, 3.0, math.inf], [120.0, 90.0, 80.0], [80.0, 70.0, 60.0], tmp_path / "s.png"
    )
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("bad", [[], None])
def test_empty_summary(bad):
    assert summarize(bad or []) == {}
