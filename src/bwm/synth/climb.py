"""The tall box: walk up to a 60-80 cm box, hands on its top, knees onto it, then feet, stand.

The G1's hips are 0.66 m above the floor standing straight, so a knee onto a 60-80 cm top
cannot come from a standing leg: with both hands placed on the top, the body is lifted
(a pull-up, kinematically: the pelvis target rises while the feet let go) and the knees swing
onto the top. Every swing rises above the top before it moves over it (`traj.swing`), and
the IK keeps every collision geom out of the box and floor (`climb_ik`), so no thigh or shin
passes through the front edge. The sequence (local frame, box front edge at x = `edge`):

1. stand, one step-to toward the box (ankles 28-32 cm short of its front edge);
2. lean and place both hands on the top, 27-32 cm past the edge;
3. pull up: the feet let go, the knees land 34-38 cm past the edge and the toes behind them
   (kneeling on knees and toes: the ankle cannot point a foot flat behind a shin lying on
   the top, and a foot left hanging in the air would read as standing on something);
4. move each hand further onto the top;
5. one foot, then the other, lifts off its toe and swings forward onto the top, the knee
   leading it up under the chest (a half kneel, then a squat);
6. stand up on the box; the hands let go of the top and come back beside the body.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from bwm.motion.motion import Motion
from bwm.robots.model import RobotModel
from bwm.synth.climb_ik import Effector, Move, site_radius
from bwm.synth.noise import NoiseCfg, Sole, capture_resample, draw_placement
from bwm.synth.plan import FPS, STANCE_Y_M, FootShape, block, pelvis_blend, stand_z
from bwm.synth.traj import yaw_quat

TALL_RANGE_M = (0.60, 0.80)
"""Heights of the tall box."""
GAP_M = 0.002
"""Air between a resting hand, knee or sole and the top (the IK keeps geoms out of the box)."""
PELVIS_ABOVE_ANKLE_M = 0.68
"""Standing pelvis height above the ankle frame (as the gait kinds)."""
HAND_Y_M = 0.20
"""Half distance between the hands on the top."""
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
SOLE_RADIUS_M = 0.01
"""Radius of the G1's sole capsules (a toe rests on one's end)."""
SIDES = ("left", "right")
SETTLE_S = 0.1
"""Time a landed foot is given to come to rest on its target (`foot_stance`)."""


@dataclass(frozen=True)
class ClimbPlan:
    """Schedules, soft pelvis and torso targets and the box of one tall-box clip."""

    effectors: tuple[Effector, ...]
    pelvis_pos: np.ndarray
    """(T, 3)."""
    pelvis_quat: np.ndarray
    """(T, 4)."""
    torso_quat: np.ndarray
    """(T, 4)."""
    boxes: tuple
    meta: dict
    contact_moves: dict[str, list[int]]
    """Per effector frame, the indices of its moves that end resting on a support."""


@dataclass(frozen=True)
class _Scene:
    """What one clip draws, and the heights its placements rest at (local frame, metres)."""

    height: float
    edge: float
    depth: float
    half_w: float
    ankle_x: float
    """Where the feet stand on the floor before the climb."""
    hands_x: float
    hands_far_x: float
    knee_x: float
    feet_x: float
    """Where the feet stand on the top."""
    lead: int
    """The foot that steps first (0 left, 1 right)."""
    hand_z: float
    knee_z: float
    toe_z: float
    floor_z: float
    top_z: float
    """Ankle heights of a flat foot on the floor and on the top."""


# Phase starts (s): step-to, reach, pull-up, hands forward, feet onto the top, stand up, end.
T_STEP, T_REACH = 1.0, 2.4
T_KNEEL = T_REACH + 1.0
T_HANDS = T_KNEEL + 2.0
T_FEET = T_HANDS + 1.6
T_STAND = T_FEET + 3.4
T_END = T_STAND + 2.5


def _draw(rng: np.random.Generator, shape: FootShape, rm: RobotModel) -> _Scene:
    height = rng.uniform(*TALL_RANGE_M)
    edge, depth, half_w = rng.uniform(0.55, 0.62), rng.uniform(0.7, 0.9), rng.uniform(0.35, 0.45)
    ankle_x = edge - rng.uniform(0.28, 0.32)
    hands_x, hands_far_x = edge + rng.uniform(0.27, 0.32), edge + rng.uniform(0.48, 0.54)
    knee_x = edge + rng.uniform(0.34, 0.38)
    feet_x = edge + rng.uniform(0.33, 0.37)
    return _Scene(
        height=height,
        edge=edge,
        depth=depth,
        half_w=half_w,
        ankle_x=ankle_x,
        hands_x=hands_x,
        hands_far_x=hands_far_x,
        knee_x=knee_x,
        feet_x=feet_x,
        lead=int(rng.integers(2)),
        hand_z=height + site_radius(rm, "left_wrist_yaw_link") + GAP_M,
        knee_z=height + site_radius(rm, "left_knee_link") + GAP_M,
        toe_z=height + SOLE_RADIUS_M + GAP_M,
        floor_z=stand_z(shape, 0.0),
        top_z=stand_z(shape, height) + GAP_M,
    )


def _leg(sc: _Scene, k: int) -> tuple[Effector, Effector, Effector]:
    """Foot, knee and toe schedules of leg `k` (0 left, 1 right)."""
    y, side = STANCE_Y_M * (1 - 2 * k), SIDES[k]
    first = T_STEP if k == sc.lead else T_STEP + 1.15
    # Each foot lifts off its toe as its knee rises (a toe left resting while the knee rises
    # rolls the sole onto the top), the trailing one after the lead.
    up = (T_FEET if k == sc.lead else T_FEET + 1.7) - 0.2
    foot = Effector(
        f"{side}_ankle_roll_link",
        "body",
        (
            Move(first, 0.8, np.array([sc.ankle_x, y, sc.floor_z]), LEVEL, 0.07),
            Move(T_KNEEL + 0.2, 0.0, None),
            Move(up, 1.4, np.array([sc.feet_x, y, sc.top_z]), LEVEL, 0.10),
        ),
        initial=(np.array([0.0, y, sc.floor_z]), LEVEL),
    )
    lift = np.array([sc.feet_x + 0.02, y, sc.knee_z + 0.30])
    knee = Effector(
        f"{side}_knee_front",
        "site",
        (
            Move(T_KNEEL + 0.3, 1.1, np.array([sc.knee_x, y, sc.knee_z]), None, 0.08),
            Move(up, 0.9, lift, None, 0.02, hold=False),
        ),
    )
    toe_at = np.array([sc.knee_x - 0.30, y, sc.toe_z])
    toe = Effector(
        f"{side}_toe_tip",
        "site",
        (
            Move(T_KNEEL + 0.35, 1.05, toe_at, None, 0.10, keep_orientation=True),
            Move(up, 0.0, None),
        ),
    )
    return foot, knee, toe


def _hand(sc: _Scene, k: int) -> Effector:
    """Schedule of hand `k`: onto the top, further onto it, back beside the body."""
    y = HAND_Y_M * (1 - 2 * k)
    beside = np.array([sc.feet_x + 0.15, y, sc.top_z + 0.56])
    return Effector(
        f"{SIDES[k]}_hand_tip",
        "site",
        (
            # Briskly: a hand that leaves its resting place slowly reads as touching.
            Move(T_REACH, 0.6, np.array([sc.hands_x, y, sc.hand_z]), None, 0.06),
            Move(T_HANDS + 0.8 * k, 0.7, np.array([sc.hands_far_x, y, sc.hand_z]), None, 0.05),
            Move(T_STAND + 0.6, 1.2, beside, None, 0.03),
        ),
    )


def _body(sc: _Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pelvis positions (T, 3) and orientations (T, 4), torso orientations (T, 4)."""
    t = np.arange(round(T_END * FPS) + 1) / FPS
    p0 = sc.floor_z + PELVIS_ABOVE_ANKLE_M
    keys_x = [
        (T_STEP, 0.0),
        (T_STEP + 2.0, sc.ankle_x),
        (T_REACH + 0.7, sc.ankle_x - 0.04),
        (T_KNEEL + 0.3, sc.ankle_x - 0.04),
        (T_KNEEL + 1.4, sc.knee_x - 0.12),
        (T_HANDS, sc.knee_x - 0.12),
        (T_FEET, sc.knee_x + 0.05),
        (T_STAND, sc.feet_x - 0.05),
        (T_STAND + 1.8, sc.feet_x),
    ]
    # Up over the edge first (the pull-up), then down onto the knees.
    keys_z = [
        (T_REACH, p0),
        (T_REACH + 0.7, p0 - 0.05),
        (T_KNEEL, p0 - 0.05),
        (T_KNEEL + 1.0, sc.knee_z + 0.45),
        (T_KNEEL + 1.4, sc.knee_z + 0.36),
        (T_HANDS, sc.knee_z + 0.36),
        (T_FEET, sc.knee_z + 0.40),
        (T_FEET + 1.2, sc.knee_z + 0.45),
        (T_STAND, sc.top_z + 0.40),
        (T_STAND + 1.8, sc.top_z + PELVIS_ABOVE_ANKLE_M),
    ]
    keys_pitch = [
        (T_REACH, 0.0),
        (T_REACH + 0.7, 0.6),
        (T_KNEEL, 0.6),
        (T_KNEEL + 1.4, 1.1),
        (T_STAND, 1.1),
        (T_STAND + 1.8, 0.0),
    ]
    pelvis = np.stack([_ramp(t, keys_x), np.zeros(len(t)), _ramp(t, keys_z)], axis=1)
    pitch, zero = _ramp(t, keys_pitch), np.zeros(len(t))
    # The waist pitches at most 0.52 rad: the pelvis leans with the torso beyond that.
    pelvis_pitch = np.maximum(pitch - 0.45, 0.5 * pitch)
    return pelvis, yaw_quat(zero, pelvis_pitch), yaw_quat(zero, pitch)


