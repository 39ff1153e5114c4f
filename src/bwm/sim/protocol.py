"""The narrow simulator interface the environment is written against.

Everything above `bwm.sim` talks to a `Sim` and to a `SceneInfo` (plain NumPy metadata), never
to MuJoCo. Both backends (`mujoco`, `warp`) compile the same scene (`bwm.sim.scene`) and
expose the same state as torch tensors on the simulator's device, batch dimension first.

State semantics (both backends): after `step` and `set_state`, positions, orientations and
velocities (`qpos`, `qvel`, `xpos`, `xquat`, `xmat`, `cvel`, `subtree_com`) describe the
current state;
`sensordata` comes from the last physics evaluation (after `step`: the start of the last
substep, one physics step old; after `set_state`: the new state).
Quaternions are w, x, y, z. `cvel` is MuJoCo's com-based velocity (angular, then linear), in
world orientation, about `subtree_com` of the body's tree root.

Writes select environments one of two ways: `env_ids`, (B,) long, with values (B, ...), or an
(num_envs,) bool mask with values for every environment, of which only the masked rows are
written. The mask form is what a training step uses: it does the same device work whatever the
mask holds, so a GPU step never waits for the host to learn which environments changed.
`may_write(mask)` lets a caller skip a masked write, and the work of preparing its values,
when the backend knows at no cost that the mask selects nothing: MuJoCo C reads every mask on
the host anyway (its physics runs there), MuJoCo Warp never looks and always answers True.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import torch

MODEL_FIELDS = ("geom_friction", "geom_solref", "body_mass", "body_inertia", "body_ipos")
"""Model fields that `set_model_field` may change per environment (startup randomization)."""


@dataclass(frozen=True)
class SceneInfo:
    """What the environment needs to know about the compiled scene, without MuJoCo."""

    body_names: tuple[str, ...]
    """All bodies including the world (index = MuJoCo body id)."""
    nq: int
    """Generalized coordinates (7 root + joints)."""
    nv: int
    """Degrees of freedom (6 root + joints)."""
    num_box_slots: int
    """K terrain box slots per environment."""
    joint_qpos_adr: np.ndarray
    """Qpos address per joint in control order, shape (J,)."""
    joint_dof_adr: np.ndarray
    """Qvel address per joint in control order, shape (J,)."""
    joint_range_rad: np.ndarray
    """Joint limits in control order, shape (J, 2)."""
    root_body_id: int
    """Body id of the floating base (its free joint is qpos[0:7], qvel[0:6])."""
    root_imu_quat_b: np.ndarray
    """Orientation of the pelvis IMU site in the root body frame, shape (4,)."""
    robot_geom_ids: np.ndarray
    """Colliding robot geoms, shape (G,)."""
    robot_geom_body_ids: np.ndarray
    """Body of each colliding robot geom, shape (G,)."""
    default_geom_friction: np.ndarray
    """Compiled geom friction (sliding, torsional, rolling) of the robot geoms, shape (G, 3)."""
    default_geom_solref: np.ndarray
    """Compiled geom solref of the robot geoms, shape (G, 2)."""
    default_body_mass: np.ndarray
    """Compiled mass of every body, shape (nbody,)."""
    default_body_inertia: np.ndarray
    """Compiled principal inertia of every body, shape (nbody, 3)."""
    default_body_ipos: np.ndarray
    """Compiled centre of mass of every body in its frame, shape (nbody, 3)."""
    sensor_slices: dict[str, slice]
    """Where the sensors the environment reads live in `sensordata`."""
    timestep_s: float
    """Physics step."""
    decimation: int
    """Physics steps per `step` call."""

    def body_ids(self, names: tuple[str, ...]) -> np.ndarray:
        """Body ids of `names`, shape (len(names),)."""
        missing = [n for n in names if n not in self.body_names]
        if missing:
            raise KeyError(f"not in the scene: {missing}")
        return np.array([self.body_names.index(n) for n in names], dtype=np.int64)


@runtime_checkable
class Sim(Protocol):
    """A batch of `num_envs` independent worlds of one scene."""

    num_envs: int
    device: torch.device
    info: SceneInfo

    def step(self, pd_targets: torch.Tensor) -> None:
        """Hold PD joint targets (num_envs, J) for `decimation` physics steps, then refresh."""

    def set_state(self, env_ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        """Teleport envs `env_ids` (B,) to qpos (B, nq), qvel (B, nv); clears warmstarts.

        Also takes a mask (see the module docstring). Derived quantities and sensors are
        refreshed before it returns.
        """

    def may_write(self, mask: torch.Tensor) -> bool:
        """Whether a write by `mask` (num_envs,) bool may select an environment.

        False only when the backend knows without waiting for a device that no row is set.
        """

    def set_velocity(self, env_ids: torch.Tensor, qvel: torch.Tensor) -> None:
        """Write qvel (B, nv) of envs `env_ids` (ids or mask), effective at the next `step`.

        Warmstarts of the written envs are cleared; derived quantities are not refreshed (the
        next step's forward pass computes them), so call it just before `step`.
        """

    def set_boxes(
        self,
        env_ids: torch.Tensor,
        centers: torch.Tensor,
        quats: torch.Tensor,
        half_extents: torch.Tensor,
    ) -> None:
        """Pose and size all K slots of envs `env_ids`: (B, K, 3), (B, K, 4) wxyz, (B, K, 3).

        Ids or a mask. With ids the box poses are refreshed at once; with a mask (a reset) at the
        `set_state` that follows it.
        """

    def set_external_wrench(
        self,
        env_ids: torch.Tensor,
        body_ids: torch.Tensor,
        force_w: torch.Tensor,
        torque_w: torch.Tensor,
    ) -> None:
        """Persistent world-frame force (B, nb, 3) and torque (B, nb, 3) at bodies' CoMs.

        Ids or a mask.
        """

    def set_model_field(
        self, env_ids: torch.Tensor, field: str, ids: torch.Tensor, values: torch.Tensor
    ) -> None:
        """Write `field` (one of MODEL_FIELDS) rows `ids` of envs `env_ids`: (B, len(ids), ...).

        Call `recompute_constants` afterwards and before the next `set_state`.
        """

    def recompute_constants(self) -> None:
        """Recompute derived model constants after mass or inertia changes."""

    @property
    def qpos(self) -> torch.Tensor:
        """(num_envs, nq)."""

    @property
    def qvel(self) -> torch.Tensor:
        """(num_envs, nv)."""

    @property
    def xpos(self) -> torch.Tensor:
        """Body frame origins in the world, (num_envs, nbody, 3)."""

    @property
    def xquat(self) -> torch.Tensor:
        """Body orientations in the world, (num_envs, nbody, 4) wxyz."""

    @property
    def xmat(self) -> torch.Tensor:
        """Body rotation matrices in the world (columns: local axes), (num_envs, nbody, 3, 3)."""

    @property
    def cvel(self) -> torch.Tensor:
        """Com-based body velocities (angular, linear), (num_envs, nbody, 6)."""

    @property
    def subtree_com(self) -> torch.Tensor:
        """Subtree centres of mass, (num_envs, nbody, 3)."""

    @property
    def sensordata(self) -> torch.Tensor:
        """All sensors, (num_envs, nsensordata)."""

    def close(self) -> None:
        """Release threads and device memory."""


def is_mask(env_ids: torch.Tensor) -> bool:
    """Whether a write selects environments by a bool mask (else by ids); reads the dtype only."""
    return env_ids.dtype == torch.bool


def scene_info(scene) -> SceneInfo:
    """`SceneInfo` of a compiled `SceneModel` (called by the backends)."""
    m = scene.model
    geoms = scene.robot_geom_ids
    site = int(
        np.flatnonzero([m.site(i).name == scene.robot.root_imu_site for i in range(m.nsite)])[0]
    )
    return SceneInfo(
        body_names=tuple(m.body(i).name for i in range(m.nbody)),
        nq=int(m.nq),
        nv=int(m.nv),
        num_box_slots=scene.cfg.num_box_slots,
        joint_qpos_adr=scene.joint_qpos_adr,
        joint_dof_adr=scene.joint_dof_adr,
        joint_range_rad=scene.joint_range_rad,
        root_body_id=scene.root_body_id,
        root_imu_quat_b=m.site_quat[site].copy(),
        robot_geom_ids=geoms,
        robot_geom_body_ids=m.geom_bodyid[geoms].copy(),
        default_geom_friction=m.geom_friction[geoms].copy(),
        default_geom_solref=m.geom_solref[geoms].copy(),
        default_body_mass=m.body_mass.copy(),
        default_body_inertia=m.body_inertia.copy(),
        default_body_ipos=m.body_ipos.copy(),
        sensor_slices=scene.sensor_slices,
        timestep_s=scene.cfg.timestep_s,
        decimation=scene.cfg.decimation,
    )


class StateViews(abc.ABC):
    """The state getters both backends share.

    A backend supplies `num_envs` and `_get(name)`: MjData field `name` of every env as a
    torch tensor with leading shape (num_envs,).
    """

    num_envs: int

    @abc.abstractmethod
    def _get(self, name: str) -> torch.Tensor:
        """Field `name` of all envs; each backend reads its own data layout."""

    @property
    def qpos(self) -> torch.Tensor:
        """(num_envs, nq)."""
        return self._get("qpos")

    @property
    def qvel(self) -> torch.Tensor:
        """(num_envs, nv)."""
        return self._get("qvel")

    @property
    def xpos(self) -> torch.Tensor:
        """(num_envs, nbody, 3)."""
        return self._get("xpos")

    @property
    def xquat(self) -> torch.Tensor:
        """(num_envs, nbody, 4) wxyz."""
        return self._get("xquat")

    @property
    def xmat(self) -> torch.Tensor:
        """(num_envs, nbody, 3, 3)."""
        return self._get("xmat").reshape(self.num_envs, -1, 3, 3)

    @property
    def cvel(self) -> torch.Tensor:
        """(num_envs, nbody, 6) rotation then translation, at the subtree COM."""
        return self._get("cvel")

    @property
    def subtree_com(self) -> torch.Tensor:
        """(num_envs, nbody, 3)."""
        return self._get("subtree_com")

    @property
    def sensordata(self) -> torch.Tensor:
        """(num_envs, nsensordata)."""
        return self._get("sensordata")
