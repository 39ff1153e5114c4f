"""Corpus runs: outputs, idempotent re-runs, a corrupt clip, the manifest, the CLI."""

from __future__ import annotations

import os

import numpy as np
import pytest

from bwm.cli import main
from bwm.motion.corpus import ClipEntry, Corpus, load_corpus, save_corpus
from bwm.motion.io import write_npz
from bwm.synth import make_clip
from bwm.terrain import load_terrain
from bwm.terrain.annotate import AnnotateCfg
from bwm.terrain.corpus_run import ClipJob, annotate_clip, run_jobs, summary


@pytest.fixture(scope="module")
def corpus(tmp_path_factory, g1_model):
    root = tmp_path_factory.mktemp("corpus")
    entries = []
    for kind in ("step", "flat"):
        clip = make_clip(kind, 0)
        write_npz(root / f"{kind}.npz", clip.motion, g1_model)
        entries.append(
            ClipEntry(
                name=kind,
                motion=f"{kind}.npz",
                num_frames=clip.motion.num_frames,
                duration_s=clip.motion.duration_s,
            )
        )
    (root / "broken.npz").write_bytes(b"not a zip file")
    entries.append(ClipEntry(name="broken", motion="broken.npz", num_frames=10, duration_s=0.2))
    manifest = root / "manifest.json"
    save_corpus(Corpus(root=root, robot="g1", clips=tuple(entries)), manifest)
    return manifest


def test_corrupt_clip_is_reported_and_the_rest_annotated(corpus, tmp_path):
    jobs = [
        ClipJob(n, str(corpus.parent / f"{n}.npz"), str(tmp_path / f"{n}.json"))
        for n in ("step", "broken", "flat")
    ]
    outcomes = run_jobs(jobs, AnnotateCfg(), progress=False)
    assert [o.status for o in outcomes] == ["done", "failed", "done"]
    assert [o.label for o in outcomes] == ["platform", None, "flat"]
    assert "broken" in summary(outcomes) and "1 failed" in summary(outcomes)
    assert load_terrain(tmp_path / "step.json").boxes
    assert "<geom" in (tmp_path / "step.xml").read_text()


def test_rerun_skips_up_to_date_outputs_and_redoes_changed_ones(corpus, tmp_path):
    job = ClipJob("flat", str(corpus.parent / "flat.npz"), str(tmp_path / "flat.json"))
    assert annotate_clip(job, AnnotateCfg()).status == "done"
    stamp = os.stat(job.out_path).st_mtime_ns
    assert annotate_clip(job, AnnotateCfg()).status == "skipped"
    assert os.stat(job.out_path).st_mtime_ns == stamp
    assert annotate_clip(job, AnnotateCfg(drift_m=0.04)).status == "done"  # New parameters.


def test_cli_annotates_a_corpus_and_updates_its_manifest(corpus, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["annotate", str(corpus), "--out", str(out), "--plot"])
    assert code == 1  # The broken clip fails the run, after the others were done.
    updated = load_corpus(corpus)
    assert updated.clip("step").label == "platform" and updated.clip("flat").label == "flat"
    assert updated.clip("broken").label is None
    assert load_terrain(updated.path(updated.clip("step").terrain)).boxes
    assert (out / "step.png").stat().st_size > 1000
    printed = capsys.readouterr().out
    assert "1 failed" in printed
    if "no 3D pictures" not in printed:  # Offscreen OpenGL is there: the 3D strip is too.
        assert (out / "step_3d.png").stat().st_size > 1000


def test_a_clip_over_the_box_budget_is_reported_and_kept_out_of_the_manifest(
    corpus, tmp_path, g1_model
):
    clip = make_clip("stairs", 0)
    write_npz(tmp_path / "stairs.npz", clip.motion, g1_model)
    job = ClipJob("stairs", str(tmp_path / "stairs.npz"), str(tmp_path / "stairs.json"))
    cfg = AnnotateCfg(max_boxes=1)
    outcome = annotate_clip(job, cfg)
    assert outcome.status == "overflow" and "1 slots" in outcome.error
    assert load_terrain(job.out_path).params["overflow"] == outcome.boxes - 1
    assert annotate_clip(job, cfg).status == "overflow"  # Also when up to date.
    assert "1 overflow" in summary([outcome])


def test_two_workers_give_the_same_boxes(corpus, tmp_path):
    jobs = [
        ClipJob(n, str(corpus.parent / f"{n}.npz"), str(tmp_path / f"{w}{n}.json"))
        for w in ("a", "b")
        for n in ("step",)
    ]
    serial = run_jobs(jobs[:1], AnnotateCfg(), workers=1, progress=False)
    pooled = run_jobs(jobs[1:], AnnotateCfg(), workers=2, progress=False)
    assert serial[0].status == pooled[0].status == "done"
    a, b = (load_terrain(j.out_path).arrays()[0] for j in jobs)
    np.testing.assert_allclose(a, b)


def test_ray_backend_runs_the_same_function(corpus, tmp_path):
    pytest.importorskip("ray")
    job = ClipJob("flat", str(corpus.parent / "flat.npz"), str(tmp_path / "flat.json"))
    (outcome,) = run_jobs([job], AnnotateCfg(), workers=1, backend="ray", progress=False)
    assert outcome.status == "done"
