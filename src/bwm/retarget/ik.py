"""The causal retargeter: one human keypoint frame in, one G1 pose out, by mink's differential IK.

Each frame (GMR's recipe, on bwm's own G1 model): scale the human by the height ratio, check
it (`checks`), update the foot locks (`contact`), set the targets of position tasks on the
keypoint points and orientation tasks on pelvis, torso, feet and hands, then run a few IK
iterations starting from the previous frame's solution. The QP keeps the joints inside their
limits and their speeds under the motors', the soles above the floor (`FloorLimit`) and the
arms off the legs and body (`SelfCollisionLimit`); a damping task and a weak pull towards the
default pose keep the solution smooth and unique. `qp.RetargetQP` builds and solves each
iteration's QP (mink's formulation, assembled into buffers made once).
Frame t reads frames <= t only, so the same object runs offline over a file and live.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from bwm.retarget.checks import FrameChecker
from bwm.retarget.config import (
    FOOT_SOLE_POINTS,
    KEYPOINT_POINTS,
    SELF_COLLISION_PAIRS,
    RetargetConfig,
)
from bwm.retarget.contact import SIDES, FootLock
from bwm.retarget.limits import FloorLimit, SelfCollisionLimit
from bwm.retarget.qp import RetargetQP
from bwm.retarget.skeleton import ALL_KEYPOINTS, HAND_KEYPOINTS
from bwm.retarget.targets import ORIENTED_LINKS, calibration, flatten, link_frames, triads
from bwm.retarget.tasks import OrientationsTask, PointsTask
from bwm.robots.base import Robot
from bwm.robots.model import RobotModel, build_spec

_K = {name: i for i, name in enumerate(ALL_KEYPOINTS)}
_ANKLES = np.array([_K[f"{s}_ankle"] for s in SIDES])
_TOES = np.array([_K[f"{s}_toe"] for s in SIDES])
_HANDS = np.array([_K[k] for k in HAND_KEYPOINTS])


def _site(name: str) -> str:
    return f"retarget_{name}"


def build_retarget_model(robot: Robot) -> RobotModel:
    """The robot without visual meshes, plus one site per keypoint point and sole point."""
    spec = build_spec(robot, visual_meshes=False)
    for name, (body, offset) in KEYPOINT_POINTS.items():
        spec.body(body).add_site(name=_site(name), pos=list(offset))
    for side in SIDES:
        for i, offset in enumerate(FOOT_SOLE_POINTS):
            spec.body(f"{side}_ankle_roll_link").add_site(
                name=_site(f"{side}_sole{i}"), pos=list(offset)
            )
    return RobotModel(robot, spec.compile())


@dataclass(frozen=True)
class RetargetStep:
    """The result of one frame."""

    qpos: np.ndarray
    """Robot qpos (root position, root quaternion w, x, y, z, joints in model order)."""
    rejected: str | None
    """Why the human frame was rejected (the previous pose is held), or None."""
    locked: np.ndarray
    """(2,) bool: left and right foot locked in contact."""


class Retargeter:
    """Human keypoints (K, 3) in `ALL_KEYPOINTS` order -> G1 poses, frame by frame."""

    def __init__(
        self, robot: Robot, config: RetargetConfig, *, human_height_m: float, fps: float
    ) -> None:
        if human_height_m <= 0 or fps <= 0:
            raise ValueError("human_height_m and fps must be positive")
        self.config, self.fps = config, fps
        self.scale = config.robot_height_m / human_height_m
        self.rm = build_retarget_model(robot)
        self.model = self.rm.model
        self.conf = mink.Configuration(self.model)
        self._build_tasks()
        self._calibrate()
        self.checker = FrameChecker(config.checks)
        self.feet = FootLock(config.contact)
        self.reset()

    # -- construction -------------------------------------------------------------------------

    def _build_tasks(self) -> None:
        w, m = self.config.weights, self.model
        cost = {
            "pelvis": w.pelvis_position,
            "left_ankle": w.foot_position,
            "right_ankle": w.foot_position,
            "left_toe": w.toe_position,
            "right_toe": w.toe_position,
            "left_wrist": w.hand_position,
            "right_wrist": w.hand_position,
            "left_elbow": w.elbow_knee_position,
            "right_elbow": w.elbow_knee_position,
            "left_knee": w.elbow_knee_position,
            "right_knee": w.elbow_knee_position,
            "left_hip": w.hip_shoulder_position,
            "right_hip": w.hip_shoulder_position,
            "left_shoulder": w.hip_shoulder_position,
            "right_shoulder": w.hip_shoulder_position,
        }
        self._pos_names = tuple(cost)
        self._pos_cost = np.array([cost[k] for k in self._pos_names])
        self._pos_idx = np.array([_K[k] for k in self._pos_names])
        self._ankle_rows = np.array([self._pos_names.index(f"{s}_ankle") for s in SIDES])
        self._toe_rows = np.array([self._pos_names.index(f"{s}_toe") for s in SIDES])
        self.points = PointsTask(
            m, np.array([m.site(_site(k)).id for k in self._pos_names]), self._pos_cost
        )
        rot_cost = {
            "pelvis": w.pelvis_orientation,
            "torso": w.torso_orientation,
            "left_foot": w.foot_orientation,
            "right_foot": w.foot_orientation,
            "left_hand": w.hand_orientation,
            "right_hand": w.hand_orientation,
        }
        self._rot_names = tuple(ORIENTED_LINKS)
        self._rot_cost = np.array([rot_cost[k] for k in self._rot_names])
        self._hand_rows = np.array([self._rot_names.index(f"{s}_hand") for s in SIDES])
        self._foot_rows = np.array([self._rot_names.index(f"{s}_foot") for s in SIDES])
        self.orientations = OrientationsTask(
            m, np.array([m.body(ORIENTED_LINKS[k]).id for k in self._rot_names]), self._rot_cost
        )
        self.posture = mink.PostureTask(m, cost=w.posture)
        self.damping = mink.DampingTask(m, cost=w.damping)
        self.tasks = [self.points, self.orientations, self.posture]
        if w.damping > 0:
            self.tasks.append(self.damping)
        self.limits: list[mink.Limit] = [mink.ConfigurationLimit(m, gain=0.95)]
        if self.config.velocity_limit_scale > 0:
            vel = self.rm.robot.velocity_limit_rad_s * self.config.velocity_limit_scale
            self.limits.append(
                mink.VelocityLimit(m, dict(zip(self.rm.robot.joint_names, vel, strict=True)))
            )
        soles = [_site(f"{s}_sole{i}") for s in SIDES for i in range(len(FOOT_SOLE_POINTS))]
        sole_ids = np.array([m.site(n).id for n in soles])
        self.limits.append(FloorLimit(m, sole_ids, self.config.floor_margin_m))
        self.limits.append(
            SelfCollisionLimit(
                m,
                list(SELF_COLLISION_PAIRS),
                minimum_distance_from_collisions=self.config.self_collision_margin_m,
                collision_detection_distance=self.config.self_collision_margin_m + 0.03,
            )
        )
        self._kp_site_ids = np.array([m.site(_site(k)).id for k in ALL_KEYPOINTS])
        self.qp = RetargetQP(
            self.conf, self.tasks, self.limits, damping=1e-4, solver=self.config.solver
        )

    def _calibrate(self) -> None:
        """Triad calibrations and the flat-foot geometry, from the robot's zero pose."""
        q0 = self.model.qpos0.copy()
        self.conf.update(q0)
        data = self.conf.data
        kp = data.site_xpos[self._kp_site_ids].copy()
        rot = {
            k: data.xmat[self.model.body(b).id].reshape(3, 3).copy()
            for k, b in ORIENTED_LINKS.items()
        }
        self.calib = calibration(kp, rot)
        self._calib_stack = np.stack([self.calib[k] for k in ORIENTED_LINKS])
        sole_z = data.xpos[self.model.body("left_ankle_roll_link").id, 2] + FOOT_SOLE_POINTS[0][2]
        self._flat_ankle_height_m = kp[_K["left_ankle"], 2] - sole_z
        # Toe relative to ankle of a flat foot heading along +x, in the world frame.
        self._flat_toe_offset = {s: kp[_K[f"{s}_toe"]] - kp[_K[f"{s}_ankle"]] for s in SIDES}
        q_default = q0.copy()
        q_default[self.rm.joint_qpos_adr] = self.rm.robot.default_joint_pos_rad
        self.q_default = q_default
        self.posture.set_target(q_default)

    # -- running ------------------------------------------------------------------------------

    def reset(self) -> None:
        """Start a new stream (the next accepted frame starts from the default pose)."""
        self.checker.reset()
        self.feet.reset()
        self._started = False
        self._t_s = 0.0
        self._anchor = [None, None]
        self.num_fallbacks = 0
        self.conf.update(self.q_default)

    @property
    def qpos(self) -> np.ndarray:
        """The current solution (a copy)."""
        return self.conf.data.qpos.copy()

    def step(self, human_kp_w: np.ndarray, t_s: float | None = None) -> RetargetStep:
        """Retarget one human frame, keypoints (K, 3) in metres, world frame, z up.

        Args:
            human_kp_w: Unscaled human keypoints in `ALL_KEYPOINTS` order (NaN where absent).
            t_s: Capture time; default: one frame period after the previous call.
        """
        t_s = self._t_s + 1.0 / self.fps if t_s is None else t_s
        dt_s = max(t_s - self._t_s, 1e-6) if self._started else 1.0 / self.fps
        kp = np.asarray(human_kp_w, dtype=np.float64) * self.scale
        reason = self.checker.check(kp, t_s)
        if reason is not None:
            return RetargetStep(self.qpos, reason, self.feet.locked.copy())
        self._t_s = t_s
        self._set_targets(kp, dt_s)
        if not self._started:
            self._initialise(kp)
        n = self.config.iterations if self._started else self.config.first_frame_iterations
        self._started = True
        # The iterations share the frame period, so joint speeds stay under the motors' limits
        # over the frame, not per iteration.
        dt_iter = dt_s / n
        for _ in range(n):
            self.conf.integrate_inplace(self._solve(dt_iter), dt_iter)
        return RetargetStep(self.qpos, None, self.feet.locked.copy())

    def _solve(self, dt_s: float) -> np.ndarray:
        """One IK velocity; without self-collision avoidance if that makes the QP infeasible."""
        for with_collisions in (True, False):
            v = self.qp.solve(dt_s, with_last_limit=with_collisions)
            if v is not None:
                return v
            self.num_fallbacks += 1
        return np.zeros(self.model.nv)

    def _initialise(self, kp: np.ndarray) -> None:
        q = self.q_default.copy()
        q[:3] = kp[_K["pelvis"]]
        heading = flatten(triads(kp)["pelvis"] @ self.calib["pelvis"])
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, heading.reshape(-1))
        q[3:7] = quat
        self.conf.update(q)

    def _set_targets(self, kp: np.ndarray, dt_s: float) -> None:
        rots = link_frames(kp) @ self._calib_stack
        points = kp[self._pos_idx]
        ankles = kp[_ANKLES]
        toes = kp[_TOES]
        started = self.feet.update(toes, ankles, dt_s)
        pos_cost = self._pos_cost.copy()
        rot_cost = self._rot_cost.copy()
        for i in range(2):
            if started[i]:
                anchor = ankles[i].copy()
                if anchor[2] < self._flat_ankle_height_m + self.config.contact.floor_snap_max_m:
                    anchor[2] = self._flat_ankle_height_m
                heading = flatten(rots[self._foot_rows[i]])
                toe = anchor + heading @ self._flat_toe_offset[SIDES[i]]
                self._anchor[i] = (anchor, toe, heading)
            if self.feet.locked[i]:
                locked = self._anchor[i]
                assert locked is not None  # a foot locks only after its stance started
                points[self._ankle_rows[i]], points[self._toe_rows[i]], heading = locked
                rots[self._foot_rows[i]] = heading
                pos_cost[self._ankle_rows[i]] *= 2.0
                rot_cost[self._foot_rows[i]] = self.config.weights.foot_orientation_contact
        if not np.isfinite(kp[_HANDS]).all():  # no fingers: the hands' frames are not used
            rot_cost[self._hand_rows] = 0.0
            rots[self._hand_rows] = np.eye(3)
        self.points.targets_w = points
        self.points.set_costs(pos_cost)
        self.orientations.targets_w = rots
        self.orientations.set_costs(rot_cost)


def robot_keypoints(rm: RobotModel, qpos: np.ndarray) -> np.ndarray:
    """The robot's own keypoint points for poses (T, nq) of `build_retarget_model`'s model.

    Returns:
        (T, len(ALL_KEYPOINTS), 3): what a capture of the robot itself would give the
        retargeter (a robot "performer" of height `RetargetConfig.robot_height_m`).
    """
    data = mujoco.MjData(rm.model)
    ids = [rm.model.site(_site(k)).id for k in ALL_KEYPOINTS]
    out = np.empty((len(qpos), len(ids), 3))
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(rm.model, data)
        out[t] = data.site_xpos[ids]
    return out