def _ramp(t: np.ndarray, keys: list[tuple[float, float]]) -> np.ndarray:
    """Piecewise minimum-jerk scalar through (time, value) keys, shape (T,)."""
    return pelvis_blend(t, [(k, np.array([v])) for k, v in keys])[:, 0]


def tall_box(rng: np.random.Generator, shape: FootShape, rm: RobotModel) -> ClimbPlan:
    """Draw one tall-box climb: height 60-80 cm, depth 70-90 cm, half width 35-45 cm."""
    sc = _draw(rng, shape, rm)
    legs = [_leg(sc, k) for k in range(2)]
    hands = tuple(_hand(sc, k) for k in range(2))
    feet, knees, toes = (tuple(leg[i] for leg in legs) for i in range(3))
    effectors = (*feet, *knees, *toes, *hands)
    # Placements: moves that end held on a support (a hand's last move holds it in the air).
    contact = {
        e.frame: [i for i, m in enumerate(e.moves) if m.end is not None and m.hold]
        for e in effectors
    }
    for e in hands:
        contact[e.frame] = contact[e.frame][:2]
    box = block(sc.edge, sc.edge + sc.depth, sc.half_w, sc.height)
    meta = {"height_m": float(sc.height), "edge_m": float(sc.edge), "depth_m": float(sc.depth)}
    return ClimbPlan(effectors, *_body(sc), (box,), meta, contact)


