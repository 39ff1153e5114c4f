"""Kinematic queries on the scene (MuJoCo C, CPU) that the environment needs at setup time.

Reference body kinematics for the motion library and fallen-pose placement need MuJoCo, which
nothing above `bwm.sim` imports; they live here behind NumPy-only signatures.
"""

from __future__ import annotations

import mujoco
import numpy as np

from bwm.sim.scene import SceneModel


class SceneKinematics:
    """Forward kinematics, ground placement and settling on one CPU copy of the scene."""

    def __init__(self, scene: SceneModel) -> None:
        """Keep a private model and data of `scene` (boxes parked, floor only)."""
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        geoms = scene.robot_geom_ids
        types = self.model.geom_type[geoms]
        ok = (types == mujoco.mjtGeom.mjGEOM_SPHERE) | (types == mujoco.mjtGeom.mjGEOM_CAPSULE)
        if not ok.all():
            raise ValueError("ground placement supports sphere and capsule robot geoms only")
        self._geoms = geoms
        self._radius = self.model.geom_size[geoms, 0]
        # A capsule's half length (size[1]) along its local z; spheres have none.
        capsule = types == mujoco.mjtGeom.mjGEOM_CAPSULE
        self._half_len = np.where(capsule, self.model.geom_size[geoms, 1], 0.0)

    def body_states(self, qpos: np.ndarray, qvel: np.ndarray) -> dict[str, np.ndarray]:
        """Body poses and com velocities of T states, (T, nq), (T, nv).

        Returns:
            `xpos` (T, nbody, 3), `xquat` (T, nbody, 4), `xmat` (T, nbody, 9), `cvel`
            (T, nbody, 6) and `subtree_com` (T, nbody, 3), computed exactly as the backends
            refresh them.
        """
        m, d = self.model, self.data
        t = len(qpos)
        out = {
            "xpos": np.empty((t, m.nbody, 3)),
            "xquat": np.empty((t, m.nbody, 4)),
            "xmat": np.empty((t, m.nbody, 9)),
            "cvel": np.empty((t, m.nbody, 6)),
            "subtree_com": np.empty((t, m.nbody, 3)),
        }
        for i in range(t):
            d.qpos[:], d.qvel[:] = qpos[i], qvel[i]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_comVel(m, d)
            for k, v in out.items():
                v[i] = getattr(d, k)
        return out

    def lowest_point_z(self, qpos: np.ndarray, body_ids: np.ndarray | None = None) -> float:
        """Height of the lowest point of the robot collision geoms at `qpos` (nq,).

        Args:
            qpos: The state.
            body_ids: Only geoms of these bodies (default: all robot geoms).
        """
        d = self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)
        centre_z = d.geom_xpos[self._geoms, 2]
        axis_z = d.geom_xmat[self._geoms].reshape(-1, 3, 3)[:, 2, 2]
        low = centre_z - self._half_len * np.abs(axis_z) - self._radius
        if body_ids is not None:
            low = low[np.isin(self.model.geom_bodyid[self._geoms], body_ids)]
        return float(np.min(low))

    def place_on_ground(self, qpos: np.ndarray, clearance_m: float = 0.0) -> np.ndarray:
        """`qpos` shifted vertically so the lowest robot geom is `clearance_m` above z = 0."""
        out = np.array(qpos, dtype=np.float64, copy=True)
        out[2] += clearance_m - self.lowest_point_z(out)
        return out

    def settle(self, qpos: np.ndarray, duration_s: float) -> np.ndarray:
        """Simulate from rest with the joints held at their pose by PD; return the final qpos."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = qpos
        d.ctrl[self.scene.actuator_ids] = qpos[self.scene.joint_qpos_adr]
        mujoco.mj_step(m, d, max(1, round(duration_s / m.opt.timestep)))
        return d.qpos.copy()

    def max_penetration_m(self, qpos: np.ndarray) -> float:
        """Deepest contact penetration (0 if none) at `qpos`, robot-floor and robot-robot."""
        m, d = self.model, self.data
        d.qpos[:] = qpos
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        dist = np.array([d.contact[i].dist for i in range(d.ncon)])
        return float(max(0.0, -dist.min())) if len(dist) else 0.0
