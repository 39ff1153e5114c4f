"""One box per surface: placements, the robust top, merging, the box budget."""

from __future__ import annotations

import numpy as np
import pytest

from bwm.sim.scene import SceneCfg
from bwm.terrain.annotate.config import AnnotateCfg
from bwm.terrain.annotate.surfaces import (
    Merger,
    Part,
    borrow_normals,
    drop_limb_only,
    fit_budget,
    merge_parts,
    placements,
    surface_box,
)

FAR = (np.full((1, 1, 3), 10.0), np.full((1, 1, 3), 10.0), np.array([0.01]))
"""A robot that is nowhere near: one tiny sphere 10 m away."""


def test_placements_are_overlapping_intervals_of_one_link():
    link = np.array([0, 0, 0, 1, 0, 1])
    start = np.array([10, 12, 40, 11, 45, 60])
    end = np.array([30, 35, 60, 30, 50, 70])
    got = placements(link, start, end)
    # Link 0: [10, 35) is one touch, [40, 60) another; link 1 touches twice, apart.
    assert got[0] == got[1] != got[2] == got[4]
    assert got[3] != got[5] and len(set(got.tolist())) == 4


def _patch(rng, x: float, y: float, z: float, n: int = 60) -> np.ndarray:
    """A 20 x 6 cm sole print at height z."""
    xy = rng.uniform([-0.1, -0.03], [0.1, 0.03], size=(n, 2)) + np.array([x, y])
    return np.c_[xy, np.full(n, z)]


def test_the_top_is_the_median_of_the_placements_lowest_points(rng):
    pts = np.concatenate([_patch(rng, 0.0, 0.0, z) for z in (0.30, 0.34, 0.31, 0.29, 0.33)])
    place = np.repeat(np.arange(5), 60)
    up = np.tile([0, 0, 1.0], (len(pts), 1))
    box = surface_box(pts, up, place, np.ones(len(pts), bool), 0.01)
    assert box.top_center[2] == pytest.approx(0.31)
    np.testing.assert_allclose(box.normal, [0, 0, 1], atol=1e-9)


def test_height_jitter_between_placements_does_not_tilt_the_surface(rng):
    # Left foot 2 cm higher than the right one, 24 cm apart: a plane through all points
    # would lean 4.8 degrees; each sole is level, and so is the surface.
    pts = np.concatenate([_patch(rng, 0.0, 0.12, 0.32), _patch(rng, 0.0, -0.12, 0.30)])
    place = np.repeat([0, 1], 60)
    up = np.tile([0, 0, 1.0], (len(pts), 1))
    box = surface_box(pts, up, place, np.ones(len(pts), bool), 0.01)
    assert np.degrees(np.arccos(min(box.normal[2], 1.0))) < 0.5


def _merger(pts, place, cfg=None) -> Merger:
    up = np.tile([0, 0, 1.0], (len(pts), 1))
    return Merger(pts, up, place, np.ones(len(pts), bool), FAR, cfg or AnnotateCfg())


def _parts(m: Merger) -> list[Part]:
    out = []
    for k in np.unique(m.place):
        idx = np.flatnonzero(m.place == k)
        out.append(
            Part(idx, surface_box(m.points[idx], m.normals[idx], m.place[idx], m.feet[idx], 0.01))
        )
    return out


def test_coplanar_neighbours_merge_and_a_tread_above_does_not(rng):
    pts = np.concatenate(
        [
            _patch(rng, 0.0, 0.12, 0.30),
            _patch(rng, 0.0, -0.12, 0.32),  # same tread, other foot, 2 cm higher
            _patch(rng, 0.3, 0.12, 0.45),  # the next tread, 15 cm up
        ]
    )
    m = _merger(pts, np.repeat([0, 1, 2], 60))
    merged = merge_parts(_parts(m), m)
    assert len(merged) == 2
    tops = sorted(p.box.top_center[2] for p in merged)
    assert tops[0] == pytest.approx(0.31) and tops[1] == pytest.approx(0.45)


def test_a_merge_that_would_cut_the_robot_is_refused(rng):
    pts = np.concatenate([_patch(rng, 0.0, 0.15, 0.30), _patch(rng, 0.0, -0.15, 0.30)])
    # A leg (vertical capsule, 3 cm radius) stands between the two prints, through the plane.
    leg = (np.array([[[0.0, 0.0, 0.0]]]), np.array([[[0.0, 0.0, 0.6]]]), np.array([0.03]))
    up = np.tile([0, 0, 1.0], (len(pts), 1))
    m = Merger(pts, up, np.repeat([0, 1], 60), np.ones(len(pts), bool), leg, AnnotateCfg())
    assert len(merge_parts(_parts(m), m)) == 2


