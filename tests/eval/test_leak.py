"""The check of a checkpoint's training record: trained-on clips, crops, mirrors, groups."""

from __future__ import annotations

import dataclasses

import pytest
from tests.conftest import standing_motion

from bwm.eval.leak import (
    checkpoint_record,
    flag_corpus,
    index_record,
    leak_reasons,
    overlap_notes,
    policy_overlap,
)
from bwm.eval.splits import pinned_sides
from bwm.motion.augment import mirror
from bwm.motion.corpus import ClipEntry, Corpus
from bwm.motion.fingerprint import training_record
from bwm.motion.io import write_npz

# The shipped pinned Standard clips (their five names are checked in test_splits_groups.py).
PINNED_STANDARD = {g for g, side in pinned_sides().items() if side == "standard"}


def _corpus(root, motions, g1_model, groups=None) -> Corpus:
    root.mkdir(parents=True, exist_ok=True)
    clips = []
    for i, m in enumerate(motions):
        write_npz(root / f"{m.name}.npz", m, g1_model)
        clips.append(
            ClipEntry(name=m.name, motion=f"{m.name}.npz", num_frames=m.num_frames,
                      duration_s=m.duration_s, group=(groups or {}).get(m.name, ""))
        )  # fmt: skip
        assert i == len(clips) - 1
    return Corpus(root=root, robot="g1", clips=tuple(clips))


@pytest.fixture
def record(g1, g1_model, tmp_path):
    a = dataclasses.replace(standing_motion(g1, num_frames=150), name="a")
    b = dataclasses.replace(standing_motion(g1, num_frames=120, wiggle_rad=0.3), name="b")
    train = _corpus(tmp_path / "train", [a, b], g1_model, {"b": "capture:b"})
    return training_record(train), a


def test_a_trained_clip_its_crop_its_mirror_and_its_group_are_flagged(
    g1, g1_model, tmp_path, record
):
    rec, a = record
    assert [c["group"] for c in rec["clips"]] == ["a", "capture:b"]
    other = standing_motion(g1, num_frames=150, wiggle_rad=0.25)
    evaluated = [
        dataclasses.replace(a, name="a_again"),  # the same arrays under another name and path
        dataclasses.replace(a.slice(30, 90), name="a_crop"),  # a crop of 60 frames
        dataclasses.replace(mirror(a), name="a_mirrored"),
        dataclasses.replace(other, name="clean"),
        dataclasses.replace(other, name="b_retarget"),  # other arrays, the group of b
    ]
    split = _corpus(tmp_path / "eval", evaluated, g1_model, {"b_retarget": "capture:b"})
    flagged = flag_corpus(rec, split)
    assert set(flagged) == {"a_again", "a_crop", "a_mirrored", "b_retarget"}
    assert flagged["a_again"] == ["identical to training clip 'a'"]
    assert flagged["a_crop"][0].startswith("shares ") and "'a'" in flagged["a_crop"][0]
    assert flagged["a_mirrored"] == ["mirror image identical to training clip 'a'"]
    assert flagged["b_retarget"] == ["group 'capture:b' trained on"]
    # A mirrored training clip flags the original too.
    mirrored_rec = training_record(_corpus(tmp_path / "m", [mirror(a)], g1_model))
    assert leak_reasons(index_record(mirrored_rec), "a", a) == [
        "mirror image identical to training clip 'a__mirror'"
    ]


def test_a_clean_split_and_no_record_flag_nothing(g1, g1_model, tmp_path, record):
    rec, _ = record
    clean = _corpus(tmp_path / "c", [standing_motion(g1, num_frames=90, wiggle_rad=0.1)], g1_model)
    assert flag_corpus(rec, clean) == {}
    assert flag_corpus(None, clean) == {}
    assert policy_overlap("hold", {"standard": clean}) is None
    assert policy_overlap("holosoma-wbt", {"standard": clean}) is None


def test_notes_warn_per_policy_and_name_the_policies_without_a_record():
    lines = overlap_notes(
        {
            "student": {"standard": {"x": ["group 'x' trained on"]}, "ood": {}},
            "clean": {"standard": {}},
            "hold": None,
        }
    )
    assert lines[0] == (
        "WARNING: student was trained on 1 of the evaluated clips (rows marked in_training): "
        "x (group 'x' trained on)"
    )
    assert lines[1] == "clean: no evaluated clip is in its training record."
    assert lines[2].startswith("No training record (nothing can be flagged): hold ")


def test_the_pretrained_record_holds_the_training_split_and_not_standard(samples):
    rec = checkpoint_record("pretrained")
    assert rec is not None and len(rec["clips"]) == 35
    names = {c["name"] for c in rec["clips"]}
    assert not names & PINNED_STANDARD
    standard = dataclasses.replace(
        samples, clips=tuple(c for c in samples.clips if c.name in PINNED_STANDARD)
    )
    assert flag_corpus(rec, standard) == {}
    trained = dataclasses.replace(samples, clips=(samples.clip("walk_forward_loop_002__A022"),))
    assert set(flag_corpus(rec, trained)) == {"walk_forward_loop_002__A022"}
