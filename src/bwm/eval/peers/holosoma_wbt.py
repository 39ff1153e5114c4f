"""holosoma's released G1 whole-body tracker (`ppo_g1_29dof_dancing.onnx`, PPO, Apache-2.0).

The network maps one 154-d observation to 29 raw joint actions at 50 Hz; its observation
normalizer is inside the graph. What it expects, measured against the released file and its
inference code (`docs/peers.md` has the table):

- the six terms are concatenated in alphabetical order of their names: actions (previous raw
  action, 29), base_ang_vel (pelvis gyro in the pelvis frame, 3), dof_pos (q - default, 29),
  dof_vel (29), motion_command (reference joint positions then velocities, 58),
  motion_ref_ori_b (6);
- the motion command and the reference orientation are one step old: frame k-1 at call k, frame
  0 at the first call;
- orientations are the torso link's, with the heading at the start removed on both sides:
  q_r = yaw(-psi_r0) q_torso(robot), q_m = yaw(-psi_m0) q_torso(ref), where psi_r0 is the
  robot's torso yaw at its first call and psi_m0 the reference's at frame 0 (ZYX yaw);
  motion_ref_ori_b is the first two columns, row-major, of mat(conj(q_r) q_m);
- PD target q* = default + s * clip(a, -100, 100) with s = 0.25 effort / kp per joint;
- the ONNX boundary stores quaternions x, y, z, w (its embedded clip's `ref_quat_xyzw`).

The network also carries its training clip (a 131.5 s dance), returned for the `time_step`
input; `embedded_motion` turns it into a bwm `Motion`.
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import torch
from torch import Tensor

from bwm.eval.peers.base import (
    from_bwm_action,
    joint_permutation,
    to_bwm_action,
)
from bwm.eval.peers.files import WBT_PPO, peer_path
from bwm.eval.peers.runtime import BatchedOnnx
from bwm.motion.motion import Motion
from bwm.motion.quat import from_xyzw, rotation
from bwm.robots import Robot
from bwm.robots.model import RobotModel
from bwm.state import Observation, TrackState
from bwm.tmath import mat_apply_inv

WBT_TERM_DIMS = {
    "motion_command": 58,
    "motion_ref_ori_b": 6,
    "base_ang_vel": 3,
    "dof_pos": 29,
    "dof_vel": 29,
    "actions": 29,
}
"""The actor's terms, in the order its configuration lists them (not the order they are fed)."""
WBT_OBS_DIM = 154
EFFORT_FRACTION = 0.25
"""s = 0.25 effort / kp: a full-scale action spends a quarter of the effort limit."""


def mat_yaw(m: Tensor) -> Tensor:
    """ZYX yaw of rotation matrices (..., 3, 3) -> (...): atan2(R10, R00)."""
    return torch.atan2(m[..., 1, 0], m[..., 0, 0])


