"""MuJoCo Warp backend: batched worlds through mjlab's `Simulation` layer.

mjlab's `Simulation` puts the model and data on the device, tiles model fields per world
(`expand_model_fields`) and exposes every array as a zero-copy torch view. On top of it this
backend captures one CUDA graph for a whole control step (`decimation` physics steps, then the
kinematics refresh) when the device is CUDA, and runs the same kernels eagerly on Warp's CPU
device. Box slots are one mocap body per slot (geoms welded to the world would keep their
compile-time pose in MuJoCo Warp),
pose in `mocap_pos`/`mocap_quat`, size plus its bounding radius and AABB as per-world model
fields (stale bounds make the broadphase drop contacts). All per-world fields are expanded once
at construction, before the graph is captured; later writes are in place, so the graph stays
valid.
"""

from __future__ import annotations

import copy
import gc

import mujoco_warp as mjwarp
import torch
import warp as wp
from mjlab.sim.sim import MujocoCfg, Simulation, SimulationCfg

from bwm.sim.protocol import MODEL_FIELDS, SceneInfo, StateViews, scene_info
from bwm.sim.scene import SceneModel

_EXPANDED = ("geom_size", "geom_rbound", "geom_aabb", *MODEL_FIELDS)

# What MuJoCo C's mjSTATE_INTEGRATION holds, plus the arrays `StateViews` exposes.
_STATE = (
    "time", "qpos", "qvel", "act", "history", "qacc_warmstart", "ctrl", "qfrc_applied",
    "xfrc_applied", "eq_active", "mocap_pos", "mocap_quat", "userdata",
    "xpos", "xquat", "xmat", "cvel", "subtree_com", "sensordata",
)  # fmt: skip


