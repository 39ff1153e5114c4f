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

Nothing here makes the host wait for the device. State is read through torch views of the Warp
arrays made once at construction; a write by mask (`bwm.sim.protocol`) is a `torch.where` over
every world; torch's and Warp's CUDA streams are ordered by events recorded on the device
(`Stream.wait_stream`), never by a host synchronisation. A push only writes `qvel` (the next
step's forward pass uses it); a reset writes the state and launches one captured forward over
every world. mjlab does the same forward whenever any environment resets, which at thousands of
environments is every step.
"""

from __future__ import annotations

import copy
import gc

import mujoco_warp as mjwarp
import torch
import warp as wp
from mjlab.sim.sim import MujocoCfg, Simulation, SimulationCfg

from bwm.sim.protocol import MODEL_FIELDS, SceneInfo, StateViews, is_mask, scene_info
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
        # Zero-copy torch views, made once (the arrays are only ever written in place).
        self._data = {k: torch.as_tensor(getattr(self._d, k)) for k in _STATE}
        self._model = {k: torch.as_tensor(getattr(self._m, k)) for k in _EXPANDED}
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

    def _torch_stream(self) -> wp.Stream:
        return wp.stream_from_torch(torch.cuda.current_stream(self.device))

    def _sync_in(self) -> None:
        """Warp's stream waits (on the device) for the torch work that produced its inputs."""
        if self.device.type == "cuda":
            self._wp_device.stream.wait_stream(self._torch_stream())

    def _sync_out(self) -> None:
        """Torch's stream waits (on the device) for Warp's work before reading the state."""
        if self.device.type == "cuda":
            self._torch_stream().wait_stream(self._wp_device.stream)

    def _write(self, target: torch.Tensor, env_ids: torch.Tensor, values, cols=None) -> None:
        """`target[envs, cols] = values` for ids, or masked rows for a mask (no host sync)."""
        if not isinstance(values, torch.Tensor):  # a fill value: no host-to-device copy
            values = torch.full((), values, dtype=target.dtype, device=self.device)
        values = values.to(self.device, target.dtype)
        if not is_mask(env_ids):
            ids = env_ids.to(self.device)
            if cols is None:
                target[ids] = values
            else:
                target[ids[:, None], cols[None]] = values
            return
        mask = env_ids.to(self.device)
        current = target if cols is None else target[:, cols]
        mask = mask.reshape(-1, *([1] * (current.dim() - 1)))
        new = torch.where(mask, values.expand_as(current), current)
        if cols is None:
            target.copy_(new)
        else:
            target[:, cols] = new

    def step(self, pd_targets: torch.Tensor) -> None:
        """Hold PD targets (num_envs, J) for `decimation` physics steps, then refresh."""
        self._data["ctrl"][:, self._act] = pd_targets.to(self.device, torch.float32)
        self._sync_in()
        with wp.ScopedDevice(self._wp_device):
            if self._graph is not None:
                wp.capture_launch(self._graph)
            else:
                self._physics()
        self._sync_out()

    def set_state(self, env_ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        """Teleport envs (ids or mask) to qpos, qvel, clear their warmstarts, forward all."""
        d = self._data
        self._write(d["qpos"], env_ids, qpos)
        self._write(d["qvel"], env_ids, qvel)
        self._write(d["qacc_warmstart"], env_ids, 0.0)
        self._sync_in()
        # A forward over every world is one graph launch; it only refreshes derived
        # quantities of the worlds that did not move.
        self._sim.forward()
        self._sync_out()

    def may_write(self, mask: torch.Tensor) -> bool:
        """Always True: reading the mask would make the host wait for the device."""
        return True

    def set_velocity(self, env_ids: torch.Tensor, qvel: torch.Tensor) -> None:
        """Write qvel of envs (ids or mask), clear their warmstarts; the next step uses it."""
        self._write(self._data["qvel"], env_ids, qvel)
        self._write(self._data["qacc_warmstart"], env_ids, 0.0)

    def set_boxes(
        self,
        env_ids: torch.Tensor,
        centers: torch.Tensor,
        quats: torch.Tensor,
        half_extents: torch.Tensor,
    ) -> None:
        """Pose and size the K slots of envs (ids or mask): (B, K, 3), (B, K, 4), (B, K, 3).

        With ids the mocap poses are refreshed at once (a full-world kinematics); with a mask
        the `set_state` of the reset that follows does it.
        """
        d, m, g = self._data, self._model, self._box_geoms
        h = half_extents.to(self.device, torch.float32)
        self._write(d["mocap_pos"], env_ids, centers, self._box_mocap)
        self._write(d["mocap_quat"], env_ids, quats, self._box_mocap)
        self._write(m["geom_size"], env_ids, h, g)
        self._write(m["geom_rbound"], env_ids, torch.linalg.norm(h, dim=-1), g)
        aabb = torch.stack([torch.zeros_like(h), h], dim=-2)  # (B, K, 2, 3): centre, half size
        self._write(m["geom_aabb"], env_ids, aabb, g)
        if is_mask(env_ids):
            return
        self._sync_in()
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
        """Persistent world-frame force and torque (B, nb, 3) at the bodies' CoMs (ids or mask)."""
        wrench = torch.cat([force_w, torque_w], dim=-1)
        self._write(self._data["xfrc_applied"], env_ids, wrench, body_ids.to(self.device))

    def set_model_field(
        self, env_ids: torch.Tensor, field: str, ids: torch.Tensor, values: torch.Tensor
    ) -> None:
        """Write `field` rows `ids` of envs (B,) with values (B, len(ids), ...)."""
        if field not in MODEL_FIELDS:
            raise ValueError(f"{field!r} is not one of {MODEL_FIELDS}")
        self._write(self._model[field], env_ids, values, ids.to(self.device))

    def recompute_constants(self) -> None:
        """`set_const` on every world (poses the data at qpos0: call before `set_state`)."""
        self._sync_in()
        with wp.ScopedDevice(self._wp_device):
            mjwarp.set_const(self._sim.wp_model, self._sim.wp_data)
        self._sync_out()

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Every world's integration state, exposed arrays and per-world model fields.

        A step after `load_state_dict` equals the original's bit for bit on Warp's CPU device
        (tested); on CUDA that is as exact as Warp's kernels are run to run (not checked here).
        """
        data = {f"data/{k}": v.clone() for k, v in self._data.items()}
        model = {f"model/{k}": v.clone() for k, v in self._model.items()}
        return data | model

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore `state_dict` in place (the captured graph keeps reading the same arrays)."""
        qpos = state["data/qpos"]
        if qpos.shape != self._data["qpos"].shape:
            raise ValueError(
                f"saved simulator state holds {qpos.shape[0]} worlds, this simulator "
                f"{self.num_envs}: resume with the same number of environments and scene"
            )
        for key, value in state.items():
            kind, name = key.split("/", 1)
            target = self._data if kind == "data" else self._model
            target[name].copy_(value.to(self.device))

    def _get(self, name: str) -> torch.Tensor:
        # A copy, so callers may keep it across steps (the device arrays are updated in place);
        # a device-side copy of a cached view.
        return self._data[name].clone()

    def close(self) -> None:
        """Drop the graph (device memory goes with the object)."""
        self._graph = None