def yaw_mat(yaw: Tensor) -> Tensor:
    """Rotation matrices (..., 3, 3) about z by `yaw` (...)."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    o, z = torch.ones_like(yaw), torch.zeros_like(yaw)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(*yaw.shape, 3, 3)


def motion_ref_ori_b(
    robot_mat_w: Tensor, ref_mat_w: Tensor, robot_yaw0: Tensor, ref_yaw0: Tensor
) -> Tensor:
    """The reference orientation in the robot's frame, each with its start heading removed.

    holosoma writes it with quaternions: q_r = yaw(-psi_r0) q_robot, q_m = yaw(-psi_m0) q_ref,
    R = mat(conj(q_r) q_m). As matrices that is R_robot^T Rz(psi_r0 - psi_m0) R_ref, which
    costs two small matmuls.

    Args:
        robot_mat_w: Robot torso orientation (B, 3, 3).
        ref_mat_w: Reference torso orientation (B, 3, 3).
        robot_yaw0: psi_r0, the robot's torso yaw at the start (B,).
        ref_yaw0: psi_m0, the reference's torso yaw at frame 0 (B,).

    Returns:
        R[:, :2] row-major (R00, R01, R10, R11, R20, R21), (B, 6).
    """
    m = robot_mat_w.transpose(-1, -2) @ yaw_mat(robot_yaw0 - ref_yaw0) @ ref_mat_w
    return m[..., :2].reshape(*m.shape[:-2], 6)


def concat_alphabetical(terms: dict[str, Tensor], dims: dict[str, int]) -> Tensor:
    """Terms (B, d_i) concatenated in alphabetical order of their names, as holosoma does.

    Raises:
        ValueError: When the names or widths are not those of `dims`.
    """
    if set(terms) != set(dims):
        raise ValueError(f"terms {sorted(terms)} are not {sorted(dims)}")
    for name, t in terms.items():
        if t.shape[-1] != dims[name]:
            raise ValueError(f"{name} has width {t.shape[-1]}, not {dims[name]}")
    return torch.cat([terms[name] for name in sorted(terms)], dim=-1)


def torso_index(robot: Robot) -> int:
    """Index of the torso link among the tracked bodies."""
    return robot.tracked_bodies.index(robot.torso_body)


class HolosomaWbt:
    """holosoma's whole-body tracker fed bwm's reference, for B environments.

    Each environment's episode starts the peer's clock: at its first call the robot's and the
    reference's start headings are taken, and the first command is the reference's current
    frame. After that the peer is fed the frame of its previous call (its one-step-old
    command). The previous action it sees is the one the environment applied (`prev_action`,
    converted to the peer's units), so as a DAgger teacher it labels the states the student
    visits with what it would do after the student's action.
    """

    def __init__(
        self,
        robot: Robot,
        num_envs: int,
        path: Path | None = None,
        name: str = "holosoma-wbt",
        dynamic_batch: bool = True,
        action_scale: float | None = None,
    ) -> None:
        """Open the network (default: the cached `ppo_g1_29dof_dancing.onnx`).

        `action_scale` overrides the per-joint 0.25 effort / kp with one scale for every joint
        (the FastSAC tracker was trained with 1.0, which its file does not record).

        Raises:
            BwmInputError: When the network is not in the cache (`bwm data peers`).
        """
        self.name, self.num_envs, self.robot = name, num_envs, robot
        self.net = BatchedOnnx(path or peer_path(WBT_PPO), dynamic_batch=dynamic_batch)
        meta = self.net.metadata
        self.ours_from_theirs = torch.as_tensor(
            joint_permutation(meta["dof_names"], robot.joint_names)
        )
        self.theirs_from_ours = torch.argsort(self.ours_from_theirs)
        kp = torch.as_tensor(meta["kp"], dtype=torch.float32)[self.ours_from_theirs]
        effort = torch.tensor(robot.effort_limit_nm, dtype=torch.float32)
        self.peer_scale = (
            EFFORT_FRACTION * effort / kp
            if action_scale is None
            else torch.full_like(kp, action_scale)
        )
        self.bwm_scale = torch.tensor(robot.action_scale, dtype=torch.float32)
        self.default = torch.tensor(robot.default_joint_pos_rad, dtype=torch.float32)
        self.torso, self.root = torso_index(robot), robot.tracked_bodies.index(robot.root_body)
        j = robot.num_joints
        self._pending = torch.ones(num_envs, dtype=torch.bool)
        self._robot_yaw0 = torch.zeros(num_envs)
        self._ref_yaw0 = torch.zeros(num_envs)
        self._command = torch.zeros(num_envs, 2 * j)
        self._ref_mat = torch.eye(3).repeat(num_envs, 1, 1)
        self._step = torch.zeros(num_envs)

    def reset(self, mask: Tensor) -> None:
        """Restart the clock of the environments in `mask` (B,) at their next call."""
        self._pending |= mask.cpu()

    def _start(self, start: Tensor, robot: TrackState, ref: TrackState) -> None:
        robot_m, ref_m = robot.body_mat_w[:, self.torso].cpu(), ref.body_mat_w[:, self.torso].cpu()
        self._robot_yaw0 = torch.where(start, mat_yaw(robot_m), self._robot_yaw0)
        self._ref_yaw0 = torch.where(start, mat_yaw(ref_m), self._ref_yaw0)
        now = torch.cat([ref.joint_pos, ref.joint_vel], -1).cpu()
        self._command = torch.where(start[:, None], now, self._command)
        self._ref_mat = torch.where(start[:, None, None], ref_m, self._ref_mat)
        self._step = torch.where(start, 0.0, self._step)

    def observation(self, obs: Observation, robot: TrackState, ref: TrackState) -> Tensor:
        """The peer's 154-d input (B, 154).

        It advances the peer's memory (start headings, the one-step-old command): `act` calls it
        once per step (call it instead, not as well).
        """
        start = (self._pending | obs.episode_start.cpu()).clone()
        self._start(start, robot, ref)
        self._pending[:] = False
        prev = from_bwm_action(obs.prev_action.cpu(), self.peer_scale, self.bwm_scale)
        theirs = self.theirs_from_ours
        j = self.robot.num_joints
        terms = {
            "actions": torch.where(start[:, None], 0.0, prev)[:, theirs],
            "base_ang_vel": mat_apply_inv(
                robot.body_mat_w[:, self.root], robot.body_ang_vel_w[:, self.root]
            ),
            "dof_pos": (robot.joint_pos - self.default)[:, theirs],
            "dof_vel": robot.joint_vel[:, theirs],
            "motion_command": torch.cat(
                [self._command[:, :j][:, theirs], self._command[:, j:][:, theirs]], -1
            ),
            "motion_ref_ori_b": motion_ref_ori_b(
                robot.body_mat_w[:, self.torso].cpu(),
                self._ref_mat,
                self._robot_yaw0,
                self._ref_yaw0,
            ),
        }
        # The command of the next call is this call's reference frame.
        self._command = torch.cat([ref.joint_pos, ref.joint_vel], -1).cpu()
        self._ref_mat = ref.body_mat_w[:, self.torso].cpu()
        return concat_alphabetical({k: v.float().cpu() for k, v in terms.items()}, WBT_TERM_DIMS)

    @torch.no_grad()
    def act(self, obs: Observation, robot: TrackState, ref: TrackState) -> Tensor:
        """The action (B, 29) in bwm's action space."""
        x = self.observation(obs, robot, ref).numpy()
        feed = {"obs": x, "time_step": self._step[:, None].numpy()}
        (raw,) = self.net.run(["actions"], feed)
        self._step += 1.0
        a = torch.from_numpy(raw)[:, self.ours_from_theirs]
        return to_bwm_action(a, self.peer_scale, self.bwm_scale).to(obs.prev_action.device)


def embedded_clip(path: Path | None = None) -> dict[str, np.ndarray]:
    """The arrays of the clip inside the tracker: what its `time_step` outputs gather from.

    Returns:
        `joint_pos`, `joint_vel` (T, 29) in the network's joint order, `ref_pos_xyz` (T, 3) and
        `ref_quat_xyzw` (T, 4) of the torso link, and `dof_names`.
    """
    import onnx
    from onnx import numpy_helper

    proto = onnx.load(str(path or peer_path(WBT_PPO)))
    nodes = proto.graph.node
    consts = {n.output[0]: n for n in nodes if n.op_type == "Constant"}
    out: dict[str, np.ndarray] = {}
    for n in nodes:
        if n.op_type == "Gather" and n.output[0] in (
            "joint_pos",
            "joint_vel",
            "ref_pos_xyz",
            "ref_quat_xyzw",
        ):
            out[n.output[0]] = numpy_helper.to_array(consts[n.input[0]].attribute[0].t)
    meta = {p.key: p.value for p in proto.metadata_props}
    out["dof_names"] = np.array(json.loads(meta["dof_names"]))
    return out


def embedded_motion(robot: Robot, path: Path | None = None, name: str = "holosoma_dance") -> Motion:
    """The clip carried inside the tracker (its training dance) as a bwm `Motion` at 50 Hz.

    The network stores joint angles and the torso pose per frame; the pelvis pose follows from
    the torso pose and the waist joints by forward kinematics on bwm's G1.
    """
    clip = embedded_clip(path)
    perm = joint_permutation(list(clip["dof_names"]), robot.joint_names)
    joint_pos = clip["joint_pos"][:, perm].astype(np.float64)
    rel_pos, rel_quat = _torso_in_pelvis(robot, joint_pos)
    torso = rotation(from_xyzw(clip["ref_quat_xyzw"].astype(np.float64)))
    pelvis = torso * rotation(rel_quat).inv()
    root_pos = clip["ref_pos_xyz"].astype(np.float64) - pelvis.apply(rel_pos)
    return Motion(
        name=name,
        fps=50.0,
        root_pos_w=root_pos,
        root_quat_w=from_xyzw(pelvis.as_quat()),
        joint_pos=joint_pos,
        joint_names=robot.joint_names,
        source=f"{WBT_PPO.name} (embedded clip)",
    )


def _torso_in_pelvis(robot: Robot, joint_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Torso position (T, 3) and orientation wxyz (T, 4) in the pelvis frame."""
    rm = RobotModel.build(robot)
    data = mujoco.MjData(rm.model)
    torso = int(rm.body_ids((robot.torso_body,))[0])
    qpos = rm.qpos(
        np.zeros((len(joint_pos), 3)), np.tile([1.0, 0, 0, 0], (len(joint_pos), 1)), joint_pos
    )
    pos, quat = np.empty((len(joint_pos), 3)), np.empty((len(joint_pos), 4))
    for i, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(rm.model, data)
        pos[i], quat[i] = data.xpos[torso], data.xquat[torso]
    return pos, quat
