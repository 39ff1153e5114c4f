"""The acceptance check: 50 procedural clips per kind, clean all correct, noisy >= 95% correct.

Correct: every support found within 2.5 cm and 5 degrees, nothing spurious, no box in the
robot by more than 5 mm, within the box budget. Slow (clip generation dominates a cold run;
clips are cached on disk): `pytest -m slow tests/terrain`. `benchmarks/annotate_audit.py`
prints the same audit as a table.
"""

from __future__ import annotations

import pytest

from bwm.synth import KINDS
from bwm.synth.audit import audit_clip

CLIPS_PER_KIND = 50
REQUIRED = {False: 1.0, True: 0.95}
"""Share of correct clips per noise level."""


@pytest.mark.slow
@pytest.mark.parametrize("noisy", [False, True])
@pytest.mark.parametrize("kind", KINDS)
def test_share_of_50_clips_correct(g1_model, kind, noisy):
    rows = [audit_clip(g1_model, kind, seed, noisy) for seed in range(CLIPS_PER_KIND)]
    wrong = [r.seed for r in rows if not r.correct]
    assert len(rows) - len(wrong) >= REQUIRED[noisy] * CLIPS_PER_KIND, f"{kind}: seeds {wrong}"


@pytest.mark.slow
@pytest.mark.parametrize("seed", [4, 9, 16, 17, 19, 22, 27, 28])
def test_noisy_tall_box_clips_without_spurious_boxes(g1_model, seed):
    # Seed 4: toe rests where a sole capsule dips through the top, one beside a tilted
    # stance; 9: both hands hanging still in the air before the climb; 22: a strip of
    # twelve placements fitted 8 degrees off level; 16: a toe box grown over the front edge;
    # 17: a foot hovering over the top; 19, 27 and 28: toe rests merged into a tilted strip
    # after borrowing the top's normal. Each left spurious boxes before.
    verdict = audit_clip(g1_model, "tallbox", seed, True)
    assert verdict.correct, verdict
