"""Annotation never replaces boxes someone knew (a capture's real boxes) in a manifest."""

from __future__ import annotations

from bwm.motion.corpus import ClipEntry, Corpus, load_corpus, save_corpus
from bwm.terrain import Box, Terrain, save_terrain
from bwm.terrain.corpus_run import ClipOutcome, known_boxes, update_manifest


def _box(z_top: float) -> Box:
    return Box(center=[0, 0, z_top / 2], quat=[1, 0, 0, 0], half_extents=[0.5, 0.5, z_top / 2])


def _entry(name: str, terrain: str | None, label: str | None) -> ClipEntry:
    return ClipEntry(
        name=name, motion=f"{name}.npz", num_frames=10, duration_s=0.2, terrain=terrain, label=label
    )


def test_known_boxes_stay_and_annotations_are_replaced(tmp_path):
    save_terrain(Terrain(boxes=(_box(0.7),), source="capture"), tmp_path / "real.terrain.json")
    earlier = Terrain(boxes=(_box(0.6),), params={"cfg": {"contact_links": []}, "label": "other"})
    save_terrain(earlier, tmp_path / "old.terrain.json")
    corpus = Corpus(
        root=tmp_path,
        robot="g1",
        clips=(
            _entry("climb", "real.terrain.json", "platform"),
            _entry("annotated", "old.terrain.json", "other"),
            _entry("flat", None, None),
            _entry("crawl", "ramp.obj", "platform"),
        ),
    )
    assert [known_boxes(corpus, c.name) for c in corpus.clips] == [True, False, False, False]
    out = tmp_path / "ann"
    outcomes = [
        ClipOutcome(c.name, "done", label="seat", boxes=1, out_path=str(out / f"{c.name}.json"))
        for c in corpus.clips
    ]
    manifest = tmp_path / "manifest.json"
    save_corpus(corpus, manifest)
    after = load_corpus(manifest)
    update_manifest(after, outcomes, manifest)
    got = {c.name: (c.terrain, c.label) for c in load_corpus(manifest).clips}
    assert got["climb"] == ("real.terrain.json", "platform")  # the real boxes: untouched
    assert got["annotated"] == ("ann/annotated.json", "seat")  # an annotation: replaced
    assert got["flat"] == ("ann/flat.json", "seat")
    assert got["crawl"] == ("ann/crawl.json", "seat")  # a mesh cannot be played: boxes instead


def test_a_clip_on_known_boxes_is_annotated_against_them(tmp_path, g1_model):
    from bwm.cli.annotate import annotate_known
    from bwm.motion.io import write_npz
    from bwm.synth import make_clip

    clip = make_clip("step", 0)  # a clean procedural step: its true box is recovered
    write_npz(tmp_path / "step.npz", clip.motion, g1_model)
    save_terrain(clip.terrain, tmp_path / "step.terrain.json")
    entry = ClipEntry(
        name="step",
        motion="step.npz",
        num_frames=clip.motion.num_frames,
        duration_s=clip.motion.duration_s,
        terrain="step.terrain.json",
        label="platform",
    )
    flat = _entry("other", None, None)  # no known boxes: not annotated here
    corpus = Corpus(root=tmp_path, robot="g1", clips=(entry, flat))
    n = len(clip.terrain.boxes)
    text = annotate_known(corpus, tmp_path / "out")
    picture = tmp_path / "out" / "step.png"
    assert text == f"step: {n} of {n} real boxes recovered, 0 spurious (picture {picture})"
    assert (tmp_path / "out" / "step.png").is_file()
