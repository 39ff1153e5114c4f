"""`bwm retarget`: a corpus from captures, one bad file reported and the rest written."""

from __future__ import annotations

import json

import numpy as np
from tests.conftest import standing_motion
from tests.retarget.human import as_human

from bwm.cli import main
from bwm.motion.corpus import load_corpus
from bwm.motion.io import read_motion
from bwm.retarget.skeleton import ALL_KEYPOINTS


def test_retarget_writes_clips_manifest_and_report(g1, rt_model, tmp_path, capsys):
    human = as_human(rt_model, standing_motion(g1, num_frames=30))
    np.savez(
        tmp_path / "walk.npz",
        global_joint_positions=human.keypoints_w,
        height=1.32,
        fps=50.0,
        joint_names=np.array(ALL_KEYPOINTS),
    )
    (tmp_path / "broken.pt").write_bytes(b"not a tensor")
    out = tmp_path / "corpus"
    args = [str(tmp_path / "broken.pt"), str(tmp_path / "walk.npz"), "--out", str(out)]
    assert main(["retarget", *args, "--workers", "2", "--no-progress"]) == 1
    text = capsys.readouterr().out
    assert "broken.pt" in text and "1 of 2 retargeted" in text
    corpus = load_corpus(out / "manifest.json")
    assert [c.name for c in corpus.clips] == ["walk"]
    clip = read_motion(corpus.path(corpus.clips[0].motion), g1.joint_names, fps=None)
    assert clip.fps == 50.0 and clip.num_frames == 30
    report = json.loads((out / "retarget_report.json").read_text())["files"]
    assert report[0]["error"] and report[1]["height_from"] == "file"


def test_a_retargeted_clip_imports_and_annotates_like_any_other(g1, rt_model, tmp_path, capsys):
    human = as_human(rt_model, standing_motion(g1, num_frames=40))
    np.savez(
        tmp_path / "take.npz",
        global_joint_positions=human.keypoints_w,
        height=1.32,
        fps=50.0,
        joint_names=np.array(ALL_KEYPOINTS),
    )
    out = tmp_path / "retargeted"
    assert main(["retarget", str(tmp_path / "take.npz"), "--out", str(out), "--no-progress"]) == 0
    corpus = tmp_path / "corpus"
    assert main(["motion", "import", str(out / "take.npz"), "--out", str(corpus)]) == 0
    manifest = corpus / "manifest.json"
    assert main(["annotate", str(manifest), "--out", str(tmp_path / "terrain")]) == 0
    assert "1 done, 0 skipped, 0 overflow, 0 failed" in capsys.readouterr().out
    assert load_corpus(manifest).clips[0].label == "flat"
