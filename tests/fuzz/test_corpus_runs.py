"""Corpus runs over damaged files: each bad clip is reported, the others are processed."""

from __future__ import annotations

import dataclasses
import json
import os
import pickle

import numpy as np
import pytest
from tests.conftest import standing_motion

from bwm.cli import main
from bwm.motion.corpus import ClipEntry, Corpus, load_corpus, save_corpus
from bwm.motion.io import write_motion


class _Marker:
    def __init__(self, path) -> None:
        self.path = path

    def __reduce__(self):
        return (os.system, (f"touch {self.path}",))


@pytest.fixture
def files(tmp_path, g1, g1_model):
    """Two good clips and four bad ones, by name."""
    out = {}
    for i in range(2):
        m = dataclasses.replace(standing_motion(g1, num_frames=40), name=f"good{i}")
        out[m.name] = tmp_path / f"{m.name}.npz"
        write_motion(out[m.name], m, g1_model)
    good = out["good0"].read_bytes()
    out["truncated"] = tmp_path / "truncated.npz"
    out["truncated"].write_bytes(good[: len(good) // 3])
    out["empty"] = tmp_path / "empty.pkl"
    out["empty"].write_bytes(b"")
    out["marker"] = tmp_path / "marker.pkl"
    out["marker"].write_bytes(pickle.dumps({"fps": 50.0, "dof_pos": _Marker(tmp_path / "M")}))
    with np.load(out["good0"]) as f:
        fields = {k: f[k] for k in f.files}
    out["strings"] = tmp_path / "strings.npz"
    np.savez(out["strings"], **{**fields, "joint_pos": fields["joint_pos"].astype(str)})
    return out


BAD = ("truncated", "empty", "marker", "strings")


def test_import_reports_each_bad_file_and_imports_the_rest(files, tmp_path, capsys):
    out = tmp_path / "corpus"
    assert main(["motion", "import", *map(str, files.values()), "--out", str(out)]) == 1
    text = capsys.readouterr().out
    assert "2 of 6 imported" in text and "Traceback" not in text
    assert all(str(files[b]) in text for b in BAD)
    assert sorted(c.name for c in load_corpus(out / "manifest.json").clips) == ["good0", "good1"]
    assert not (tmp_path / "M").exists()


def test_annotate_reports_each_bad_file_and_annotates_the_rest(files, tmp_path, capsys):
    out = tmp_path / "terrain"
    assert main(["annotate", *map(str, files.values()), "--out", str(out)]) == 1
    text = capsys.readouterr().out
    assert "4 failed" in text and "Traceback" not in text
    assert all((out / f"good{i}.terrain.json").is_file() for i in range(2))
    assert not (tmp_path / "M").exists()


def test_build_splits_leaves_out_the_bad_clips(files, tmp_path, capsys):
    root = tmp_path
    entries = tuple(
        ClipEntry(name=n, motion=p.name, num_frames=40, duration_s=0.78) for n, p in files.items()
    )
    save_corpus(Corpus(root=root, robot="g1", clips=entries), root / "manifest.json")
    out = tmp_path / "splits"
    assert main(["eval", "build-splits", str(root / "manifest.json"), "--out", str(out)]) == 1
    text = capsys.readouterr().out
    assert all(f"skipped {b}" in text for b in BAD) and "Traceback" not in text
    meta = json.loads((out / "splits.json").read_text())
    assert sorted(meta["skipped"]) == sorted(BAD)
    names = {
        c.name
        for s in ("standard", "fall", "train")
        for c in load_corpus(out / s / "manifest.json").clips
    }
    assert names == {"good0", "good1"}
    assert not (tmp_path / "M").exists()


@pytest.mark.parametrize(
    "text", [None, "", "{", "[]", '{"splits": {}}', '{"splits": {"standard": 3}}']
)
def test_a_bad_split_file_gives_one_clear_error(tmp_path, text, capsys):
    if text is not None:
        (tmp_path / "splits.json").write_text(text)
    assert main(["eval", "missing.pt", "--split-dir", str(tmp_path), "--splits", "standard"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "splits.json" in err and "build-splits" in err
