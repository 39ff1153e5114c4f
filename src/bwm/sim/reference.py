"""A clip's quantities in a scene's terms: generalized velocities and box slots.

Both the training environment and the live plant set the simulator from a clip with these.
"""

from __future__ import annotations

import numpy as np

from bwm.motion.motion import Motion
from bwm.motion.quat import angular_velocity_w, rotation
from bwm.sim.scene import PARK_HALF_EXTENT_M, PARK_Z_M, SceneModel
from bwm.terrain.box import Terrain


def reference_qvel(m: Motion, scene: SceneModel) -> np.ndarray:
    """Generalized velocities of a clip: root linear (world), root angular (body), joints."""
    dt = 1.0 / m.fps
    grad = (lambda x: np.gradient(x, dt, axis=0)) if m.num_frames > 1 else np.zeros_like
    ang_w = angular_velocity_w(m.root_quat_w, m.fps)
    ang_b = rotation(m.root_quat_w).inv().apply(ang_w)
    qvel = np.zeros((m.num_frames, scene.model.nv))
    qvel[:, 0:3] = grad(m.root_pos_w)
    qvel[:, 3:6] = ang_b
    qvel[:, scene.joint_dof_adr] = grad(m.joint_pos)
    return qvel


def box_slot_arrays(terrain: Terrain | None, k: int, name: str = "") -> tuple[np.ndarray, ...]:
    """A terrain's boxes padded to K slots with parked boxes: (K, 3), (K, 4), (K, 3).

    Raises:
        ValueError: When the terrain has more boxes than slots.
    """
    centers = np.zeros((k, 3))
    centers[:, 2] = PARK_Z_M
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (k, 1))
    half = np.full((k, 3), PARK_HALF_EXTENT_M)
    if terrain is not None and terrain.boxes:
        c, q, h = terrain.arrays()
        if len(c) > k:
            raise ValueError(f"clip {name!r} has {len(c)} boxes, more than the {k} slots")
        centers[: len(c)], quats[: len(c)], half[: len(c)] = c, q, h
    return centers, quats, half
