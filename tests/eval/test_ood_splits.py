"""OOD references are implausible in the way their label says; splits partition a corpus."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from bwm.eval.ood import OOD_KINDS, OODCfg, make_ood
from bwm.eval.splits import SPLITS, SplitCfg, build_splits, load_split, read_meta
from bwm.motion.corpus import load_corpus
from bwm.motion.io import read_motion
from bwm.motion.kinematics import forward_kinematics
from bwm.motion.quat import rotation
from bwm.motion.validate import findings


@pytest.fixture(scope="module")
def walk(g1, samples):
    return read_motion(
        samples.path(samples.clip("walk_forward_loop_002__A022").motion), g1.joint_names
    )


def _frames(m):
    a, b = m.meta["ood_frames"]
    return slice(a, b + 1)


def test_every_kind_is_seeded_and_labelled(walk):
    for kind in OOD_KINDS:
        a, b = make_ood(walk, kind, seed=3), make_ood(walk, kind, seed=3)
        assert a.meta["ood_kind"] == kind and a.name.endswith(kind)
        np.testing.assert_array_equal(a.joint_pos, b.joint_pos)
        np.testing.assert_array_equal(a.root_pos_w, b.root_pos_w)
    with pytest.raises(KeyError, match="unknown OOD kind"):
        make_ood(walk, "moonwalk", seed=0)


def test_self_penetration_drives_the_forearms_into_the_torso(g1_model, walk):
    bad = make_ood(walk, "self_penetration", seed=1)
    m, d = g1_model.model, mujoco.MjData(g1_model.model)
    torso = m.geom("torso_collision").id
    arms = [
        m.geom(f"{s}_{g}_collision").id
        for s in ("left", "right")
        for g in ("elbow_yaw", "wrist", "hand")
    ]
    qpos = g1_model.qpos(bad.root_pos_w, bad.root_quat_w, bad.joint_pos)
    mid = (bad.meta["ood_frames"][0] + bad.meta["ood_frames"][1]) // 2
    d.qpos[:] = qpos[mid]
    mujoco.mj_kinematics(m, d)
    dist = min(mujoco.mj_geomDistance(m, d, torso, g, 0.5, None) for g in arms)
    assert dist < -0.01  # a forearm is more than 1 cm inside the torso


def test_artefacts(g1_model, walk):
    jumps = make_ood(walk, "joint_jumps", seed=2)
    assert np.abs(np.diff(jumps.joint_pos, axis=0)).max() >= OODCfg().jump_rad - 0.2
    sink = make_ood(walk, "ground_penetration", seed=2)
    found = findings(g1_model, sink, forward_kinematics(g1_model, sink))
    assert max(found.penetration_max_m.values()) > 0.2
    flip = make_ood(walk, "flipped_frames", seed=2)
    f = _frames(flip)
    turned = (rotation(flip.root_quat_w[f]) * rotation(walk.root_quat_w[f]).inv()).magnitude()
    np.testing.assert_allclose(turned, np.pi, atol=1e-9)
    skate = make_ood(walk, "foot_skating", seed=2)
    assert np.abs(skate.root_pos_w[:, 1] - walk.root_pos_w[:, 1]).max() > 0.15
    np.testing.assert_array_equal(skate.joint_pos, walk.joint_pos)  # legs keep the stance


def test_too_fast_and_beyond_limits(g1_model, walk):
    fast = make_ood(walk, "too_fast", seed=0)
    assert fast.duration_s == pytest.approx(walk.duration_s / 4, abs=0.02)
    wild = make_ood(walk, "beyond_limits", seed=0)
    found = findings(g1_model, wild, forward_kinematics(g1_model, wild))
    assert sum(found.joint_limit_frames.values()) > 20


def test_whole_clip_kinds_last_the_whole_clip(g1_model, walk):
    wild = make_ood(walk, "beyond_limits_clip", seed=0)
    found = findings(g1_model, wild, forward_kinematics(g1_model, wild))
    assert wild.meta["ood_frames"] == [0, walk.num_frames - 1]
    assert max(found.joint_limit_frames.values()) > 0.8 * walk.num_frames
    fast = make_ood(walk, "too_fast_3x", seed=0)
    assert fast.duration_s == pytest.approx(walk.duration_s / 3, abs=0.02)
    arms = make_ood(walk, "self_penetration_clip", seed=0)
    late = slice(int(0.5 * walk.fps), None)  # after the ramp the arms stay crossed
    roll = walk.joint_names.index("left_shoulder_roll_joint")
    np.testing.assert_allclose(arms.joint_pos[late, roll], -OODCfg().arm_cross_rad)


def test_splits_partition_the_corpus(samples, tmp_path):
    splits = build_splits(samples, tmp_path, SplitCfg(seed=0))
    names = {s: {c.name for c in splits[s].clips} for s in SPLITS}
    train = {c.name for c in load_corpus(tmp_path / "train" / "manifest.json").clips}
    assert names["standard"] and not names["standard"] & train  # held out from training
    assert names["fall"] == names["standard"]
    # The samples' one terrain clip has mesh terrain (not box slots): it stays in training.
    assert not names["terrain"] and "motion_crawl_slope" in train
    kinds = {c.source.split()[0] for c in splits["ood"].clips}
    assert len(splits["ood"].clips) == 2 * len(splits["standard"].clips)
    assert kinds <= {f"ood:{k}" for k in OOD_KINDS}
    corpus, fallen = load_split(tmp_path, "fall")
    assert fallen and not load_split(tmp_path, "standard")[1]
    assert all(corpus.path(c.motion).is_file() for c in corpus.clips)
    ood, _ = load_split(tmp_path, "ood")
    assert all(ood.path(c.motion).is_file() for c in ood.clips)


def test_train_standard_terrain_are_pairwise_disjoint(samples, tmp_path):
    from bwm.cli.demo import _procedural

    corpus = replace(
        samples.absolute(), clips=samples.absolute().clips + tuple(_procedural(tmp_path, 2))
    )
    splits = build_splits(corpus, tmp_path / "splits", SplitCfg(seed=3))
    train = {c.name for c in load_corpus(tmp_path / "splits" / "train" / "manifest.json").clips}
    std, ter = ({c.name for c in splits[s].clips} for s in ("standard", "terrain"))
    assert std and ter and train
    assert not (train & std) and not (train & ter) and not (std & ter)
    assert train | std | ter == {c.name for c in corpus.clips}  # nothing lost
    by_label = {c.name: c.label for c in corpus.clips}
    # One of the two seat and stair clips each, one of the three platform clips, is held out.
    assert sorted(by_label[n] for n in ter) == ["platform", "seat", "stairs"]
    assert read_meta(tmp_path / "splits")["terrain_not_held_out"] == []
    # A label with a single clip stays in training and is reported as not held out.
    single = replace(
        corpus, clips=samples.absolute().clips + tuple(_procedural(tmp_path / "one", 1))
    )
    splits = build_splits(single, tmp_path / "one" / "splits", SplitCfg(seed=3))
    assert not splits["terrain"].clips
    meta = read_meta(tmp_path / "one" / "splits")
    assert meta["terrain_not_held_out"] == ["platform", "seat", "stairs"]


def test_fall_bank_shares_no_pose_with_training(g1):
    from bwm.cli.eval_setup import EVAL_BANK_STREAM, shared_poses
    from bwm.env.config import FallenCfg
    from bwm.env.fallen import FallenBank
    from bwm.sim.scene import SceneModel, training_physics

    scene = SceneModel.build(g1, training_physics())
    train = FallenBank.build(scene, FallenCfg(bank_size=4), seed=0).qpos.numpy()
    ours = FallenBank.build(scene, FallenCfg(bank_size=4, bank_stream=EVAL_BANK_STREAM), 0)
    assert shared_poses(ours.qpos.numpy(), train) == 0
    # The check can fail: the same stream and seed give the same poses.
    again = FallenBank.build(scene, FallenCfg(bank_size=4), seed=0).qpos.numpy()
    assert shared_poses(again, train) == 4
