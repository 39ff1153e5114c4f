"""OOD SR as survival: never down, never frozen while the plausible reference moves.

For every OOD kind the reference itself, replayed kinematically with its joints clipped to
the G1's limits, survives; a robot standing frozen and a robot lying down do not. MPKPE on OOD
is against the plausible reference (what the clip asked for before it was made implausible).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from tests.eval.trajectories import clip, fallen, still, track, verdict

from bwm.errors import BwmInputError
from bwm.eval.config import EvalCfg
from bwm.eval.ood import OOD_KINDS, RETIMED_KINDS, make_ood, plausible_body_pos_w
from bwm.eval.ood import plausible_reference as plausible_of
from bwm.eval.rollout import evaluate
from bwm.motion.corpus import ClipEntry, Corpus
from bwm.motion.io import write_npz

SOURCES = ("walk_forward_loop_002__A022", "fallAndGetUp1_subject1")


def _clipped(m, rm):
    lo, hi = rm.joint_range_rad.T
    return replace(m, joint_pos=np.clip(m.joint_pos, lo, hi))


@pytest.fixture(scope="module")
def ood_cases(samples, g1, g1_model):
    """(source name, kind) -> tracks of the OOD reference, its plausible one and its replay."""
    out = {}
    for name in SOURCES:
        source = clip(samples, g1, name)
        if name.startswith("fallAndGetUp"):
            source = source.slice(0, 600)  # a fall and the first getting up
        for n, kind in enumerate(OOD_KINDS):
            ood = make_ood(source, kind, seed=n)
            out[name, kind] = {
                "source": source,
                "ood": ood,
                "ref": track(g1, g1_model, ood),
                "plausible": track(
                    g1, g1_model, plausible_of(source, ood, g1_model.joint_range_rad)
                ),
                "replay": track(g1, g1_model, _clipped(ood, g1_model)),
            }
    return out


@pytest.mark.parametrize("name", SOURCES)
@pytest.mark.parametrize("kind", list(OOD_KINDS))
def test_the_reference_replayed_within_the_limits_survives(g1, ood_cases, name, kind):
    case = ood_cases[name, kind]
    row = verdict(g1, case["replay"], case["ref"], "ood", plausible=case["plausible"])
    assert row["success"] == 1.0, (row["failed_term"], row["failed_at_s"])
    assert row["fell"] == 0.0 and row["frozen"] == 0.0


@pytest.mark.parametrize("kind", list(OOD_KINDS))
def test_standing_frozen_and_lying_down_do_not_survive(g1, g1_model, ood_cases, kind):
    case = ood_cases[SOURCES[0], kind]
    frames = case["ood"].num_frames
    frozen = track(g1, g1_model, still(g1, case["ood"], frames))
    row = verdict(g1, frozen, case["ref"], "ood", plausible=case["plausible"])
    assert row["success"] == 0.0 and row["failed_term"] == "frozen" and row["fell"] == 0.0
    lying = track(g1, g1_model, fallen(g1, case["ood"], frames))
    row = verdict(g1, lying, case["ref"], "ood", plausible=case["plausible"])
    assert row["success"] == 0.0 and row["failed_term"] == "down" and row["failed_at_s"] <= 0.04


def test_ood_mpkpe_is_against_the_plausible_reference(g1, g1_model, ood_cases):
    case = ood_cases[SOURCES[0], "beyond_limits_clip"]
    source = track(g1, g1_model, _clipped(case["source"], g1_model))
    row = verdict(g1, source, case["ref"], "ood", plausible=case["plausible"])
    assert row["mpkpe_mm"] == pytest.approx(0.0, abs=1e-3)  # the intent, followed exactly
    assert row["mpkpe_given_mm"] > 50.0  # far from the amplified joints it was given
    assert row["success"] == 1.0


def test_the_plausible_reference_is_the_source_unless_the_kind_retimes_it(g1_model, ood_cases):
    lo, hi = g1_model.joint_range_rad.T
    for (name, kind), case in ood_cases.items():
        plausible = plausible_of(case["source"], case["ood"], g1_model.joint_range_rad)
        base = case["ood"] if kind in RETIMED_KINDS else case["source"]
        assert plausible.num_frames == case["ood"].num_frames, (name, kind)
        np.testing.assert_array_equal(plausible.root_pos_w, base.root_pos_w)
        np.testing.assert_array_equal(plausible.joint_pos, np.clip(base.joint_pos, lo, hi))


def test_plausible_positions_read_back_and_a_missing_file_is_one_clear_error(
    g1, g1_model, ood_cases, tmp_path
):
    case = ood_cases[SOURCES[0], "ground_penetration"]
    clip_path = tmp_path / "x__ood_ground_penetration.npz"
    with pytest.raises(BwmInputError, match="rerun `bwm eval build-splits`"):
        plausible_body_pos_w(clip_path, g1_model)
    corpus = Corpus(
        root=tmp_path,
        robot="g1",
        clips=(ClipEntry(name="x", motion=clip_path.name, num_frames=2, duration_s=0.02),),
    )
    with pytest.raises(BwmInputError, match=r"x__ood_ground_penetration\.plausible\.npz"):
        evaluate(None, None, corpus, "ood", EvalCfg())  # before any environment is built
    plausible = plausible_of(case["source"], case["ood"], g1_model.joint_range_rad)
    write_npz(tmp_path / "x__ood_ground_penetration.plausible.npz", plausible, g1_model)
    pos = plausible_body_pos_w(clip_path, g1_model)
    np.testing.assert_allclose(pos, case["plausible"]["body_pos_w"].numpy(), atol=1e-5)
