"""Stacked IK tasks: all keypoint positions in one mink task, all link orientations in another.

mink's `FrameTask` handles one frame per task with its own Python overhead (an SE3 per
target, a Jacobian call, a residual); with 21 targets that overhead dominates a frame. These
two tasks compute the same least-squares residuals for every target at once: per-point
weighted position errors with MuJoCo site Jacobians, and world-frame rotation errors (the
rotation vector of R R_target^T) with body rotational Jacobians. Per-target costs can change
every frame (a locked foot, a hand without fingers) without rebuilding anything.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np

_SKEW_PLUS = np.array([7, 2, 3])
_SKEW_MINUS = np.array([5, 6, 1])


def rotation_vector(rot: np.ndarray) -> np.ndarray:
    """Axis times angle of rotation matrices (N, 3, 3) -> (N, 3), angles in [0, pi].

    The skew part of R is 2 sin(angle) times the axis and its trace 1 + 2 cos(angle), so the
    angle is atan2(|skew|, trace - 1), accurate at every angle (arccos of the trace is not
    near 0 and pi), and the result is skew * angle / |skew|, which tends to skew / 2 as the
    angle goes to 0. Near pi the axis is ill-defined (|skew| -> 0).
    """
    r = rot.reshape(-1, 9)
    skew = np.subtract(r.take(_SKEW_PLUS, axis=1), r.take(_SKEW_MINUS, axis=1))
    two_sin = np.sqrt(np.einsum("ij,ij->i", skew, skew))
    two_cos = r[:, ::4].sum(axis=1)  # the trace
    two_cos -= 1.0
    factor = np.arctan2(two_sin, two_cos)
    factor /= np.maximum(two_sin, 1e-300)
    skew *= factor[:, None]
    return skew


class PointsTask(mink.Task):
    """Sites follow target points: residual cost_i * (x_i - target_i), metres."""

    def __init__(self, model: mujoco.MjModel, site_ids: np.ndarray, costs: np.ndarray) -> None:
        self.model, self.site_ids = model, np.asarray(site_ids, dtype=np.int64)
        self.targets_w = np.zeros((len(self.site_ids), 3))
        super().__init__(cost=np.repeat(np.asarray(costs, dtype=np.float64), 3), gain=1.0)
        self._jac = np.zeros((3 * len(self.site_ids), model.nv))
        self._blocks = [(self._jac[3 * i : 3 * i + 3], int(s)) for i, s in enumerate(site_ids)]

    def set_costs(self, costs: np.ndarray) -> None:
        """Per-site costs (N,)."""
        self.cost = np.repeat(np.asarray(costs, dtype=np.float64), 3)

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        """Stacked position errors (3N,)."""
        return (configuration.data.site_xpos.take(self.site_ids, axis=0) - self.targets_w).reshape(
            -1
        )

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        """Stacked translational site Jacobians (3N, nv)."""
        model, data = self.model, configuration.data
        for rows, sid in self._blocks:
            mujoco.mj_jacSite(model, data, rows, None, sid)
        return self._jac


class OrientationsTask(mink.Task):
    """Bodies follow target orientations: residual cost_i * rotvec(R_i R_target_i^T), radians."""

    def __init__(self, model: mujoco.MjModel, body_ids: np.ndarray, costs: np.ndarray) -> None:
        self.model, self.body_ids = model, np.asarray(body_ids, dtype=np.int64)
        self.targets_w = np.tile(np.eye(3), (len(self.body_ids), 1, 1))
        super().__init__(cost=np.repeat(np.asarray(costs, dtype=np.float64), 3), gain=1.0)
        self._jac = np.zeros((3 * len(self.body_ids), model.nv))
        self._blocks = [(self._jac[3 * i : 3 * i + 3], int(b)) for i, b in enumerate(body_ids)]

    def set_costs(self, costs: np.ndarray) -> None:
        """Per-body costs (N,)."""
        self.cost = np.repeat(np.asarray(costs, dtype=np.float64), 3)

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        """Stacked world-frame rotation errors (3N,)."""
        rot = configuration.data.xmat.take(self.body_ids, axis=0).reshape(-1, 3, 3)
        return rotation_vector(np.matmul(rot, self.targets_w.transpose(0, 2, 1))).reshape(-1)

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        """Stacked rotational body Jacobians in the world frame (3N, nv)."""
        model, data = self.model, configuration.data
        for rows, bid in self._blocks:
            mujoco.mj_jacBody(model, data, None, rows, bid)
        return self._jac
