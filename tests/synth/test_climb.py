"""The tall-box climb: hands, knees and toes land on the top, and nothing enters the box."""

from __future__ import annotations

from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from bwm.motion.kinematics import forward_kinematics
from bwm.synth import make_clip
from bwm.synth.climb import GAP_M, SETTLE_S, TALL_RANGE_M, foot_stance, perturb_plan, tall_box
from bwm.synth.climb_ik import (
    HAND_SITES,
    KNEE_SITES,
    TOE_SITES,
    ClimbIkCfg,
    Effector,
    Move,
    climb_model,
    solve_climb,
)
from bwm.synth.noise import NoiseCfg, Sole
from bwm.synth.plan import FPS, block, foot_shape, sole_capsules
from bwm.terrain.annotate.geometry import geom_segments, robot_box_clearance

TOLERANCE_M = 0.005
"""The most any robot geom may enter the box or the floor (the annotation's tolerance)."""


@pytest.fixture(scope="module")
def clean():
    return make_clip("tallbox", 0)


@pytest.fixture(scope="module")
def noisy():
    return make_clip("tallbox", 0, noisy=True)


def _clearance(rm, clip):
    """Per frame and collision geom: distance to the box (T, G) and to the floor (T, G)."""
    kin = forward_kinematics(rm, clip.motion)
    a, b, r = geom_segments(rm, kin.geom_xpos, kin.geom_xmat)
    box = clip.terrain.boxes[0]
    to_box = robot_box_clearance(a, b, r, box.center, box.rotation, box.half_extents)
    return to_box, np.minimum(a[..., 2], b[..., 2]) - r


def test_box_is_tall_and_labelled(clean):
    (box,) = clean.terrain.boxes
    assert TALL_RANGE_M[0] <= box.top_center[2] <= TALL_RANGE_M[1]
    assert clean.label == "platform"
    assert {"left_wrist_yaw_link", "left_knee_link"} <= set(clean.contact_links)


def test_no_geom_enters_the_box_or_the_floor(g1_model, clean):
    to_box, to_floor = _clearance(g1_model, clean)
    assert to_box.min() >= -TOLERANCE_M
    assert to_floor.min() >= -TOLERANCE_M


def test_noisy_clip_stays_out_of_the_true_box_but_for_resampling_corners(g1_model, noisy):
    # Placements drawn below the top rest on it and the noisy solution moves little between
    # frames, so resampling it between frames cuts at most a few millimetres into the box
    # and the floor (1.8 and 2.1 mm on this seed, up to 1 cm on others); glitch frames may
    # go deeper. Before, the solution jumped where a foot or toe left the top, and the
    # resampled poses between the jumps cut 1-7 cm into the box (3.2 cm on this seed).
    to_box, to_floor = _clearance(g1_model, noisy)
    keep = np.ones(len(to_box), bool)
    keep[noisy.meta["glitch_frames"]] = False
    assert to_box[keep].min() >= -0.01
    assert to_floor[keep].min() >= -0.01


def _site_heights(rm, clip, sites):
    """World heights (T, S) of the climb model's sites over the clip."""
    model, _ = climb_model(rm, clip.terrain.boxes)
    data = mujoco.MjData(model)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s) for s in sites]
    qpos = rm.qpos(clip.motion.root_pos_w, clip.motion.root_quat_w, clip.motion.joint_pos)
    out = np.empty((len(qpos), len(ids)))
    for i, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        out[i] = data.site_xpos[ids, 2]
    return out


def test_hands_knees_and_toes_rest_on_the_top(g1_model, clean):
    top = clean.terrain.boxes[0].top_center[2]
    # Radii of the hand, knee and sole capsules around the sites: a resting site is this high.
    radius = {"hand": 0.035, "knee": 0.045, "toe": 0.01}
    for group, sites in (("hand", HAND_SITES), ("knee", KNEE_SITES), ("toe", TOE_SITES)):
        lowest = _site_heights(g1_model, clean, sites) - radius[group]
        # Each rests on the top for a while: its lowest point within 5 mm above it.
        resting = (lowest > top - TOLERANCE_M) & (lowest < top + TOLERANCE_M)
        assert resting.sum(axis=0).min() >= 25, group


def test_feet_end_standing_on_the_top(g1_model, clean):
    kin = forward_kinematics(g1_model, clean.motion)
    ids = g1_model.body_ids(g1_model.robot.foot_bodies) - 1
    top = clean.terrain.boxes[0].top_center[2]
    ankle_z = kin.body_pos_w[-1, ids, 2]
    np.testing.assert_allclose(ankle_z - top, foot_shape(g1_model).sole_drop_m, atol=0.005)


def test_foot_stance_marks_the_inside_of_holds():
    foot = np.zeros(3)
    eff = Effector(
        "left_ankle_roll_link",
        "body",
        (Move(0.2, 0.2, foot), Move(0.6, 0.0, None)),
        initial=(foot, None),
    )
    held = foot_stance(SimpleNamespace(effectors=(eff, eff)), 40)
    t = np.arange(40) / FPS
    # Held before the first move and between its end (0.4 s) and the release (0.6 s): from
    # the settling time after a landing to one frame before the next move.
    expected = (t < 0.2 - 1 / FPS) | ((t > 0.4 + SETTLE_S) & (t < 0.6 - 1 / FPS))
    np.testing.assert_array_equal(held[0], expected)
    np.testing.assert_array_equal(held[1], expected)


