"""The procedural clip kinds: box step, seat, stairs, flat ground, platform walk.

Each builder draws its dimensions from the generator and returns a local `Plan`. Ranges: box
10-40 cm, seat 40-50 cm, 3-6 treads of rise 10-20 cm and run 25-35 cm, platform 15-35 cm high
and 1.1-1.4 m long.
"""

from __future__ import annotations

import numpy as np

from bwm.synth.ik import Targets
from bwm.synth.plan import (
    FPS,
    FootShape,
    Plan,
    block,
    pelvis_blend,
    sequence,
    stand_z,
    two_feet,
    walk_targets,
)
from bwm.synth.traj import yaw_quat

PELVIS_ABOVE_ANKLE_M = 0.68
"""Pelvis height above the lower ankle in a gait (the default pose has 0.722)."""
STEP_RANGE_M = (0.10, 0.40)
"""Heights of the box stepped onto."""
SWING_S = 0.8
PAUSE_S = 0.35
HOLD_S = 1.0


def step_box(rng: np.random.Generator, shape: FootShape) -> Plan:
    """Step up onto a box from the floor, stand, and step back down to where it started.

    Stepping down off the far side needs a long forward reach from a deeply bent stance leg,
    which the flat-footed G1 cannot make within its ankle range; stepping back mirrors the
    step up.
    """
    height = rng.uniform(*STEP_RANGE_M)
    edge, depth, half_w = rng.uniform(0.28, 0.32), rng.uniform(0.30, 0.36), rng.uniform(0.3, 0.4)
    on_box = edge + 0.03 - shape.x_min_m
    steps, t_end = sequence(
        [(on_box, height)], shape, int(rng.integers(2)), HOLD_S, SWING_S, PAUSE_S
    )
    more, t_end = sequence([0.0], shape, int(rng.integers(2)), t_end + HOLD_S, SWING_S, PAUSE_S)
    start = two_feet(0.0, stand_z(shape, 0.0))
    targets = walk_targets(start, steps + more, t_end + HOLD_S, PELVIS_ABOVE_ANKLE_M)
    box = block(edge, edge + depth, half_w, height)
    return Plan(targets, (box,), "platform", {"height_m": height})


PLATFORM_RANGE_M = (0.15, 0.35)
"""Heights of the platform walked onto."""


def platform(rng: np.random.Generator, shape: FootShape) -> Plan:
    """Step up onto a long platform and walk a few strides along it."""
    height = rng.uniform(*PLATFORM_RANGE_M)
    edge, depth, half_w = rng.uniform(0.28, 0.32), rng.uniform(1.1, 1.4), rng.uniform(0.4, 0.6)
    on_box = edge + 0.03 - shape.x_min_m
    stride = rng.uniform(0.2, 0.28)
    holds = [(on_box + stride * i, height) for i in range(int(rng.integers(3, 5)))]
    steps, t_end = sequence(holds, shape, int(rng.integers(2)), HOLD_S, SWING_S, PAUSE_S)
    start = two_feet(0.0, stand_z(shape, 0.0))
    targets = walk_targets(start, steps, t_end + HOLD_S, PELVIS_ABOVE_ANKLE_M)
    box = block(edge, edge + depth, half_w, height)
    return Plan(targets, (box,), "platform", {"height_m": height})


def stairs(rng: np.random.Generator, shape: FootShape) -> Plan:
    """Climb a staircase step-to (both feet on every tread) and stand on the top tread."""
    n = int(rng.integers(3, 7))
    rise, run = rng.uniform(0.10, 0.20), rng.uniform(0.25, 0.35)
    first, half_w = rng.uniform(0.22, 0.28), rng.uniform(0.35, 0.45)
    holds = [(first + (i + 0.5) * run - shape.center_x_m, (i + 1) * rise) for i in range(n)]
    steps, t_end = sequence(holds, shape, int(rng.integers(2)), HOLD_S, SWING_S, PAUSE_S)
    start = two_feet(0.0, stand_z(shape, 0.0))
    targets = walk_targets(start, steps, t_end + HOLD_S, PELVIS_ABOVE_ANKLE_M, 0.1)
    boxes = tuple(
        block(first + i * run, first + (i + 1) * run, half_w, (i + 1) * rise) for i in range(n)
    )
    return Plan(targets, boxes, "stairs", {"treads": n, "rise_m": rise, "run_m": run})