def perturb_plan(
    plan: ClimbPlan, sole: Sole, rng: np.random.Generator, cfg: NoiseCfg
) -> tuple[ClimbPlan, dict]:
    """The plan with every placement off its support as a retargeted one is.

    Each move that ends on a support (floor or top) lands with the placement noise of the
    gait kinds (`noise.NoiseCfg`): the clip's offset plus a jitter along the support normal,
    an error along the heading and, for feet, a pitch and roll (a few on toe, heel or sole
    edge) with the sole's lowest point, not the ankle, at the drawn height. A height drawn
    more than `GAP_M` below the clean placement rests on the support instead: the IK keeps
    every geom out of the box, and a target inside it makes the IK strain against its
    collision limit (the hands sank 8 mm in and the arms turned at full speed frame after
    frame).
    """
    offset = float(rng.normal(cfg.clip_offset_mean_m, cfg.clip_offset_sd_m))
    level_drop = sole.drop(np.eye(3)[None])[0]
    effectors = []
    for eff in plan.effectors:
        moves = list(eff.moves)
        for i in plan.contact_moves[eff.frame]:
            move, p = moves[i], draw_placement(rng, cfg, offset)
            if move.end is None:
                raise ValueError("a contact move needs an end")
            end, quat = move.end.copy(), move.quat
            end[0] += p["shift"]
            end[2] += max(p["dz"], -GAP_M)
            if quat is not None:
                tilt = Rotation.from_quat(quat[[1, 2, 3, 0]]) * Rotation.from_euler("xy", p["tilt"])
                quat = tilt.as_quat()[[3, 0, 1, 2]]
                end[2] += sole.drop(tilt.as_matrix()[None])[0] - level_drop
            moves[i] = replace(move, end=end, quat=quat)
        effectors.append(replace(eff, moves=tuple(moves)))
    return replace(plan, effectors=tuple(effectors)), {"clip_offset_m": offset}


def recapture(motion: Motion, rng: np.random.Generator, cfg: NoiseCfg) -> Motion:
    """The motion as captured at `cfg.capture_hz` (root jitter) and resampled at a random phase.

    The gait kinds resample their IK targets; a climb's targets are found while solving, so
    the solved motion is resampled instead.
    """
    root = capture_resample(motion.root_pos_w, motion.fps, rng, cfg, True)
    quat = capture_resample(motion.root_quat_w, motion.fps, rng, cfg, False)
    joints = capture_resample(motion.joint_pos, motion.fps, rng, cfg, False)
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    return replace(motion, root_pos_w=root, root_quat_w=quat, joint_pos=joints)


def foot_stance(plan: ClimbPlan, num_frames: int) -> np.ndarray:
    """Frames where each foot (left, right) is held still, shape (2, T).

    A frame counts when it lies inside a hold, `SETTLE_S` after the hold starts (a foot
    landing from a long swing lags its target by a few frames) and one frame before it ends.
    """
    t = np.arange(num_frames) / FPS
    still = np.zeros((2, num_frames), bool)
    feet = [e for e in plan.effectors if e.frame_type == "body"]
    for k, eff in enumerate(feet):
        starts = [m.start_s for m in eff.moves] + [np.inf]
        spans = [(-np.inf, starts[0])] if eff.initial is not None else []
        spans += [
            (m.start_s + m.duration_s, starts[i + 1])
            for i, m in enumerate(eff.moves)
            if m.end is not None and m.hold
        ]
        for a, b in spans:
            still[k] |= (t > a + SETTLE_S) & (t < b - 1.0 / FPS)
    return still
