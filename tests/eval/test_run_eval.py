"""`bwm eval` end to end on a tiny split folder: rows, paper rows, notes, the run record."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bwm.cli.eval import run_eval
from bwm.errors import BwmInputError
from bwm.eval.config import EvalCfg
from bwm.eval.splits import build_splits
from bwm.motion.corpus import ClipEntry, Corpus
from bwm.motion.io import write_npz
from bwm.motion.motion import Motion


@pytest.fixture(scope="module")
def split_dir(g1, g1_model, tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny")
    clips = []
    for name, frames in (("a", 30), ("b", 30), ("c", 30), ("d", 30)):
        m = Motion(
            name=name,
            fps=50.0,
            root_pos_w=np.tile([0.0, 0.0, g1.default_root_height_m], (frames, 1)),
            root_quat_w=np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1)),
            joint_pos=np.tile(g1.default_joint_pos_rad, (frames, 1)),
            joint_names=g1.joint_names,
        )
        write_npz(root / f"{name}.npz", m, g1_model)
        clips.append(ClipEntry(name=name, motion=f"{name}.npz", num_frames=frames, duration_s=0.58))
    build_splits(Corpus(root=root, robot="g1", clips=tuple(clips)), root / "splits")
    return root / "splits"


def test_table3_has_hold_the_paper_rows_and_the_criterion(split_dir, tmp_path, capsys):
    cfg = EvalCfg(workers=1, push_seeds=2)
    splits = ["standard", "terrain", "ood"]
    results = run_eval([], split_dir, splits, cfg, tmp_path, perturb=True)
    assert list(results) == ["hold"]  # hold is always a row
    out = capsys.readouterr().out
    assert "| hold " in out and "SONIC (paper, other corpus and simulator)" in out
    assert "GigaBrain-WBC-0.5 (paper, other corpus and simulator)" in out
    assert "pose_error_m 0.25" in out and "profile 'eval' (torque actuation, 1000 Hz" in out
    assert "Criterion sonic: anchor_height_m 0.25, anchor_ori_sq_rad2 1.0" in out
    assert "| OOD SR | OOD SR (SONIC) | OOD SR (H-GPT) |" in out
    assert "under pelvis pushes (2 seeds per clip)" in out
    assert "No clips in split(s) ['terrain']" in out  # the flat corpus has no terrain
    record = json.loads((tmp_path / "eval.json").read_text())
    assert record["meta"]["physics"]["actuation"] == "torque"
    assert record["meta"]["thresholds"]["displacement_error_m"] == 0.5
    criteria = record["meta"]["criteria"]
    assert criteria["humanoid-gpt"] == {"height_m": 0.25, "rotation_rad": 1.0}
    assert criteria["bwm"]["heading_error_rad"] == 0.5 and record["meta"]["criteria_shown"]
    rows = record["rows"]
    assert {r["split"] for r in rows} == {"standard", "standard_perturbed", "ood"}
    # OOD rows: survival, MPKPE against the plausible reference and against the one given.
    ood = [r for r in rows if r["split"] == "ood"]
    assert len(ood) == 2 and all(
        {"frozen", "mpkpe_given_mm", "success_sonic"} <= set(r) for r in ood
    )
    assert all(r["policy"] == "hold" for r in rows)
    assert sorted(r["push_seed"] for r in rows if r["split"] == "standard_perturbed") == [0, 1]
    clips = json.loads((tmp_path / "eval_clips.json").read_text())
    assert {"failed_term", "failed_at_s", "mpkpe_w_mm"} <= set(clips[0])
    # hold has no training record: nothing flagged, and the notes say so.
    assert "No training record (nothing can be flagged): hold" in out
    assert all(r["in_training"] is False for r in rows)


def test_an_unknown_policy_is_one_clear_error(split_dir, tmp_path):
    with pytest.raises(BwmInputError, match="neither `hold`, a peer tracker nor a checkpoint"):
        run_eval(["no-such-policy"], split_dir, ["standard"], EvalCfg(workers=1), tmp_path)
