"""MuJoCo C backend: one MjModel and MjData per environment, stepped over a thread pool.

`mj_step` releases the GIL, so `num_threads` Python threads each stepping a contiguous chunk
of environments run in parallel (measured 1.67x on 2 cores at 64 envs). This was chosen
over `mujoco.rollout`'s persistent pool (2.1x on bare stepping) because rollout returns only
the physics state: body poses and velocities would need a second, GIL-bound `mj_kinematics`
pass per environment, and its warmstart is not carried between calls, so it would not be
bit-identical to the plain `mj_step` loop that evaluation replays. Each environment owns its
model copy, which is what per-environment friction, mass and box sizes need.

With the torque actuation of `SceneCfg` the PD law runs here, explicitly, before every
physics step (tau = clip(kp (q* - q) - kd qdot, +-effort)), so the control loop closes at the
physics rate as on the robot's motor drivers. With an action latency of k physics steps
(`SceneCfg.action_latency_s`) the first k substeps of a control step still apply the previous
target; the first step after `set_state` (a teleport, an episode start) has no previous target
and applies its own at once.

After the substeps each worker runs `mj_kinematics`, `mj_comPos` and `mj_comVel` so body poses
and velocities describe the state the policy sees (cheap next to a step: no collision, no
constraint solve), and copies the state into preallocated arrays exposed as torch tensors.
"""

from __future__ import annotations

import copy
import itertools
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
import torch

from bwm.sim.protocol import MODEL_FIELDS, SceneInfo, StateViews, is_mask, scene_info
from bwm.sim.scene import SceneModel


