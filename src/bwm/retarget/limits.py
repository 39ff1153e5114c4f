"""The retargeter's row limits: sole points above the floor, collision geoms apart.

Both write their rows straight into the QP's buffers (`fill`), with as few calls per IK
iteration as the arithmetic allows: on a frame of 2 iterations the per-call overhead of MuJoCo
and numpy on these small arrays is most of the cost, not the arithmetic.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np
from mink.limits.collision_avoidance_limit import CollisionAvoidanceLimit


class FloorLimit(mink.Limit):
    """Sites stay above z = margin: -J_z dq <= gain * (z - margin), one row per site.

    The sites' Jacobians come from their bodies' (one `mj_jacBody` per body, not one
    `mj_jacSite` per site): a point at r from its body's origin moves at v_o + w x r, so
    its vertical row is Jp_z + r_y Jr_x - r_x Jr_y, one small product for all sites.
    """

    def __init__(self, model: mujoco.MjModel, site_ids: np.ndarray, margin_m: float) -> None:
        self.model, self.margin_m, self.gain = model, margin_m, 0.9
        self.site_ids = np.asarray(site_ids, dtype=np.int64)
        site_body = model.site_bodyid[self.site_ids]
        self._bodies = [int(b) for b in np.unique(site_body)]
        self._site_body = site_body
        # Per body: translational then rotational Jacobian, (3 + 3, nv) each.
        self._jac = np.zeros((len(self._bodies), 6, model.nv))
        self._jac_rows = self._jac.reshape(-1, model.nv)
        n = len(self.site_ids)
        row = np.array([self._bodies.index(int(b)) for b in site_body])
        self._coef = np.zeros((n, self._jac_rows.shape[0]))
        self._coef[np.arange(n), 6 * row + 2] = -1.0  # -Jp_z
        self._c_rx = (np.arange(n), 6 * row + 3)  # -r_y Jr_x
        self._c_ry = (np.arange(n), 6 * row + 4)  # +r_x Jr_y

    @property
    def num_rows(self) -> int:
        """Rows of G (one per site)."""
        return len(self.site_ids)

    def fill(self, data: mujoco.MjData, G: np.ndarray, h: np.ndarray) -> int:
        """Write the rows into G (num_rows, nv) and h (num_rows,); returns num_rows."""
        model, jac = self.model, self._jac
        for i, body in enumerate(self._bodies):
            mujoco.mj_jacBody(model, data, jac[i, :3], jac[i, 3:], body)
        site_pos = data.site_xpos.take(self.site_ids, axis=0)
        r = site_pos - data.xpos.take(self._site_body, axis=0)
        self._coef[self._c_rx] = -r[:, 1]
        self._coef[self._c_ry] = r[:, 0]
        np.matmul(self._coef, self._jac_rows, out=G)
        np.multiply(self.gain, site_pos[:, 2] - self.margin_m, out=h)
        return len(self.site_ids)

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float):
        """Linearised floor rows for every sole site."""
        G, h = np.empty((self.num_rows, self.model.nv)), np.empty(self.num_rows)
        self.fill(configuration.data, G, h)
        return mink.Constraint(G=G, h=h)


class SelfCollisionLimit(CollisionAvoidanceLimit):
    """mink's collision avoidance with its bound in displacement units, pushing overlaps apart.

    mink divides the distance bound by dt although the QP variable is a displacement, which
    at 30-50 Hz lets geoms close 25-50 times their gap in one step, and it only stops an
    existing overlap from deepening. Here the bound is gain * (distance - margin) metres,
    negative for an overlap, so each iteration also removes part of any overlap (at most
    `MAX_PUSH_M`, which keeps the QP feasible next to the joint limits). Pairs whose bounding
    spheres are farther apart than the detection distance are skipped before MuJoCo's distance
    query (mink's broadphase), and only pairs within the detection distance get a row (mink
    keeps a row per pair, G = 0 and h = inf for the others: rows that cannot bind).
    """

    MAX_PUSH_M = 0.01

    def __init__(self, model: mujoco.MjModel, geom_pairs, **kwargs) -> None:
        super().__init__(model, geom_pairs, **kwargs)
        # Per pair: both geoms and their bodies.
        self._pairs = [
            (int(a), int(b), int(model.geom_bodyid[a]), int(model.geom_bodyid[b]))
            for a, b in self.geom_id_pairs
        ]
        # All of the retargeter's geoms have bounding spheres: one vectorised sphere test.
        self._spheres_only = not (self._pg_idx.size or self._keep_idx.size)
        bound = self._ss_rsum + self.collision_detection_distance
        self._bound_sq = bound * bound
        self._from, self._to = self._fromto[:3], self._fromto[3:]

    @property
    def num_rows(self) -> int:
        """Most rows of G (one per geom pair)."""
        return self.max_num_contacts

    def _survivors(self, data: mujoco.MjData) -> list[int]:
        if not self._spheres_only:
            return self._broadphase_survivors(data).tolist()
        xpos = data.geom_xpos
        diff = np.subtract(xpos.take(self._ss_g1, axis=0), xpos.take(self._ss_g2, axis=0))
        dist_sq = np.einsum("ij,ij->i", diff, diff)
        return self._ss_idx[dist_sq <= self._bound_sq].tolist()

    def fill(self, data: mujoco.MjData, G: np.ndarray, h: np.ndarray) -> int:
        """Rows of the pairs within the detection distance, in pair order; returns how many."""
        model, k, gain = self.model, 0, self.gain
        distmax, fromto, normal = self.collision_detection_distance, self._fromto, self._normal
        p_from, p_to, margin = self._from, self._to, self.minimum_distance_from_collisions
        far = distmax - 1e-12  # mj_geomDistance returns at most distmax
        jac1, jac2, pairs = self._jac1, self._jac2, self._pairs
        for idx in self._survivors(data):
            g1, g2, b1, b2 = pairs[idx]
            dist = mujoco.mj_geomDistance(model, data, g1, g2, distmax, fromto)
            if dist > far:  # distmax itself: farther than the detection distance
                continue
            # mink's compute_contact_normal_jacobian, inlined.
            np.subtract(p_to, p_from, out=normal)
            mujoco.mju_normalize3(normal)
            mujoco.mj_jac(model, data, jac2, None, p_to, b2)
            mujoco.mj_jac(model, data, jac1, None, p_from, b1)
            np.subtract(jac2, jac1, out=jac2)
            row = G[k]
            np.matmul(normal, jac2, out=row)
            if dist >= 0:
                np.negative(row, out=row)
            h[k] = gain * max(dist - margin, -self.MAX_PUSH_M)
            k += 1
        return k

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float):
        """One row per geom pair within the detection distance."""
        G, h = np.empty((self.num_rows, self.model.nv)), np.empty(self.num_rows)
        k = self.fill(configuration.data, G, h)
        return mink.Constraint(G=G[:k], h=h[:k])
