"""The whole pipeline on a few procedural clips per kind: found, placed, never in the body."""

from __future__ import annotations

import pytest

from bwm.synth import KINDS, make_clip
from bwm.terrain.annotate import AnnotateCfg, annotate
from bwm.terrain.audit import audit, min_robot_clearance

FAST_SEEDS = (0, 1)


@pytest.mark.parametrize("seed", FAST_SEEDS)
@pytest.mark.parametrize("kind", KINDS)
def test_procedural_clip_is_annotated_correctly(g1_model, kind, seed):
    clip = make_clip(kind, seed)
    cfg = AnnotateCfg(contact_links=clip.contact_links)
    result = annotate(g1_model, clip.motion, cfg)
    verdict = audit(result.terrain, clip.terrain)
    assert verdict.correct, verdict
    assert result.label == clip.label
    clearance = min_robot_clearance(g1_model, clip.motion, result.terrain)
    assert clearance >= -cfg.penetration_tolerance_m


def test_terrain_records_links_and_parameters(g1_model):
    clip = make_clip("step", 0)
    result = annotate(g1_model, clip.motion)
    assert result.terrain.contact_links == g1_model.robot.contact_links_default
    assert result.terrain.params["normal_speed_mps"] == 0.2
    assert set(result.timings_s) >= {"replay", "contacts", "penetration", "clustering"}
    assert "<geom" in result.terrain.to_mjcf()


@pytest.mark.parametrize("seed", FAST_SEEDS)
@pytest.mark.parametrize("kind", KINDS)
def test_noisy_procedural_clip_is_annotated_correctly(g1_model, kind, seed):
    from bwm.synth.audit import audit_clip

    verdict = audit_clip(g1_model, kind, seed, noisy=True)
    assert verdict.correct, verdict
    assert verdict.boxes <= AnnotateCfg().max_boxes


def test_a_clip_over_the_budget_is_reported_not_truncated(g1_model):
    clip = make_clip("stairs", 0)
    full = annotate(g1_model, clip.motion)
    tight = annotate(g1_model, clip.motion, AnnotateCfg(max_boxes=1))
    # Treads 10 cm or more apart never merge: all boxes stay and the excess is reported.
    assert len(tight.terrain.boxes) == len(full.terrain.boxes) > 1
    assert tight.overflow == len(full.terrain.boxes) - 1 and full.overflow == 0
