"""The issue's acceptance check: 50 procedural clips per kind, >= 95% correct, no box in the
robot. Slow (minutes; generated clips are cached on disk): `pytest -m slow tests/terrain`."""

from __future__ import annotations

import pytest

from bwm.synth import KINDS, make_clip
from bwm.terrain.annotate import AnnotateCfg, annotate
from bwm.terrain.audit import audit, min_robot_clearance

CLIPS_PER_KIND = 50
REQUIRED = 0.95


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_95_percent_of_50_clips_correct(g1_model, kind):
    correct, worst = 0, float("inf")
    for seed in range(CLIPS_PER_KIND):
        clip = make_clip(kind, seed)
        cfg = AnnotateCfg(contact_links=clip.contact_links)
        result = annotate(g1_model, clip.motion, cfg)
        correct += audit(result.terrain, clip.terrain).correct
        worst = min(worst, min_robot_clearance(g1_model, clip.motion, result.terrain))
    assert correct >= REQUIRED * CLIPS_PER_KIND, f"{kind}: {correct}/{CLIPS_PER_KIND}"
    assert worst >= -AnnotateCfg().penetration_tolerance_m