SEAT_DROP_M = 0.15
"""First guess of the pelvis height above the seat (the pelvis sphere's lowest point)."""


def seat_targets(
    rng: np.random.Generator, shape: FootShape, height: float, drop_m: float = SEAT_DROP_M
) -> tuple[Targets, float, np.ndarray]:
    """Stand, sit down onto a seat behind the robot, rest, stand up.

    Returns the targets, the seated pelvis x and a (T,) mask of the frames spent seated.
    """
    seat_x = rng.uniform(-0.30, -0.25)
    stand = np.array([0.0, 0.0, stand_z(shape, 0.0) + 0.70])
    sit = np.array([seat_x, 0.0, height + drop_m])
    down_s = rng.uniform(0.4, 0.5)
    t_sit, t_rest = HOLD_S, HOLD_S + down_s
    t_up, t_end = t_rest + HOLD_S, t_rest + HOLD_S + 1.2
    t = np.arange(round((t_end + HOLD_S) * FPS) + 1) / FPS
    pelvis_xy = pelvis_blend(
        t,
        [(t_sit, stand[:2]), (t_sit + 0.7 * down_s, sit[:2]), (t_up, sit[:2]), (t_end, stand[:2])],
    )
    pelvis_z = pelvis_blend(
        t, [(t_sit, stand[2:]), (t_rest, sit[2:]), (t_up, sit[2:]), (t_end, stand[2:])]
    )
    lean = pelvis_blend(
        t,
        [
            (t_sit, np.zeros(1)),
            (t_rest, np.full(1, 0.35)),
            (t_up, np.full(1, 0.35)),
            (t_end, np.zeros(1)),
        ],
    )[:, 0]
    feet = np.stack([np.tile(f.pos, (len(t), 1)) for f in two_feet(0.0, stand_z(shape, 0.0))])
    zero = np.zeros(len(t))
    targets = Targets(
        foot_pos=feet,
        foot_quat=np.stack([yaw_quat(zero)] * 2),
        pelvis_pos=np.concatenate([pelvis_xy, pelvis_z], axis=1),
        pelvis_quat=yaw_quat(zero),
        torso_quat=yaw_quat(zero, lean),
    )
    return targets, seat_x, (t >= t_rest) & (t <= t_up)


def flat(rng: np.random.Generator, shape: FootShape) -> Plan:
    """Flat ground: standing with sway, a squat, or a short walk (no supports)."""
    variant = ("stand", "squat", "walk")[int(rng.integers(3))]
    z = stand_z(shape, 0.0)
    start = two_feet(0.0, z)
    if variant == "walk":
        stride = rng.uniform(0.2, 0.3)
        holds = [stride * (i + 1) for i in range(int(rng.integers(3, 6)))]
        steps, t_end = sequence(holds, shape, int(rng.integers(2)), HOLD_S, SWING_S, PAUSE_S)
        targets = walk_targets(start, steps, t_end + HOLD_S, PELVIS_ABOVE_ANKLE_M)
        return Plan(targets, (), "flat", {"variant": variant})
    targets = walk_targets(start, [], 4.0, PELVIS_ABOVE_ANKLE_M)
    t = np.arange(len(targets.pelvis_pos)) / FPS
    depth = rng.uniform(0.15, 0.3) if variant == "squat" else rng.uniform(0.01, 0.03)
    dip = depth * 0.5 * (1 - np.cos(2 * np.pi * np.clip((t - 1.0) / 2.0, 0, 1)))
    sway = 0.0 if variant == "squat" else 0.03 * np.sin(2 * np.pi * 0.5 * t)
    pelvis = targets.pelvis_pos.copy()
    pelvis[:, 2] -= dip
    pelvis[:, 1] += sway
    targets = Targets(
        targets.foot_pos, targets.foot_quat, pelvis, targets.pelvis_quat, targets.torso_quat
    )
    return Plan(targets, (), "flat", {"variant": variant})