def test_climb_model_keeps_the_robot_geom_ids(g1_model):
    model, world = climb_model(g1_model, (block(0.5, 1.0, 0.4, 0.7),))
    ids = g1_model.collision_geom_ids
    np.testing.assert_array_equal(model.geom_bodyid[ids], g1_model.model.geom_bodyid[ids])
    assert len(world) == 2 and all(model.geom_bodyid[g] != 0 for g in world)


def test_plan_draws_within_its_ranges(g1_model):
    for seed in range(5):
        plan = tall_box(np.random.default_rng(seed), foot_shape(g1_model), g1_model)
        assert TALL_RANGE_M[0] <= plan.meta["height_m"] <= TALL_RANGE_M[1]
        assert 0.7 <= plan.meta["depth_m"] <= 0.9


def test_noisy_placements_rest_on_their_support_at_the_lowest(g1_model):
    # Heights drawn far below the support (2 cm spread, up to 5 cm): none ends more than
    # GAP_M below its clean placement, the rest are spread as drawn.
    cfg = NoiseCfg(height_sd_m=0.02, height_max_m=0.05, tilt_sd_deg=0.0, edge_prob=0.0)
    plan = tall_box(np.random.default_rng(0), foot_shape(g1_model), g1_model)
    noisy, _ = perturb_plan(plan, Sole(*sole_capsules(g1_model)), np.random.default_rng(1), cfg)
    dz = np.array(
        [
            new.moves[i].end[2] - old.moves[i].end[2]
            for old, new in zip(plan.effectors, noisy.effectors, strict=True)
            for i in plan.contact_moves[old.frame]
        ]
    )
    assert dz.min() >= -GAP_M - 1e-12
    assert np.mean(np.isclose(dz, -GAP_M)) > 0.2 and dz.max() > 0.01


def test_frame_steps_bound_the_change_between_frames(g1_model):
    # A hand sent 40 cm away within one frame: unbounded, the IK gets most of the way at
    # once; bounded, no joint turns by more than 0.05 rad and the root moves 1 cm at most
    # per coordinate from one frame to the next.
    box = block(0.5, 1.0, 0.4, 0.7)
    t = 8
    pelvis = (np.tile([0.0, 0.0, 0.75], (t, 1)), np.tile([1.0, 0, 0, 0], (t, 1)))
    hand = Effector("left_hand_tip", "site", (Move(0.0, 1.0 / FPS, np.array([0.45, 0.45, 0.9])),))

    def steps(cfg):
        m = solve_climb(g1_model, (box,), (hand,), pelvis, pelvis[1], FPS, "t", cfg)
        return np.abs(np.diff(m.joint_pos, axis=0)).max(), np.abs(
            np.diff(m.root_pos_w, axis=0)
        ).max()

    free_joint, _ = steps(ClimbIkCfg())
    joint, root = steps(ClimbIkCfg(frame_step_rad=0.05, frame_step_m=0.01))
    assert free_joint > 0.2
    assert joint <= 0.05 + 1e-9 and root <= 0.01 + 1e-6


def test_a_joint_at_its_frame_step_does_not_hold_the_others_back(g1_model):
    # The same hand sent 44 cm away, bounded to 0.05 rad and 1 cm per frame. Scaling each
    # whole IK step down to the budget of its most used joint let one joint per frame spend
    # its budget and froze the rest: after 7 frames the hand was still 20 cm short. Bounded
    # coordinate by coordinate in the QP, the other joints go on moving (several spend their
    # budget in one frame) and the hand arrives.
    box = block(0.5, 1.0, 0.4, 0.7)
    t, goal = 8, np.array([0.45, 0.45, 0.9])
    pelvis = (np.tile([0.0, 0.0, 0.75], (t, 1)), np.tile([1.0, 0, 0, 0], (t, 1)))
    hand = Effector("left_hand_tip", "site", (Move(0.0, 1.0 / FPS, goal),))
    cfg = ClimbIkCfg(frame_step_rad=0.05, frame_step_m=0.01)
    m = solve_climb(g1_model, (box,), (hand,), pelvis, pelvis[1], FPS, "t", cfg)
    model, _ = climb_model(g1_model, (box,))
    data = mujoco.MjData(model)
    data.qpos[:] = g1_model.qpos(m.root_pos_w[-1:], m.root_quat_w[-1:], m.joint_pos[-1:])[0]
    mujoco.mj_kinematics(model, data)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "left_hand_tip")
    assert np.linalg.norm(data.site_xpos[site] - goal) < 0.01
    steps = np.abs(np.diff(m.joint_pos, axis=0))
    assert steps.max() <= 0.05 + 1e-9
    assert (steps[0] > 0.05 - 1e-6).sum() >= 3
