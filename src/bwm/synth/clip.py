"""`make_clip`: plan, solve, place in the world, and cache one procedural clip (as .npz)."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path

import numpy as np

from bwm.motion.kinematics import forward_kinematics
from bwm.motion.motion import Motion
from bwm.robots import get_robot
from bwm.robots.model import RobotModel
from bwm.synth import climb, kinds
from bwm.synth.climb_ik import ClimbIkCfg, solve_climb
from bwm.synth.ik import solve
from bwm.synth.noise import NoiseCfg, Sole, glitch, perturb_targets
from bwm.synth.plan import FPS, FootShape, Plan, foot_shape, sole_capsules
from bwm.synth.traj import yaw_quat
from bwm.terrain import Box, Terrain
from bwm.terrain.annotate.sampling import sample_links, to_world

SYNTH_VERSION = 9
"""Bump when a change alters generated clips, so cached ones are regenerated."""
NOISE_VERSION = 2
"""Bump when a change alters only the noisy clips."""
CLIMB_VERSION = 8
"""Bump when a change alters only the tall-box clips (their cache names carry it)."""
SEAT_RANGE_M = (0.40, 0.50)
SEAT_HALF_WIDTH_M = 0.16
SEAT_DEPTH_M = 0.40


@dataclass(frozen=True)
class SynthClip:
    """One procedural clip and its truth."""

    kind: str
    seed: int
    motion: Motion
    terrain: Terrain
    """The true supports (floor excluded), world frame."""
    label: str
    """Terrain label (one of `bwm.motion.corpus.TERRAIN_LABELS`)."""
    meta: dict
    contact_links: tuple[str, ...] = ()
    """Links the supports are touched with (empty: the robot's default, the ankles)."""
    stance: np.ndarray | None = None
    """Frames where each foot's target is still, (left, right), shape (2, T)."""


SEAT_LINKS = ("pelvis", "left_hip_roll_link", "right_hip_roll_link")
"""What a seated G1 rests on: on mjlab's collision model the hip-roll capsules hang 4-5 cm
below the pelvis sphere once the thighs are flexed, so they are the buttocks."""


def _seat(
    rng: np.random.Generator, shape: FootShape, rm: RobotModel, name: str, noise=None
) -> tuple:
    height = rng.uniform(*SEAT_RANGE_M)
    state = rng.bit_generator.state
    targets, seat_x, seated = kinds.seat_targets(rng, shape, height)
    motion = solve(rm, targets, FPS, name)
    # Raise or lower the seated pelvis so the lowest seat link rests exactly on the seat,
    # then solve again from the same draws.
    pts, _ = _surface(rm, motion, SEAT_LINKS)
    low = pts[seated][..., 2].min(axis=1).mean()
    rng.bit_generator.state = state
    drop = kinds.SEAT_DROP_M + (height + 0.001 - low)
    targets, seat_x, seated = kinds.seat_targets(rng, shape, height, drop)
    motion = solve(rm, targets, FPS, name)
    seat_pts, _ = _surface(rm, motion, SEAT_LINKS)
    top = seat_pts[seated][..., 2].min() - 0.001
    # The seat reaches just past the front of what rests on it, but stops short of anything
    # else that dips below its top at any frame (on the G1 the thigh capsule hangs lower right
    # in front of the hip-roll capsules, and the feet are further ahead).
    resting = seat_pts[seated]
    resting = resting[resting[..., 2] < top + 0.006]
    front = resting[:, 0].max() + 0.01
    pts, names = _surface(rm, motion, _collision_links(rm))
    other = pts[:, ~np.isin(names, SEAT_LINKS)]
    dips = other[(other[..., 2] < top + 0.003) & (np.abs(other[..., 1]) < SEAT_HALF_WIDTH_M)]
    dips = dips[dips[:, 0] > resting[:, 0].min()]
    if len(dips):
        front = min(front, dips[:, 0].min() - 0.003)
    back = seat_x - SEAT_DEPTH_M
    box = Box(
        np.array([(back + front) / 2, 0.0, top / 2]),
        np.array([1.0, 0, 0, 0]),
        np.array([(front - back) / 2, SEAT_HALF_WIDTH_M, top / 2]),
    )
    meta = {"height_m": float(top), "front_m": float(front), "seat_x_m": float(seat_x)}
    if noise is not None:
        # The seat stays where the clean clip sat; the noisy clip sits a little off it.
        motion, drawn = _noisy_solve(rm, _sink_seated(targets, seated, noise[0]), name, *noise)
        meta |= drawn
    return motion, Plan(targets, (box,), "seat", meta)


def _sink_seated(targets, seated: np.ndarray, rng: np.random.Generator):
    """Targets with the seated pelvis a little lower or higher (blended in and out)."""
    weight = np.convolve(seated.astype(float), np.ones(15) / 15, mode="same")
    pelvis = targets.pelvis_pos.copy()
    pelvis[:, 2] += rng.uniform(-0.01, 0.01) * weight
    return replace(targets, pelvis_pos=pelvis)


def _noisy_solve(rm, targets, name, rng, cfg: NoiseCfg):
    noisy, drawn = perturb_targets(targets, Sole(*sole_capsules(rm)), FPS, rng, cfg)
    motion, frames = glitch(solve(rm, noisy, FPS, name), rng, cfg)
    return motion, drawn | {"glitch_frames": frames}


def _surface(rm: RobotModel, motion: Motion, links: tuple[str, ...]):
    """Surface points (T, N, 3) of `links` over the clip and the link name of each point."""
    kin = forward_kinematics(rm, motion)
    samples = sample_links(rm, links, 0.01)
    pts, _ = to_world(samples, kin.geom_xpos, kin.geom_xmat)
    return pts, np.array(links)[samples.link]


def _collision_links(rm: RobotModel) -> tuple[str, ...]:
    bodies = set(rm.model.geom_bodyid[rm.collision_geom_ids])
    return tuple(rm.model.body(int(b)).name for b in sorted(bodies))


BUILDERS: dict[str, Callable[[np.random.Generator, FootShape], Plan]] = {
    "step": kinds.step_box,
    "stairs": kinds.stairs,
    "flat": kinds.flat,
    "platform": kinds.platform,
}
KINDS = ("step", "seat", "stairs", "flat", "platform", "tallbox")
"""Clip kinds: box step-up and down, seat, staircase, flat ground, walk onto a platform, climb
a tall box on hands and knees (new kinds go last: a kind's index seeds its clips)."""
CLIMB_LINKS = (
    "left_wrist_yaw_link",
    "right_wrist_yaw_link",
    "left_knee_link",
    "right_knee_link",
)
"""What a climb touches its box with besides the feet: hands and knees (shins)."""


@cache
def _robot_model() -> RobotModel:
    return RobotModel.build(get_robot("g1"))


def _place(motion: Motion, boxes: tuple[Box, ...], yaw: float, offset: np.ndarray):
    q = yaw_quat(np.array(yaw))
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    root_quat = _quat_mul(q, motion.root_quat_w)
    moved = Motion(
        name=motion.name,
        fps=motion.fps,
        root_pos_w=motion.root_pos_w @ rot.T + offset,
        root_quat_w=root_quat,
        joint_pos=motion.joint_pos,
        joint_names=motion.joint_names,
        source=motion.source,
    )
    placed = tuple(
        Box(rot @ b.center + offset, _quat_mul(q, b.quat[None])[0], b.half_extents) for b in boxes
    )
    return moved, placed


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b.T
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def generate(kind: str, seed: int, noise: NoiseCfg | None = None) -> SynthClip:
    """Build one clip without the cache; with `noise`, the same scene under retargeting noise."""
    if kind not in KINDS:
        raise ValueError(f"unknown clip kind {kind!r}; kinds are {KINDS}")
    rm = _robot_model()
    rng = np.random.default_rng([SYNTH_VERSION, KINDS.index(kind), seed])
    # The noise has its own stream, so a noisy clip shares its clean twin's scene.
    noise_rng = np.random.default_rng([SYNTH_VERSION, KINDS.index(kind), seed, NOISE_VERSION])
    shape = foot_shape(rm)
    name = f"synth_{kind}{'_noisy' if noise else ''}_{seed:04d}"
    drawn = {}
    if kind == "tallbox":
        motion, boxes, meta, drawn = _climb(rng, shape, rm, name, noise and (noise_rng, noise))
        label, stance = "platform", drawn.pop("stance")
    else:
        if kind == "seat":
            motion, plan = _seat(rng, shape, rm, name, noise and (noise_rng, noise))
        else:
            plan = BUILDERS[kind](rng, shape)
            if noise is None:
                motion = solve(rm, plan.targets, FPS, name)
            else:
                motion, drawn = _noisy_solve(rm, plan.targets, name, noise_rng, noise)
        boxes, meta, label, stance = plan.boxes, plan.meta, plan.label, _stance(plan)
    yaw, offset = rng.uniform(-np.pi, np.pi), np.append(rng.uniform(-1.0, 1.0, 2), 0.0)
    motion, boxes = _place(motion, boxes, yaw, offset)
    terrain = Terrain(boxes, (), f"bwm.synth:{kind}:{seed}", {"version": SYNTH_VERSION})
    meta = {**meta, **drawn, "yaw_rad": yaw, "offset_m": offset.tolist(), "noisy": bool(noise)}
    extra = {"seat": SEAT_LINKS[1:], "tallbox": CLIMB_LINKS}.get(kind)
    links = get_robot("g1").contact_links_default + extra if extra else ()
    return SynthClip(kind, seed, motion, terrain, label, meta, links, stance)


NOISY_SINK_M = 0.0
"""How far the hands, knees and feet of a noisy climb may sink into the box or floor (none:
a placement drawn below the top rests on it, `climb.perturb_plan`)."""
NOISY_FRAME_STEP_RAD = 0.08
"""Largest change of a joint or root angle between frames of a noisy climb's solution ..."""
NOISY_FRAME_STEP_M = 0.02
"""... and of its root position: `climb.recapture` interpolates between frames, and a pose
between two far apart is not clear of the box (with 0.15 rad and 4 cm it entered the box by
up to 1.2 cm; unbounded, by up to 3.4 cm where a foot leaving the top jumped the body)."""


def _climb(rng: np.random.Generator, shape: FootShape, rm: RobotModel, name: str, noise=None):
    """Solve a tall-box climb, clean or noisy (placements off the top, recaptured, glitched)."""
    plan = climb.tall_box(rng, shape, rm)
    drawn, clean = {}, plan
    if noise is not None:
        noise_rng, cfg = noise
        plan, drawn = climb.perturb_plan(plan, Sole(*sole_capsules(rm)), noise_rng, cfg)
    ik = ClimbIkCfg()
    if noise is not None:
        ik = ClimbIkCfg(
            contact_min_gap_m=-NOISY_SINK_M,
            frame_step_rad=NOISY_FRAME_STEP_RAD,
            frame_step_m=NOISY_FRAME_STEP_M,
        )
    motion = solve_climb(
        rm,
        plan.boxes,
        plan.effectors,
        (plan.pelvis_pos, plan.pelvis_quat),
        plan.torso_quat,
        FPS,
        name,
        ik,
    )
    if noise is not None:
        motion, frames = glitch(climb.recapture(motion, noise_rng, cfg), noise_rng, cfg)
        drawn["glitch_frames"] = frames
    drawn["stance"] = climb.foot_stance(plan, motion.num_frames)
    return motion, clean.boxes, clean.meta, drawn


def _stance(plan: Plan) -> np.ndarray:
    """Frames where a foot target equals both its neighbours, shape (2, T)."""
    pos = plan.targets.foot_pos
    same = np.linalg.norm(np.diff(pos, axis=1), axis=-1) < 1e-9
    still = np.zeros(pos.shape[:2], bool)
    still[:, 1:-1] = same[:, 1:] & same[:, :-1]
    return still


def cache_root() -> Path:
    """Folder of cached clips (.npz): $BWM_CACHE/synth (default ~/.cache/bwm/synth)."""
    return Path(os.environ.get("BWM_CACHE", Path.home() / ".cache" / "bwm")) / "synth"


def make_clip(kind: str, seed: int, *, noisy: bool = False, use_cache: bool = True) -> SynthClip:
    """One procedural clip of `kind` (one of `KINDS`) drawn from `seed`.

    Args:
        kind: One of `KINDS`.
        seed: Any non-negative integer; the same (kind, seed) always gives the same clip.
        noisy: The same scene performed under retargeting noise (`bwm.synth.noise`,
            default `NoiseCfg`); its terrain is the clean clip's.
        use_cache: Read and write the on-disk cache (IK takes about a second per clip).
    """
    from bwm.synth.cache import read_clip, write_clip

    tag = f"{kind}{CLIMB_VERSION}" if kind == "tallbox" else kind
    stem = f"{tag}_noisy{NOISE_VERSION}_{seed}" if noisy else f"{tag}_{seed}"
    path = cache_root() / f"v{SYNTH_VERSION}" / f"{stem}.npz"
    cached = read_clip(path) if use_cache and path.is_file() else None
    if cached is not None:
        return cached
    clip = generate(kind, seed, NoiseCfg() if noisy else None)
    if use_cache:
        write_clip(path, clip)
    return clip


def make_clips(
    kind: str, count: int, first_seed: int = 0, *, noisy: bool = False
) -> list[SynthClip]:
    """`count` clips of one kind with consecutive seeds."""
    return [make_clip(kind, first_seed + i, noisy=noisy) for i in range(count)]
