"""IK for whole-body climbs: hands, knees and feet placed by schedule, nothing inside a box.

The gait tracker (`bwm.synth.ik`) moves two feet along tracks planned in advance. A climb
also places hands and knees, and lets feet hang free, so where a link starts a move is only
known once the previous frames are solved. Here every effector (a site or body frame) follows
a schedule of `Move`s: each swings from wherever the link is when the move starts to its end
(rising first, as `traj.swing` does), then holds it; a link with no hold is free. The box and
the floor are geoms of the IK model, and mink's collision-avoidance limit keeps every robot
collision geom but the pelvis sphere (welded to the world through its free joint, which mink
skips) out of them; the plan keeps the pelvis high above the box.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from bwm.motion.motion import Motion
from bwm.robots.model import RobotModel, build_spec
from bwm.synth.ik import motion_from_qpos
from bwm.synth.traj import swing
from bwm.terrain import Box

HAND_SITES = ("left_hand_tip", "right_hand_tip")
"""Centres of the far end of the hand capsules (a hand rests on the end's sphere)."""
KNEE_SITES = ("left_knee_front", "right_knee_front")
"""Centres of the upper (knee) end of the knee capsules."""
TOE_SITES = ("left_toe_tip", "right_toe_tip")
"""Centres of the front end of the longest sole capsule (a kneeling foot rests on its toe)."""

TWIST_JOINTS = r"hip_(roll|yaw)|waist_(yaw|roll)"


@dataclass(frozen=True)
class Move:
    """One placement of one effector: swing there, then hold (or let go)."""

    start_s: float
    duration_s: float
    end: np.ndarray | None
    """Target position (3,), or None: the effector is free from `start_s` on."""
    quat: np.ndarray | None = None
    """Target orientation w, x, y, z held along the move and after (None: orientation free)."""
    clearance_m: float = 0.06
    """How far above the higher of start and end the swing rises."""
    hold: bool = True
    """Hold the end after the move (False: free once there)."""
    keep_orientation: bool = False
    """Hold the orientation the move ends with too (a toe that must not roll on its support)."""


@dataclass(frozen=True)
class Effector:
    """A frame of the robot and its schedule of moves (sorted, not overlapping)."""

    frame: str
    frame_type: str
    """"site" or "body"."""
    moves: tuple[Move, ...]
    initial: tuple[np.ndarray, np.ndarray | None] | None = None
    """Position and orientation held from the first frame until the first move (feet on the
    floor); None: free until then."""


@dataclass(frozen=True, kw_only=True)
class ClimbIkCfg:
    """Weights and limits of the climb tracker."""

    hold_cost: float = 100.0
    """Cost of a placed effector (it must not slip)."""
    move_cost: float = 10.0
    """Cost of a moving effector."""
    pelvis_position_cost: float = 5.0
    """Position cost of the pelvis (firmer than in a gait: with the feet free, the pelvis
    target is what lifts the body)."""
    pelvis_orientation_cost: float = 1.0
    """Orientation cost of the pelvis."""
    torso_orientation_cost: float = 0.5
    """Orientation cost of the torso."""
    posture_cost: float = 1e-2
    """Cost pulling every joint toward the default pose ..."""
    twist_posture_cost: float = 0.3
    """... and the hip roll and yaw and waist yaw and roll joints, harder: a folded leg
    otherwise reaches its knee target by twisting at the hip."""
    damping: float = 1e-3
    """Levenberg-Marquardt damping of the QP."""
    max_iters: int = 40
    """Most IK iterations per frame."""
    tol_m: float = 2e-5
    """Stop iterating a frame once every effector is this close to its target."""
    max_step_rad: float = 0.05
    """Largest change of any coordinate per iteration: the collision limit is linear in the
    step and only sees pairs within `detect_m`, so a long step could pass through the box."""
    detect_m: float = 0.10
    """Distance at which the collision limit starts to act."""
    min_gap_m: float = 0.0
    """Least distance the limit keeps between a robot geom and the box or floor ..."""
    contact_min_gap_m: float = 0.0
    """... and for the geoms of the scheduled bodies (negative: a noisy placement may sink
    into its support, as retargeted ones do)."""
    frame_step_rad: float = float("inf")
    """Largest change of any joint or root angle from one frame to the next (a bound on each
    coordinate of the frame's IK steps: one that reaches it stops, the others move on) ..."""
    frame_step_m: float = float("inf")
    """... and of the root position. Unbounded, the solution may jump between frames (a
    shoulder turning by a radian, the root by up to 13 cm when a foot or toe leaves the top);
    every solved frame is clear of the box, but a pose between two such frames is not, and a
    recaptured clip interpolates between them."""

    def __post_init__(self) -> None:
        if self.max_iters < 1 or self.tol_m <= 0 or self.detect_m <= self.min_gap_m:
            raise ValueError("ClimbIkCfg needs max_iters >= 1, tol_m > 0, detect_m > min_gap_m")
        if min(self.frame_step_rad, self.frame_step_m) <= 0:
            raise ValueError("ClimbIkCfg needs positive frame steps")


def _far_end(m: mujoco.MjModel, geom: int) -> np.ndarray:
    """The end of a capsule's axis farther from its body's origin, in the body frame."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, m.geom_quat[geom])
    axis = mat.reshape(3, 3)[:, 2] * m.geom_size[geom][1]
    ends = (m.geom_pos[geom] + axis, m.geom_pos[geom] - axis)
    return max(ends, key=lambda e: float(np.linalg.norm(e)))


def _toe(m: mujoco.MjModel, side: str) -> np.ndarray:
    """The frontmost capsule end of a foot, in the foot frame."""
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{side}_ankle_roll_link")
    ends = []
    for g in np.flatnonzero(m.geom_bodyid == bid):
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, m.geom_quat[g])
        axis = mat.reshape(3, 3)[:, 2] * m.geom_size[g][1]
        ends += [m.geom_pos[g] + axis, m.geom_pos[g] - axis]
    return max(ends, key=lambda e: e[0])


def _capsule(m: mujoco.MjModel, body: str, pick: int = 0) -> int:
    """The `pick`-th collision geom of a body, the one with the largest radius first."""
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
    geoms = [g for g in np.flatnonzero(m.geom_bodyid == bid) if m.geom_contype[g]]
    return sorted(geoms, key=lambda g: -m.geom_size[g][0])[pick]


def climb_model(rm: RobotModel, boxes: tuple[Box, ...]) -> tuple[mujoco.MjModel, list[int]]:
    """The robot with the boxes and a floor as world geoms and the hand and knee sites.

    Returns the model and the ids of its world geoms (floor first). The robot's qpos layout
    is unchanged, so solutions are `rm` configurations.
    """
    m = rm.model
    spec = build_spec(rm.robot, visual_meshes=False)
    for side in ("left", "right"):
        hand = _capsule(m, f"{side}_wrist_yaw_link")
        spec.body(f"{side}_wrist_yaw_link").add_site(name=f"{side}_hand_tip", pos=_far_end(m, hand))
        knee = _capsule(m, f"{side}_knee_link")
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, m.geom_quat[knee])
        axis = mat.reshape(3, 3)[:, 2] * m.geom_size[knee][1]
        top = max((m.geom_pos[knee] + axis, m.geom_pos[knee] - axis), key=lambda e: e[2])
        spec.body(f"{side}_knee_link").add_site(name=f"{side}_knee_front", pos=top)
        spec.body(f"{side}_ankle_roll_link").add_site(name=f"{side}_toe_tip", pos=_toe(m, side))
    # In a body of their own, after the robot's: geom ids follow the body tree, so the
    # robot's geoms keep their ids (`rm.collision_geom_ids`).
    world = spec.worldbody.add_body(name="climb_scene")
    names = ["climb_floor"]
    world.add_geom(name="climb_floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
    for i, box in enumerate(boxes):
        names.append(f"climb_box{i}")
        world.add_geom(
            name=names[-1],
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=box.center,
            quat=box.quat,
            size=box.half_extents,
        )
    model = spec.compile()
    if model.ngeom != m.ngeom + len(names):
        raise AssertionError("the climb model changed the robot's geoms")
    return model, [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]


def _split_geoms(rm: RobotModel, model: mujoco.MjModel, effectors) -> tuple[list, list]:
    """Robot collision geoms of the scheduled bodies, and the rest."""
    bodies = set()
    for e in effectors:
        kind = mujoco.mjtObj.mjOBJ_SITE if e.frame_type == "site" else mujoco.mjtObj.mjOBJ_BODY
        fid = mujoco.mj_name2id(model, kind, e.frame)
        bodies.add(int(model.site_bodyid[fid]) if e.frame_type == "site" else fid)
    geoms = [int(g) for g in rm.collision_geom_ids]
    placed = [g for g in geoms if int(model.geom_bodyid[g]) in bodies]
    return placed, [g for g in geoms if g not in placed]


def site_radius(rm: RobotModel, body: str) -> float:
    """Radius of the capsule a hand or knee site sits in (a resting site is this high)."""
    return float(rm.model.geom_size[_capsule(rm.model, body)][0])


class _Schedule:
    """Targets and costs of one effector, frame by frame, started from the solved pose."""

    def __init__(self, eff: Effector, task: mink.FrameTask, cfg: ClimbIkCfg) -> None:
        self.eff, self.task, self.cfg = eff, task, cfg
        self.start: mink.SE3 | None = None
        self.hold = eff.initial
        self.live = 0

    def set(self, t: float, pose: mink.SE3) -> bool:
        """Target of time `t` (seconds); returns whether the effector is tracked."""
        moves = self.eff.moves
        while self.live < len(moves) and t > moves[self.live].start_s + moves[self.live].duration_s:
            done = moves[self.live]
            quat = pose.rotation().wxyz.copy() if done.keep_orientation else done.quat
            self.hold = (done.end, quat) if done.end is not None and done.hold else None
            self.live, self.start = self.live + 1, None
        move = moves[self.live] if self.live < len(moves) else None
        if move is not None and t >= move.start_s and move.end is not None:
            if self.start is None:
                self.start = mink.SE3.from_rotation_and_translation(
                    pose.rotation().copy(), pose.translation().copy()
                )
            s = np.array([(t - move.start_s) / move.duration_s])
            p0 = self.start.translation()
            pos = swing(p0, move.end, s, max(p0[2], move.end[2]) + move.clearance_m)[0]
            return self._aim(pos, move.quat, self.cfg.move_cost, pose)
        if move is not None and t >= move.start_s:
            self.hold = None
        if self.hold is None:
            return self._aim(None, None, 0.0, pose)
        return self._aim(self.hold[0], self.hold[1], self.cfg.hold_cost, pose)

    def _aim(self, pos, quat, cost: float, pose: mink.SE3) -> bool:
        pos = pose.translation() if pos is None else pos
        rot = pose.rotation() if quat is None else mink.SO3(np.asarray(quat, float))
        self.task.set_target(mink.SE3.from_rotation_and_translation(rot, pos))
        self.task.set_position_cost(cost)
        self.task.set_orientation_cost(cost if quat is not None else 0.0)
        return cost > 0


class _FrameBudget(mink.Limit):
    """What is left of a frame's step budget, as bounds on every coordinate of the QP's step.

    Scaling a whole step down to the budget of its most used coordinate (`_within`) stops
    every joint once one of them has spent its budget: a foot leaving its toe rest then crept
    on at the pace of its ankle and hovered a few centimetres over the top for half a second,
    which reads as a foot at rest on something. As bounds, the other coordinates keep moving.
    """

    def __init__(self, budget: np.ndarray) -> None:
        self.moved = np.zeros_like(budget)
        # The bounded coordinates' selection and budgets: fixed for the frame, so made once.
        self._rows = np.eye(len(budget))[np.isfinite(budget)]
        self._bounded = self._rows @ np.nan_to_num(budget, posinf=0.0)

    def compute_qp_inequalities(
        self, configuration: mink.Configuration, dt: float
    ) -> mink.Constraint:
        """`-budget - moved <= step <= budget - moved` on the bounded coordinates.

        As `G step <= h`, the step being the QP's displacement of the coordinates (any `dt`).
        """
        rows, budget = self._rows, self._bounded
        moved = rows @ self.moved
        up, down = np.maximum(budget - moved, 0.0), np.maximum(budget + moved, 0.0)
        return mink.Constraint(G=np.r_[rows, -rows], h=np.r_[up, down])


def _within(moved: np.ndarray, vel: np.ndarray, budget: np.ndarray) -> float:
    """Largest scale in [0, 1] of `vel` that keeps `moved + scale * vel` within +-`budget`."""
    room = np.maximum(budget - np.sign(vel) * moved, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(vel != 0, room / np.abs(vel), np.inf)
    return float(min(1.0, scale.min()))


def solve_climb(
    rm: RobotModel,
    boxes: tuple[Box, ...],
    effectors: tuple[Effector, ...],
    pelvis: tuple[np.ndarray, np.ndarray],
    torso_quat: np.ndarray,
    fps: float,
    name: str,
    cfg: ClimbIkCfg | None = None,
) -> Motion:
    """Joint trajectory that places the effectors by schedule, clear of boxes and floor.

    Args:
        rm: The robot.
        boxes: Boxes in the plan's frame.
        effectors: The scheduled frames.
        pelvis: Pelvis positions (T, 3) and orientations (T, 4), the soft targets.
        torso_quat: Torso orientations (T, 4).
        fps: Frame rate.
        name: The motion's name.
        cfg: Weights and limits.
    """
    cfg = cfg or ClimbIkCfg()
    model, world_geoms = climb_model(rm, boxes)
    conf = mink.Configuration(model)
    pelvis_pos, pelvis_quat = pelvis
    q0 = rm.qpos(pelvis_pos[:1], pelvis_quat[:1], rm.robot.default_joint_pos_rad[None])
    conf.update(q0[0])
    schedules = [
        _Schedule(
            e, mink.FrameTask(e.frame, e.frame_type, position_cost=0.0, orientation_cost=0.0), cfg
        )
        for e in effectors
    ]
    root = mink.FrameTask(
        rm.robot.root_body,
        "body",
        position_cost=cfg.pelvis_position_cost,
        orientation_cost=cfg.pelvis_orientation_cost,
    )
    torso = mink.FrameTask(rm.robot.torso_body, "body", position_cost=0.0, orientation_cost=1.0)
    torso.set_orientation_cost(cfg.torso_orientation_cost)
    cost = np.full(model.nv, cfg.posture_cost)
    twist = [i for i, n in enumerate(rm.robot.joint_names) if re.search(TWIST_JOINTS, n)]
    cost[rm.joint_dof_adr[twist]] = cfg.twist_posture_cost
    posture = mink.PostureTask(model, cost=cost)
    posture.set_target(q0[0])
    limits = [mink.ConfigurationLimit(model)]
    for geoms, gap in zip(
        _split_geoms(rm, model, effectors), (cfg.contact_min_gap_m, cfg.min_gap_m), strict=True
    ):
        limits.append(
            mink.CollisionAvoidanceLimit(
                model,
                [(geoms, world_geoms)],
                minimum_distance_from_collisions=gap,
                collision_detection_distance=cfg.detect_m,
            )
        )
    tasks = [s.task for s in schedules] + [root, torso, posture]
    qpos = np.empty((len(pelvis_pos), model.nq))
    # Per frame budget of every velocity coordinate (the free joint's first three are metres).
    budget = np.full(model.nv, cfg.frame_step_rad)
    budget[:3] = cfg.frame_step_m
    for i in range(len(qpos)):
        active = [
            s.task
            for s in schedules
            if s.set(i / fps, conf.get_transform_frame_to_world(s.eff.frame, s.eff.frame_type))
        ]
        root.set_target(
            mink.SE3.from_rotation_and_translation(mink.SO3(pelvis_quat[i]), pelvis_pos[i])
        )
        torso.set_target(
            mink.SE3.from_rotation_and_translation(mink.SO3(torso_quat[i]), np.zeros(3))
        )
        moved = np.zeros(model.nv)
        # The first frame starts from the default pose, not from a solved frame: unbounded.
        room = budget if i else np.full(model.nv, np.inf)
        bound = [_FrameBudget(room)] if np.isfinite(room).any() else []
        for _ in range(cfg.max_iters):
            for b in bound:
                b.moved = moved
            vel = mink.solve_ik(
                conf, tasks, 1.0, "daqp", damping=cfg.damping, limits=limits + bound
            )
            # Scaling a step down keeps it inside the limits (their bounds are >= 0).
            vel *= min(1.0, cfg.max_step_rad / max(np.abs(vel).max(), 1e-12))
            # The QP kept the step within the budget (`_FrameBudget`); this trims its tolerance.
            vel *= _within(moved, vel, room)
            if not vel.any():
                break
            moved += vel
            conf.integrate_inplace(vel, 1.0)
            if (
                max((np.linalg.norm(t.compute_error(conf)[:3]) for t in active), default=0)
                < cfg.tol_m
            ):
                break
        qpos[i] = conf.q
    return motion_from_qpos(name, fps, qpos, rm)