class WarpSim(StateViews):
    """`Sim` on MuJoCo Warp; tensors live on `device` ("cpu" or "cuda:N")."""

    def __init__(self, scene: SceneModel, num_envs: int, *, device: str = "cuda:0") -> None:
        """Build the batched model and data and capture the step graph on CUDA.

        Args:
            scene: The compiled scene.
            num_envs: Number of worlds.
            device: Torch/Warp device.
        """
        self.scene = scene
        self.info: SceneInfo = scene_info(scene)
        self.num_envs = num_envs
        self.device = torch.device(device)
        c = scene.cfg
        cfg = SimulationCfg(
            nconmax=c.nconmax,
            njmax=c.njmax,
            mujoco=MujocoCfg(
                timestep=c.timestep_s,
                iterations=c.solver_iterations,
                ls_iterations=c.ls_iterations,
                tolerance=float(scene.model.opt.tolerance),
                ls_tolerance=float(scene.model.opt.ls_tolerance),
            ),
        )
        # Simulation applies its options to the model it is given: hand it a copy.
        self._sim = Simulation(num_envs, cfg, model=copy.copy(scene.model), device=device)
        self._sim.expand_model_fields(_EXPANDED)
        self._m, self._d = self._sim.model, self._sim.data
        self._wp_device = wp.get_device(device)
        self._box_geoms = torch.as_tensor(scene.box_geom_ids, device=self.device)
        self._box_mocap = torch.as_tensor(scene.box_mocap_ids, device=self.device)
        self._act = torch.as_tensor(scene.actuator_ids, device=self.device)
        self._graph = None
        self._capture()

    def _physics(self) -> None:
        m, d = self._sim.wp_model, self._sim.wp_data
        for _ in range(self.info.decimation):
            mjwarp.step(m, d)
        mjwarp.kinematics(m, d)
        mjwarp.com_pos(m, d)
        mjwarp.com_vel(m, d)

    def _capture(self) -> None:
        if not self._sim.use_cuda_graph:
            return
        # As mjlab does: no garbage collection during capture, or finalizers of stale Warp
        # objects get recorded into the graph.
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            with wp.ScopedDevice(self._wp_device), wp.ScopedCapture() as capture:
                self._physics()
        finally:
            if gc_was_enabled:
                gc.enable()
        self._graph = capture.graph

    def _sync_in(self) -> None:
        """Torch work that produced inputs must finish before Warp's stream reads them."""
        if self.device.type == "cuda":
            torch.cuda.current_stream(self.device).synchronize()

    def _sync_out(self) -> None:
        """Warp's stream must finish before torch (on its own stream) reads the state."""
        if self.device.type == "cuda":
            wp.synchronize_device(self._wp_device)

    def step(self, pd_targets: torch.Tensor) -> None:
        """Hold PD targets (num_envs, J) for `decimation` physics steps, then refresh."""
        self._sync_in()
        self._d.ctrl[:, self._act] = pd_targets.to(self.device, torch.float32)
        with wp.ScopedDevice(self._wp_device):
            if self._graph is not None:
                wp.capture_launch(self._graph)
            else:
                self._physics()
        self._sync_out()

    def set_state(self, env_ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        """Teleport envs (B,) to qpos (B, nq), qvel (B, nv), clear warmstarts, forward all."""
        self._sync_in()
        ids = env_ids.to(self.device)
        self._d.qpos[ids] = qpos.to(self.device, torch.float32)
        self._d.qvel[ids] = qvel.to(self.device, torch.float32)
        self._d.qacc_warmstart[ids] = 0.0
        # A forward over every world is one graph launch; it only refreshes derived
        # quantities of the worlds that did not move.
        self._sim.forward()
        self._sync_out()

    def set_boxes(
        self,
        env_ids: torch.Tensor,
        centers: torch.Tensor,
        quats: torch.Tensor,
        half_extents: torch.Tensor,
    ) -> None:
        """Pose and size the K slots of envs (B,): (B, K, 3), (B, K, 4), (B, K, 3)."""
        self._sync_in()
        e = env_ids.to(self.device)[:, None]
        h = half_extents.to(self.device, torch.float32)
        self._d.mocap_pos[e, self._box_mocap[None]] = centers.to(self.device, torch.float32)
        self._d.mocap_quat[e, self._box_mocap[None]] = quats.to(self.device, torch.float32)
        g = self._box_geoms[None]
        self._m.geom_size[e, g] = h
        self._m.geom_rbound[e, g] = torch.linalg.norm(h, dim=-1)
        self._m.geom_aabb[e, g, 0] = 0.0
        self._m.geom_aabb[e, g, 1] = h
        with wp.ScopedDevice(self._wp_device):
            mjwarp.kinematics(self._sim.wp_model, self._sim.wp_data)
        self._sync_out()

    def set_external_wrench(
        self,
        env_ids: torch.Tensor,
        body_ids: torch.Tensor,
        force_w: torch.Tensor,
        torque_w: torch.Tensor,
    ) -> None:
        """Persistent world-frame force and torque (B, nb, 3) at the bodies' CoMs."""
        self._sync_in()
        e = env_ids.to(self.device)[:, None]
        b = body_ids.to(self.device)[None]
        wrench = torch.cat([force_w, torque_w], dim=-1).to(self.device, torch.float32)
        self._d.xfrc_applied[e, b] = wrench

    def set_model_field(
        self, env_ids: torch.Tensor, field: str, ids: torch.Tensor, values: torch.Tensor
    ) -> None:
        """Write `field` rows `ids` of envs (B,) with values (B, len(ids), ...)."""
        if field not in MODEL_FIELDS:
            raise ValueError(f"{field!r} is not one of {MODEL_FIELDS}")
        self._sync_in()
        e = env_ids.to(self.device)[:, None]
        getattr(self._m, field)[e, ids.to(self.device)[None]] = values.to(
            self.device, torch.float32
        )

    def recompute_constants(self) -> None:
        """`set_const` on every world (poses the data at qpos0: call before `set_state`)."""
        with wp.ScopedDevice(self._wp_device):
            mjwarp.set_const(self._sim.wp_model, self._sim.wp_data)
        self._sync_out()

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Every world's integration state, exposed arrays and per-world model fields.

        A step after `load_state_dict` equals the original's bit for bit on Warp's CPU device
        (tested); on CUDA that is as exact as Warp's kernels are run to run (not checked here).
        """
        self._sync_out()
        data = {f"data/{k}": torch.as_tensor(getattr(self._d, k)).clone() for k in _STATE}
        model = {f"model/{k}": torch.as_tensor(getattr(self._m, k)).clone() for k in _EXPANDED}
        return data | model

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore `state_dict` in place (the captured graph keeps reading the same arrays)."""
        qpos = state["data/qpos"]
        if qpos.shape != torch.as_tensor(self._d.qpos).shape:
            raise ValueError(
                f"saved simulator state holds {qpos.shape[0]} worlds, this simulator "
                f"{self.num_envs}: resume with the same number of environments and scene"
            )
        self._sync_in()
        for key, value in state.items():
            kind, name = key.split("/", 1)
            target = self._d if kind == "data" else self._m
            getattr(target, name)[:] = value.to(self.device)
        self._sync_out()

    def _get(self, name: str) -> torch.Tensor:
        # A copy, so callers may keep it across steps (the device arrays are updated in place).
        return torch.as_tensor(getattr(self._d, name)).clone()

    def close(self) -> None:
        """Drop the graph (device memory goes with the object)."""
        self._graph = None
