"""OOD references are implausible in the way their label says; splits partition a corpus."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from bwm.eval.ood import OOD_KINDS, OODCfg, make_ood
from bwm.eval.splits import SPLITS, SplitCfg, build_splits, load_split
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


def test_splits_partition_the_corpus(samples, tmp_path):
    splits = build_splits(samples, tmp_path, SplitCfg(seed=0))
    names = {s: {c.name for c in splits[s].clips} for s in SPLITS}
    train = {c.name for c in load_corpus(tmp_path / "train" / "manifest.json").clips}
    assert names["standard"] and not names["standard"] & train  # held out from training
    assert names["fall"] == names["standard"]
    assert names["terrain"] == {"motion_crawl_slope"}
    kinds = {c.source.split()[0] for c in splits["ood"].clips}
    assert len(splits["ood"].clips) == len(splits["standard"].clips)
    assert kinds <= {f"ood:{k}" for k in OOD_KINDS}
    corpus, fallen = load_split(tmp_path, "fall")
    assert fallen and not load_split(tmp_path, "standard")[1]
    assert all(corpus.path(c.motion).is_file() for c in corpus.clips)
    ood, _ = load_split(tmp_path, "ood")
    assert all(ood.path(c.motion).is_file() for c in ood.clips)