def _toe(rng, x: float, z: float, tilt_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """One toe rest: 8 points within 1 cm at height z, normals leaning `tilt_deg` about x."""
    xy = rng.uniform(-0.005, 0.005, (8, 2)) + np.array([x, 0.0])
    pts = np.c_[xy, z + rng.uniform(0, 0.004, 8)]
    t = np.radians(tilt_deg)
    return pts, np.tile([0.0, -np.sin(t), np.cos(t)], (8, 1))


def _with_toe(rng, toe_x: float, toe_z: float, tilt_deg: float, soles: int = 2) -> Merger:
    """Soles on a level top at 0.30 m and one toe rest (its own placement) at toe_x."""
    top = np.concatenate([_patch(rng, 0.0, y, 0.30) for y in (0.1, -0.1)[:soles]])
    toe, toe_n = _toe(rng, toe_x, toe_z, tilt_deg)
    normals = np.r_[np.tile([0, 0, 1.0], (len(top), 1)), toe_n]
    place = np.repeat(np.arange(soles + 1), [60] * soles + [8])
    pts = np.r_[top, toe]
    return Merger(pts, normals, place, np.ones(len(pts), bool), FAR, AnnotateCfg())


def _tilted_toe_made_level(m: Merger) -> list:
    """Merged parts of `_with_toe`: the 8-point toe leans over 15 degrees, and after borrowing
    both parts are level; returns the borrowed parts."""
    parts = merge_parts(_parts(m), m)
    toe = next(p for p in parts if len(p.idx) == 8)
    assert np.degrees(np.arccos(toe.box.normal[2])) > 15.0
    fixed = borrow_normals(parts, m)
    assert len(fixed) == 2
    for p in fixed:
        np.testing.assert_allclose(p.box.normal, [0, 0, 1], atol=1e-9)
    return fixed


def test_a_toe_rest_on_the_top_takes_the_tops_normal(rng):
    # 28 cm behind the soles (beyond the merge gap), leaning 18 degrees (beyond the merge
    # angle and the level snap): alone it would be a tilted box of its own.
    m = _with_toe(rng, -0.38, 0.30, 18.0)
    assert len(merge_parts(_parts(m), m)) == 2
    fixed = _tilted_toe_made_level(m)
    toe = next(p for p in fixed if len(p.idx) == 8)
    assert toe.box.top_center[2] == pytest.approx(m.points[toe.idx, 2].min())


def test_a_toe_rest_off_the_tops_plane_keeps_its_own_normal(rng):
    # 11 cm below the top (a ramp's toe rest below a platform), too far away from it, or
    # beside a surface of no more placements than its own.
    for x, z, soles in ((-0.38, 0.19, 2), (-1.0, 0.30, 2), (-0.38, 0.30, 1)):
        m = _with_toe(rng, x, z, 12.6, soles)
        parts = merge_parts(_parts(m), m)
        before = {len(p.idx): p.box.normal for p in parts}
        after = {len(p.idx): p.box.normal for p in borrow_normals(parts, m)}
        np.testing.assert_allclose(after[8], before[8])
        assert np.degrees(np.arccos(after[8][2])) == pytest.approx(12.6, abs=0.5)


def test_a_toe_rest_where_the_robot_dips_through_the_top_still_takes_its_normal(rng):
    # A sole capsule passes down through the top at the toe's footprint at some frame (a
    # retarget's transient): no box there clears the robot, level or tilted. The toe rests
    # on the top all the same: it takes the top's normal, and the expansion, which can place
    # no box there, drops it instead of leaving an 18 degree box on a level top.
    from bwm.terrain.annotate.pipeline import _expand

    base = _with_toe(rng, -0.38, 0.30, 18.0)
    sole = (np.array([[[-0.38, 0.0, 0.20]]]), np.array([[[-0.38, 0.0, 0.45]]]), np.array([0.01]))
    m = Merger(base.points, base.normals, base.place, base.feet, sole, base.cfg)
    fixed = _tilted_toe_made_level(m)
    boxes, _ = _expand(fixed, m, np.full(len(m.points), "left_ankle_roll_link"))
    assert len(boxes) == 1 and boxes[0].half_extents[0] > 0.1


def test_a_toe_rest_beside_a_tilted_stance_takes_the_normal_that_stance_takes(rng):
    # Top: three level prints (3 placements). A stance of 2 toe rests leaning 12 degrees lies
    # on the top's plane 25 cm off it, a single toe rest leaning 18 degrees 25 cm beyond
    # that (each beyond the merge gap of the next, the toe within the borrowing reach of the
    # stance only). The stance takes the top's normal, and the toe the one the stance took:
    # everything ends level, not the toe at the stance's 12 degrees.
    top = np.concatenate([_patch(rng, 0.0, y, 0.30) for y in (0.1, 0.0, -0.1)])
    stance = [_toe(rng, -0.35, 0.30, 12.0), _toe(rng, -0.36, 0.30, 12.0)]
    toe = _toe(rng, -0.60, 0.30, 18.0)
    pts = np.concatenate([top] + [p for p, _ in stance] + [toe[0]])
    normals = np.concatenate(
        [np.tile([0, 0, 1.0], (len(top), 1))] + [n for _, n in stance] + [toe[1]]
    )
    place = np.repeat(np.arange(6), [60, 60, 60, 8, 8, 8])
    m = Merger(pts, normals, place, np.ones(len(pts), bool), FAR, AnnotateCfg())
    groups = [np.arange(180), np.arange(180, 196), np.arange(196, 204)]
    parts = [Part(g, m.fit(g)) for g in groups]
    assert [round(float(np.degrees(np.arccos(p.box.normal[2])))) for p in parts] == [0, 12, 18]
    for p in borrow_normals(parts, m):
        np.testing.assert_allclose(p.box.normal, [0, 0, 1], atol=1e-9)


def _rolled_toe(rng, y: float) -> tuple[np.ndarray, np.ndarray]:
    """A toe rest on its cap's side: 9 points across 4 cm of the foot's width (y), rising
    9 mm across it, normals leaning 20 degrees about x (a noisy tall box's kneeling toes)."""
    u = np.sort(rng.uniform(0.0, 0.04, 9))
    pts = np.c_[rng.uniform(-0.004, 0.004, 9) - 0.32, y + u, 0.30 + 0.225 * u]
    t = np.radians(20.0)
    return pts, np.tile([0.0, -np.sin(t), np.cos(t)], (9, 1))


def test_toe_rests_that_merge_after_borrowing_keep_the_tops_normal(rng):
    # A level top of three soles and, 32 cm behind it (beyond the merge gap), two kneeling
    # toes side by side 19 cm apart (within it), each leaning 12-20 degrees. Each borrows
    # the top's normal and the two then merge; the union, refitted from its points, leaned
    # 10 degrees (one toe's lowest points set it) and stayed so. It borrows again: level.
    top = np.concatenate([_patch(rng, 0.1, y, 0.30) for y in (0.1, 0.0, -0.1)])
    toes = [_rolled_toe(rng, 0.10), _rolled_toe(rng, -0.13)]
    pts = np.concatenate([top] + [p for p, _ in toes])
    normals = np.concatenate([np.tile([0, 0, 1.0], (len(top), 1))] + [n for _, n in toes])
    place = np.repeat(np.arange(5), [60, 60, 60, 9, 9])
    m = Merger(pts, normals, place, np.ones(len(pts), bool), FAR, AnnotateCfg())
    parts = merge_parts(_parts(m), m)
    assert sorted(len(p.idx) for p in parts) == [9, 9, 180]
    assert all(np.degrees(np.arccos(p.box.normal[2])) > 5.0 for p in parts if len(p.idx) == 9)
    fixed = borrow_normals(parts, m)
    assert sorted(len(p.idx) for p in fixed) == [18, 180]
    for p in fixed:
        np.testing.assert_allclose(p.box.normal, [0, 0, 1], atol=1e-9)


def test_a_surface_that_only_one_still_limb_touched_makes_no_box(rng):
    # A hand held still in the air (one placement) is dropped; two hand placements, or one
    # foot placement, are evidence of a surface and stay.
    pts = np.concatenate([_patch(rng, x, 0.0, 0.55, 8) for x in (0.0, 1.0, 1.05, 2.0)])
    place = np.repeat([0, 1, 2, 3], 8)
    limb = np.repeat([True, True, True, False], 8)
    up = np.tile([0, 0, 1.0], (len(pts), 1))
    m = Merger(pts, up, place, ~limb, FAR, AnnotateCfg(), limb)
    groups = [np.arange(8), np.arange(8, 24), np.arange(24, 32)]
    parts = [Part(g, m.fit(g)) for g in groups]
    kept = drop_limb_only(parts, m)
    assert [len(p.idx) for p in kept] == [16, 8]
    assert len(drop_limb_only(parts, Merger(pts, up, place, ~limb, FAR, AnnotateCfg()))) == 3
    assert len(drop_limb_only(parts, replace_cfg(m, limb_min_placements=1))) == 3


def replace_cfg(m: Merger, **kw) -> Merger:
    """The same merger under a changed config."""
    from dataclasses import replace

    return replace(m, cfg=replace(m.cfg, **kw))


def test_the_budget_merges_the_least_supported_first_and_leaves_the_rest(rng):
    # Three placements on one level 1 m apart (too far for an ordinary merge), one weak.
    prints = [_patch(rng, x, 0.0, 0.30, n) for x, n in ((0.0, 60), (1.0, 60), (2.0, 10))]
    m = _merger(np.concatenate(prints), np.repeat([0, 1, 2], [60, 60, 10]))
    parts = merge_parts(_parts(m), m)
    assert len(parts) == 3
    two = fit_budget(parts, m, 2)
    assert len(two) == 2 and sorted(len(p.idx) for p in two) == [60, 70]
    # Nothing coplanar is left to merge with at a budget of 1 if the rest is a floor apart.
    high = _merger(
        np.concatenate([_patch(rng, 0.0, 0.0, 0.3), _patch(rng, 1.0, 0.0, 0.9)]),
        np.repeat([0, 1], 60),
    )
    assert len(fit_budget(_parts(high), high, 1)) == 2


def test_the_box_budget_is_the_simulators_slot_count():
    assert AnnotateCfg().max_boxes == SceneCfg().num_box_slots
    with pytest.raises(ValueError):
        AnnotateCfg(max_boxes=0)