def box_bounds(half_extents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounding radius (...,) and local AABB half sizes (..., 3) of boxes (..., 3)."""
    return np.linalg.norm(half_extents, axis=-1), half_extents


def _rows(env_ids: torch.Tensor) -> list[tuple[int, int]]:
    """(value row, env) pairs of a write by ids or by mask.

    The host reads the mask: MuJoCo C runs here, there is no device to wait for.
    """
    if is_mask(env_ids):
        envs = np.flatnonzero(env_ids.detach().cpu().numpy()).tolist()
        return list(zip(envs, envs, strict=True))
    return list(enumerate(env_ids.detach().cpu().numpy().tolist()))


def _np(x: torch.Tensor) -> np.ndarray:
    return x.detach().to("cpu", torch.float64).numpy()


def _box_fields(geoms: np.ndarray, bvh: np.ndarray) -> tuple[tuple[str, np.ndarray], ...]:
    """The model rows `set_boxes` writes."""
    return (
        ("geom_size", geoms),
        ("geom_rbound", geoms),
        ("geom_aabb", geoms),
        ("bvh_aabb", bvh),
    )


class MujocoSim(StateViews):
    """`Sim` on MuJoCo C; tensors live on the CPU (moved to `device` if another is asked)."""

    def __init__(
        self, scene: SceneModel, num_envs: int, *, num_threads: int = 2, device: str = "cpu"
    ) -> None:
        """Copy the scene model per environment and start the thread pool.

        Args:
            scene: The compiled scene.
            num_envs: Number of worlds.
            num_threads: Worker threads (one chunk of environments each).
            device: Torch device of the returned tensors.
        """
        self.scene = scene
        self.info: SceneInfo = scene_info(scene)
        self.num_envs = num_envs
        self.device = torch.device(device)
        self.models = [copy.copy(scene.model) for _ in range(num_envs)]
        self.datas = [mujoco.MjData(m) for m in self.models]
        m = scene.model
        self._buf = {
            "qpos": np.zeros((num_envs, m.nq)),
            "qvel": np.zeros((num_envs, m.nv)),
            "xpos": np.zeros((num_envs, m.nbody, 3)),
            "xquat": np.zeros((num_envs, m.nbody, 4)),
            "xmat": np.zeros((num_envs, m.nbody, 9)),
            "cvel": np.zeros((num_envs, m.nbody, 6)),
            "subtree_com": np.zeros((num_envs, m.nbody, 3)),
            "sensordata": np.zeros((num_envs, m.nsensordata)),
        }
        self._tensors = {k: torch.from_numpy(v) for k, v in self._buf.items()}
        self._ctrl = np.zeros((num_envs, m.nu))
        self._held = np.zeros((num_envs, m.nu))
        self._fresh = np.ones(num_envs, dtype=bool)
        self._delay = scene.cfg.latency_steps
        self._act = scene.actuator_ids
        self._torque = scene.cfg.actuation == "torque"
        r = scene.robot
        self._kp, self._kd = r.stiffness_nm_per_rad, r.damping_nms_per_rad
        self._effort = r.effort_limit_nm
        self._jq, self._jd = scene.joint_qpos_adr, scene.joint_dof_adr
        self._box_geoms = scene.box_geom_ids
        self._box_mocap = scene.box_mocap_ids
        # MuJoCo C's midphase reads each body's bounding-volume tree, built at compile time
        # from geom sizes: a resized slot needs its (single-node) tree updated too.
        self._box_bvh = scene.model.body_bvhadr[scene.model.geom_bodyid[self._box_geoms]]
        num_threads = max(1, min(num_threads, num_envs))
        bounds = np.linspace(0, num_envs, num_threads + 1).astype(int)
        self._chunks = [range(a, b) for a, b in itertools.pairwise(bounds)]
        self._pool = ThreadPoolExecutor(num_threads) if num_threads > 1 else None
        for i in range(num_envs):
            mujoco.mj_forward(self.models[i], self.datas[i])
            self._copy_out(i)

    def _copy_out(self, i: int) -> None:
        d, b = self.datas[i], self._buf
        b["qpos"][i] = d.qpos
        b["qvel"][i] = d.qvel
        b["xpos"][i] = d.xpos
        b["xquat"][i] = d.xquat
        b["xmat"][i] = d.xmat
        b["cvel"][i] = d.cvel
        b["subtree_com"][i] = d.subtree_com
        b["sensordata"][i] = d.sensordata

    def _pd_steps(self, m: mujoco.MjModel, d: mujoco.MjData, target: np.ndarray, n: int) -> None:
        """`n` physics steps, each with the PD torque of the state it starts from."""
        for _ in range(n):
            tau = self._kp * (target - d.qpos[self._jq]) - self._kd * d.qvel[self._jd]
            d.ctrl[self._act] = np.clip(tau, -self._effort, self._effort)
            mujoco.mj_step(m, d)

    def _hold_steps(self, m: mujoco.MjModel, d: mujoco.MjData, target: np.ndarray, n: int) -> None:
        """`n` physics steps towards PD target `target` (J,) with the scene's actuation."""
        if self._torque:
            self._pd_steps(m, d, target, n)
        else:
            d.ctrl[self._act] = target
            mujoco.mj_step(m, d, n)

    def _run_chunk(self, envs: range, nstep: int) -> None:
        k = self._delay
        for i in envs:
            m, d = self.models[i], self.datas[i]
            if k:
                self._hold_steps(m, d, self._held[i], k)
            self._hold_steps(m, d, self._ctrl[i], nstep - k)
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_comVel(m, d)
            self._copy_out(i)

    def step(self, pd_targets: torch.Tensor) -> None:
        """Hold PD targets (num_envs, J) for `decimation` physics steps, then refresh.

        With torque actuation `ctrl` holds torques, so the targets are kept apart.
        """
        if self._delay:
            self._held[:] = self._ctrl
            self._ctrl[:] = pd_targets.detach().to("cpu", torch.float64).numpy()
            self._held[self._fresh] = self._ctrl[self._fresh]
            self._fresh[:] = False
        else:
            self._ctrl[:] = pd_targets.detach().to("cpu", torch.float64).numpy()
        nstep = self.info.decimation
        if self._pool is None:
            self._run_chunk(range(self.num_envs), nstep)
            return
        for f in [self._pool.submit(self._run_chunk, c, nstep) for c in self._chunks]:
            f.result()

    def set_state(self, env_ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        """Teleport envs (ids or mask) to qpos, qvel; clear warmstarts; forward."""
        rows = _rows(env_ids)
        if not rows:  # a mask with nothing to write (most training steps)
            return
        qpos_np, qvel_np = _np(qpos), _np(qvel)
        for row, i in rows:
            m, d = self.models[i], self.datas[i]
            d.qpos[:] = qpos_np[row]
            d.qvel[:] = qvel_np[row]
            d.qacc_warmstart[:] = 0.0
            d.act[:] = 0.0
            d.time = 0.0
            mujoco.mj_forward(m, d)
            self._copy_out(i)
            self._fresh[i] = True

    def may_write(self, mask: torch.Tensor) -> bool:
        """Whether `mask` selects any env, read on the host (as every masked write does here)."""
        return bool(mask.detach().cpu().numpy().any())

    def set_velocity(self, env_ids: torch.Tensor, qvel: torch.Tensor) -> None:
        """Write qvel of envs (ids or mask) and clear their warmstarts; the next step uses it."""
        rows = _rows(env_ids)
        if not rows:
            return
        qvel_np = _np(qvel)
        for row, i in rows:
            self.datas[i].qvel[:] = qvel_np[row]
            self.datas[i].qacc_warmstart[:] = 0.0

    def set_boxes(
        self,
        env_ids: torch.Tensor,
        centers: torch.Tensor,
        quats: torch.Tensor,
        half_extents: torch.Tensor,
    ) -> None:
        """Pose and size the K slots of envs (ids or mask): (B, K, 3), (B, K, 4), (B, K, 3)."""
        rows = _rows(env_ids)
        if not rows:
            return
        c, q, h = _np(centers), _np(quats), _np(half_extents)
        rbound, aabb_half = box_bounds(h)
        g = self._box_geoms
        for row, i in rows:
            m, d = self.models[i], self.datas[i]
            d.mocap_pos[self._box_mocap] = c[row]
            d.mocap_quat[self._box_mocap] = q[row]
            m.geom_size[g] = h[row]
            m.geom_rbound[g] = rbound[row]
            m.geom_aabb[g, :3] = 0.0
            m.geom_aabb[g, 3:] = aabb_half[row]
            m.bvh_aabb[self._box_bvh, :3] = 0.0
            m.bvh_aabb[self._box_bvh, 3:] = aabb_half[row]
            mujoco.mj_kinematics(m, d)

    def set_external_wrench(
        self,
        env_ids: torch.Tensor,
        body_ids: torch.Tensor,
        force_w: torch.Tensor,
        torque_w: torch.Tensor,
    ) -> None:
        """Persistent world-frame force and torque (B, nb, 3) at the bodies' CoMs (ids or mask)."""
        rows = _rows(env_ids)
        if not rows:
            return
        wrench = _np(torch.cat([force_w, torque_w], dim=-1))
        b = body_ids.cpu().numpy()
        for row, i in rows:
            self.datas[i].xfrc_applied[b] = wrench[row]

    def set_model_field(
        self, env_ids: torch.Tensor, field: str, ids: torch.Tensor, values: torch.Tensor
    ) -> None:
        """Write `field` rows `ids` of envs (B,) with values (B, len(ids), ...)."""
        if field not in MODEL_FIELDS:
            raise ValueError(f"{field!r} is not one of {MODEL_FIELDS}")
        v = values.detach().to("cpu", torch.float64).numpy()
        idx = ids.cpu().numpy()
        for row, i in enumerate(env_ids.tolist()):
            getattr(self.models[i], field)[idx] = v[row]

    def recompute_constants(self) -> None:
        """`mj_setConst` per model (it poses the data at qpos0: call before `set_state`)."""
        for m, d in zip(self.models, self.datas, strict=True):
            mujoco.mj_setConst(m, d)

    def state_dict(self) -> dict[str, np.ndarray]:
        """Everything a later `step` depends on that the scene and its seed do not fix.

        Per environment: MuJoCo's integration state (time, qpos, qvel, act, ctrl, applied
        forces, mocap poses, warmstart), the box slots' sizes (resized per episode), and the
        exposed arrays as the last step left them (they are not recomputed on load: the sensors
        were read inside that step), the last PD target and, for the action latency, whether a
        teleport came after it.
        """
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        m0 = self.models[0]
        states = np.zeros((self.num_envs, mujoco.mj_stateSize(m0, spec)))
        for i, (m, d) in enumerate(zip(self.models, self.datas, strict=True)):
            mujoco.mj_getState(m, d, states[i], spec)
        g, bvh = self._box_geoms, self._box_bvh
        return {
            "integration_state": states,
            "ctrl": self._ctrl.copy(),
            "fresh": self._fresh.copy(),
            **{f"buf/{k}": v.copy() for k, v in self._buf.items()},
            **{
                f"model/{name}": np.stack([getattr(m, name)[rows] for m in self.models])
                for name, rows in _box_fields(g, bvh)
            },
        }

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Restore `state_dict` into a simulator built from the same scene and env count."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        states = state["integration_state"]
        if states.shape != (self.num_envs, mujoco.mj_stateSize(self.models[0], spec)):
            raise ValueError(
                f"saved simulator state has shape {states.shape}, this simulator needs "
                f"({self.num_envs}, {mujoco.mj_stateSize(self.models[0], spec)}): resume with "
                "the same number of environments and the same scene"
            )
        for name, rows in _box_fields(self._box_geoms, self._box_bvh):
            for m, v in zip(self.models, state[f"model/{name}"], strict=True):
                getattr(m, name)[rows] = v
        for i, (m, d) in enumerate(zip(self.models, self.datas, strict=True)):
            mujoco.mj_setState(m, d, states[i], spec)
        self._ctrl[:] = state["ctrl"]
        self._fresh[:] = state.get("fresh", True)  # older states lack it: the next target at once
        for k, v in self._buf.items():
            v[:] = state[f"buf/{k}"]

    def _get(self, name: str) -> torch.Tensor:
        # Copies, so a caller may keep a tensor across steps (the buffers are overwritten).
        return self._tensors[name].to(self.device, torch.float32, copy=True)

    def close(self) -> None:
        """Stop the worker threads."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
