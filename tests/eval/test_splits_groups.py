"""Splits hold out whole groups, and adding clips never moves an existing clip across them."""

from __future__ import annotations

import dataclasses
import json

import pytest
from tests.conftest import standing_motion

from bwm.eval.splits import (
    SplitCfg,
    build_splits,
    group_hash,
    held_out_groups,
    pinned_sides,
    read_meta,
)
from bwm.motion.augment import mirror, time_scaled
from bwm.motion.corpus import ClipEntry, Corpus, load_corpus
from bwm.motion.io import write_npz

PINNED_STANDARD = {
    "idle_turn_270_001__A048",
    "idle_turn_360_001__A047",
    "jog_backward_loop_003__A023",
    "jog_forward_loop_003__A021",
    "walk_arc_cw_loop_002__A046",
}


def _entry(name: str, group: str = "", label: str = "flat", terrain: str | None = None):
    return ClipEntry(
        name=name, motion=f"{name}.npz", num_frames=30, duration_s=0.58, label=label,
        terrain=terrain, group=group,
    )  # fmt: skip


def _sides(clips: list[ClipEntry], seed: int) -> dict[str, bool]:
    """Clip name -> held out, by the rule `build_splits` applies."""
    held, _ = held_out_groups(clips, SplitCfg(seed=seed))
    return {c.name: c.group_key in held for c in clips}


def test_group_hash_is_stable_and_uniform():
    # Fixed values: the rule must not change between versions or processes.
    assert group_hash(0, "standard", "a") == group_hash(0, "standard", "a")
    assert group_hash(0, "standard", "a") != group_hash(1, "standard", "a")
    values = [group_hash(0, "standard", f"g{i}") for i in range(2000)]
    assert all(0 <= v < 1 for v in values)
    assert abs(sum(v < 0.25 for v in values) / 2000 - 0.25) < 0.03


def test_every_group_lands_on_one_side_for_many_seeds():
    clips = [
        _entry("walk"), _entry("walk__mirror", "walk"), _entry("walk__x1.5", "walk"),
        _entry("retarget_a", "omomo:cap"), _entry("retarget_b", "omomo:cap"),
        *(_entry(f"solo{i}") for i in range(6)),
        _entry("step_a", "s", "stairs", "a.json"), _entry("step_b", "s", "stairs", "b.json"),
        *(_entry(f"stairs{i}", "", "stairs", f"t{i}.json") for i in range(3)),
    ]  # fmt: skip
    seen_held = set()
    for seed in range(1, 60):
        side = _sides(clips, seed)
        for group in ("walk", "omomo:cap", "s"):
            members = {side[c.name] for c in clips if c.group_key == group}
            assert len(members) == 1, (seed, group)
            seen_held |= {group} if members == {True} else set()
        stairs = [side[c.name] for c in clips if c.label == "stairs"]
        assert any(stairs) and not all(stairs)  # a label of several groups: some, never all
    assert seen_held == {"walk", "omomo:cap", "s"}  # each group is held out for some seed


def test_adding_clips_moves_no_existing_clip():
    base = [_entry(f"clip{i}") for i in range(20)] + [_entry("m", "g"), _entry("n", "g")]
    more = base + [_entry(f"new{i}") for i in range(30)] + [_entry("o", "g")]
    for seed in range(0, 40):
        before, after = _sides(base, seed), _sides(more, seed)
        assert {n: after[n] for n in before} == before, seed
        assert len({after[n] for n in ("m", "n", "o")}) == 1


def test_adding_terrain_clips_moves_none_unless_the_label_needed_the_fix_up():
    base = [_entry(f"s{i}", "", "stairs", f"s{i}.json") for i in range(8)]
    more = base + [_entry(f"t{i}", "", "stairs", f"t{i}.json") for i in range(8)]
    checked = 0
    for seed in range(0, 40):
        by_hash = [group_hash(seed, "terrain", c.name) < 0.25 for c in base]
        if not any(by_hash) or all(by_hash):
            continue  # the fix-up decided this label: it may change as groups are added
        checked += 1
        before, after = _sides(base, seed), _sides(more, seed)
        assert {n: after[n] for n in before} == before, seed
    assert checked > 20


def test_the_sample_corpus_holds_out_exactly_the_five_pinned_clips(samples):
    side = _sides(list(samples.clips), 0)
    assert {n for n, held in side.items() if held} == PINNED_STANDARD
    # A manifest written before clips had groups (each clip its own group) gives the same.
    ungrouped = [dataclasses.replace(c, group="") for c in samples.clips]
    assert {n for n, held in _sides(ungrouped, 0).items() if held} == PINNED_STANDARD
    # Every group of the samples is pinned, so clips added beside them cannot move them.
    assert {c.group_key for c in samples.clips} <= set(pinned_sides())
    # Another seed is not pinned: the hash decides for every group.
    assert {n for n, h in _sides(list(samples.clips), 5).items() if h} != PINNED_STANDARD


def test_build_splits_writes_groups_sizes_and_keeps_derived_clips_together(g1, g1_model, tmp_path):
    root = tmp_path / "corpus"
    root.mkdir()
    walk = dataclasses.replace(standing_motion(g1, num_frames=40), name="walk")
    motions = [walk, mirror(walk), time_scaled(walk, 1.5)]
    motions += [dataclasses.replace(walk, name=f"solo{i}") for i in range(3)]
    groups = ["", "walk", "walk", "", "", ""]
    clips = []
    for m, g in zip(motions, groups, strict=True):
        write_npz(root / f"{m.name}.npz", m, g1_model)
        clips.append(
            ClipEntry(name=m.name, motion=f"{m.name}.npz", num_frames=m.num_frames,
                      duration_s=m.duration_s, group=g)
        )  # fmt: skip
    corpus = Corpus(root=root, robot="g1", clips=tuple(clips))
    # A seed that holds out the walk's group, found by the rule itself.
    seed = next(s for s in range(1, 200) if group_hash(s, "standard", "walk") < 0.25)
    splits = build_splits(corpus, tmp_path / "splits", SplitCfg(seed=seed))
    std = {c.name for c in splits["standard"].clips}
    assert {"walk", "walk__mirror", "walk__x1.5"} <= std
    train = load_corpus(tmp_path / "splits" / "train" / "manifest.json")
    assert not std & {c.name for c in train.clips}
    assert {c.group for c in splits["ood"].clips if "walk" in c.source} == {"walk"}
    sizes = read_meta(tmp_path / "splits")["sizes"]
    assert sizes["standard"]["clips"] == len(std)
    assert sizes["standard"]["seconds"] == pytest.approx(splits["standard"].duration_s, abs=0.01)
    assert sizes["train"]["groups"] == len({c.group_key for c in train.clips})


def test_a_manifest_without_groups_loads(tmp_path):
    entry = {"name": "a", "motion": "a.npz", "num_frames": 3, "duration_s": 0.04}
    path = tmp_path / "manifest.json"
    path.write_text(json.dumps({"version": 1, "robot": "g1", "clips": [entry]}))
    clip = load_corpus(path).clips[0]
    assert clip.group == "" and clip.group_key == "a"


def test_an_old_sample_manifest_gets_its_groups(samples, tmp_path):
    from bwm.motion.corpus import save_corpus
    from bwm.motion.samples import SAMPLE_GROUPS, fetch_samples, samples_manifest

    manifest = samples_manifest(tmp_path)
    old = dataclasses.replace(samples.absolute(), root=manifest.parent)
    old = dataclasses.replace(old, clips=tuple(dataclasses.replace(c, group="") for c in old.clips))
    save_corpus(old, manifest)
    text = manifest.read_text()
    grouped = fetch_samples(tmp_path)
    assert {c.name: c.group for c in grouped.clips if c.group} == SAMPLE_GROUPS
    assert manifest.read_text() == text  # the file is kept unless asked
    fetch_samples(tmp_path, write_groups=True)
    assert {c.name: c.group for c in load_corpus(manifest).clips if c.group} == SAMPLE_GROUPS


def test_the_real_human_captures_have_pinned_sides_at_seed_0():
    clips = [
        _entry("sub10_largebox_049", "omomo:sub10_largebox_049"),
        _entry("sub3_largebox_003", "omomo:sub3_largebox_003"),
        _entry("mocap_climb_seq_0", "climb:mocap_climb_seq_0", "platform", "c0.terrain.json"),
        _entry("mocap_climb_seq_1", "climb:mocap_climb_seq_1", "platform", "c1.terrain.json"),
    ]
    assert pinned_sides()["climb:mocap_climb_seq_1"] == "terrain"
    assert _sides(clips, 0) == {
        "sub10_largebox_049": True,  # Standard
        "sub3_largebox_003": False,  # holosoma's retarget of this take is a training sample
        "mocap_climb_seq_0": False,
        "mocap_climb_seq_1": True,  # Terrain: a real capture on real boxes
    }
