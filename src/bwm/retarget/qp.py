"""The retargeter's limits and its quadratic program, assembled in place each IK iteration.

`mink.solve_ik` rebuilds the whole QP per call: it allocates and stacks every task's weighted
Jacobian, builds each limit's rows from scratch (the joint-range and joint-speed rows are
constant matrices, rebuilt every time), wraps the result in a qpsolvers problem and checks the
configuration against its limits. On a frame of 3 iterations that Python overhead is most of
the time. `RetargetQP` computes the same objective and constraints (same arithmetic, same row
order) into buffers allocated once and hands them to DAQP directly (or to any other qpsolvers
solver), so its solution is the one `mink.solve_ik` returns.
"""

from __future__ import annotations

from collections.abc import Sequence
from ctypes import c_int

import daqp  # ty: ignore[import-not-found]  (a compiled module without stubs)
import mink
import mujoco
import numpy as np
import qpsolvers
from mink.limits.collision_avoidance_limit import CollisionAvoidanceLimit

_FIXED_ROWS = (mink.ConfigurationLimit, mink.VelocityLimit)


class FloorLimit(mink.Limit):
    """Sites stay above z = margin: -J_z dq <= gain * (z - margin), one row per site."""

    def __init__(self, model: mujoco.MjModel, site_ids: np.ndarray, margin_m: float) -> None:
        self.model, self.site_ids, self.margin_m, self.gain = model, site_ids, margin_m, 0.9
        self._ids = [int(s) for s in site_ids]
        self._jac = np.zeros((len(self._ids), 3, model.nv))

    @property
    def num_rows(self) -> int:
        """Rows of G (one per site)."""
        return len(self._ids)

    def fill(self, data: mujoco.MjData, G: np.ndarray, h: np.ndarray) -> int:
        """Write the rows into G (num_rows, nv) and h (num_rows,); returns num_rows."""
        jac = self._jac
        for r, sid in enumerate(self._ids):
            mujoco.mj_jacSite(self.model, data, jac[r], None, sid)
        np.negative(jac[:, 2], out=G)
        np.multiply(self.gain, data.site_xpos[self.site_ids, 2] - self.margin_m, out=h)
        return len(self._ids)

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
        self._pairs = [(int(a), int(b)) for a, b in self.geom_id_pairs]
        self._bodies = [
            (int(model.geom_bodyid[a]), int(model.geom_bodyid[b])) for a, b in self._pairs
        ]
        # All of the retargeter's geoms have bounding spheres: one vectorised sphere test.
        self._spheres_only = not (self._pg_idx.size or self._keep_idx.size)
        bound = self._ss_rsum + self.collision_detection_distance
        self._bound_sq = bound * bound

    @property
    def num_rows(self) -> int:
        """Most rows of G (one per geom pair)."""
        return self.max_num_contacts

    def _survivors(self, data: mujoco.MjData) -> list[int]:
        if not self._spheres_only:
            return self._broadphase_survivors(data).tolist()
        xpos = data.geom_xpos
        diff = xpos[self._ss_g1] - xpos[self._ss_g2]
        dist_sq = np.einsum("ij,ij->i", diff, diff)
        return self._ss_idx[dist_sq <= self._bound_sq].tolist()

    def fill(self, data: mujoco.MjData, G: np.ndarray, h: np.ndarray) -> int:
        """Rows of the pairs within the detection distance, in pair order; returns how many."""
        model, k = self.model, 0
        distmax, fromto, normal = self.collision_detection_distance, self._fromto, self._normal
        jac1, jac2 = self._jac1, self._jac2
        for idx in self._survivors(data):
            g1, g2 = self._pairs[idx]
            dist = mujoco.mj_geomDistance(model, data, g1, g2, distmax, fromto)
            if abs(dist - distmax) < 1e-12:
                continue
            # mink's compute_contact_normal_jacobian, inlined.
            normal[:] = fromto[3:] - fromto[:3]
            mujoco.mju_normalize3(normal)
            b1, b2 = self._bodies[idx]
            mujoco.mj_jac(model, data, jac2, None, fromto[3:], b2)
            mujoco.mj_jac(model, data, jac1, None, fromto[:3], b1)
            jac2 -= jac1
            row = normal @ jac2
            gap = max(dist - self.minimum_distance_from_collisions, -self.MAX_PUSH_M)
            h[k] = self.gain * gap
            G[k] = (-1.0 if dist >= 0 else 1.0) * row
            k += 1
        return k

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float):
        """One row per geom pair within the detection distance."""
        G, h = np.empty((self.num_rows, self.model.nv)), np.empty(self.num_rows)
        k = self.fill(configuration.data, G, h)
        return mink.Constraint(G=G[:k], h=h[:k])


class RetargetQP:
    """`mink.solve_ik`'s QP for fixed tasks and limits, built into preallocated buffers.

    Tasks: any `mink.Task` (error and Jacobian asked each iteration; a `PostureTask`'s
    Jacobian is constant and taken once). Limits: first any `mink.ConfigurationLimit` (hinge
    and slide joints) and `mink.VelocityLimit`, then limits with `num_rows` (the most rows)
    and `fill` (writes them, returns how many: the floor and self-collision limits above),
    whose rows are stacked without gaps; the last of these can be left out of a solve.

    The joint range and speed limits bound single coordinates of the displacement, so they
    go to the solver as one pair of bounds per coordinate (the tighter of the two limits),
    not as mink's four rows of G: the same feasible set and optimum, and DAQP handles
    bounds far faster than general rows.
    """

    def __init__(
        self,
        configuration: mink.Configuration,
        tasks: Sequence[mink.Task],
        limits: Sequence[mink.Limit],
        *,
        damping: float,
        solver: str,
    ) -> None:
        self.conf, self.tasks, self.damping, self.solver = configuration, tasks, damping, solver
        model = configuration.model
        self.nv = nv = model.nv
        sizes = [t.cost.shape[0] for t in tasks]
        self._task_rows = np.cumsum([0, *sizes])
        self._W = np.zeros((self._task_rows[-1], nv))
        self._e = np.zeros(self._task_rows[-1])
        self._const_jac = [
            t.compute_jacobian(configuration) if isinstance(t, mink.PostureTask) else None
            for t in tasks
        ]
        fixed = [isinstance(x, _FIXED_ROWS) for x in limits]
        if fixed != sorted(fixed, reverse=True):
            raise ValueError("joint range and speed limits come before the others")
        for limit in limits:
            if isinstance(limit, mink.ConfigurationLimit) and (
                len(limit._ball_qposadr) or limit.projection_matrix is None
            ):
                raise ValueError("ball joints or no limited joint: not supported")
        self._bounds = [x for x in limits if isinstance(x, _FIXED_ROWS)]
        self._rows: list[FloorLimit | SelfCollisionLimit] = []
        for x in limits:
            if isinstance(x, FloorLimit | SelfCollisionLimit):
                self._rows.append(x)
            elif not isinstance(x, _FIXED_ROWS):
                raise ValueError(f"{type(x).__name__}: a limit the QP cannot write rows for")
        m = sum(x.num_rows for x in self._rows)
        self._G = np.zeros((m, nv))
        # Bounds of the nv coordinates first, then the rows (DAQP's layout); 1e30 is no bound.
        self._upper, self._lower = np.full(nv + m, 1e30), np.full(nv + m, -1e30)
        self._sense = np.zeros(nv + m, dtype=c_int)
        self._dq = np.empty(nv)

    def _objective(self) -> tuple[np.ndarray, np.ndarray]:
        conf, W, e, rows = self.conf, self._W, self._e, self._task_rows
        mu_total = 0.0
        for i, task in enumerate(self.tasks):
            a, b = rows[i], rows[i + 1]
            jac = self._const_jac[i]
            if jac is None:
                jac = task.compute_jacobian(conf)
            np.multiply(task.cost[:, None], jac, out=W[a:b])
            np.multiply(task.cost, -task.gain * task.compute_error(conf), out=e[a:b])
            if task.lm_damping:
                mu_total += task.lm_damping * float(e[a:b] @ e[a:b])
        H = W.T @ W
        c = -(e @ W)
        H.flat[:: self.nv + 1] += self.damping + mu_total
        return H, c

    def _constraints(self, dt: float) -> tuple[int, int]:
        """Fill the bounds and the rows; returns the rows without and with the last limit."""
        conf, nv, dq = self.conf, self.nv, self._dq
        upper, lower = self._upper[:nv], self._lower[:nv]
        upper.fill(1e30)
        lower.fill(-1e30)
        for limit in self._bounds:
            idx = limit.indices
            if isinstance(limit, mink.ConfigurationLimit):
                # mink's rows: dq <= gain (q_max - q), -dq <= gain (q - q_min).
                q = conf.q
                mujoco.mj_differentiatePos(conf.model, dq, 1.0, q, limit.upper)
                hi = limit.gain * dq[idx]
                mujoco.mj_differentiatePos(conf.model, dq, 1.0, limit.lower, q)
                lo = -(limit.gain * dq[idx])
            else:  # mink's rows: dq <= dt v_max, -dq <= dt v_max.
                hi = dt * limit.limit
                lo = -hi
            upper[idx] = np.minimum(upper[idx], hi)
            lower[idx] = np.maximum(lower[idx], lo)
        a = without_last = 0
        for limit in self._rows:
            without_last, n = a, limit.num_rows
            a += limit.fill(conf.data, self._G[a : a + n], self._upper[nv + a : nv + a + n])
        return without_last, a

    def solve(self, dt: float, *, with_last_limit: bool = True) -> np.ndarray | None:
        """The IK velocity for one iteration of length dt, or None if the QP is infeasible.

        Args:
            dt: Iteration time step, seconds (the velocity limit's rows scale with it).
            with_last_limit: False leaves the last row limit out (same objective).
        """
        H, c = self._objective()
        without_last, m = self._constraints(dt)
        m = m if with_last_limit else without_last
        G, k = self._G[:m], self.nv + m
        upper, lower = self._upper[:k], self._lower[:k]
        if self.solver == "daqp":
            x, _, exitflag, _ = daqp.solve(H, c, G, upper, lower, self._sense[:k])
            if exitflag <= 0:
                return None
        else:
            nv, inf = self.nv, np.inf
            lb = np.where(lower[:nv] <= -1e30, -inf, lower[:nv])
            ub = np.where(upper[:nv] >= 1e30, inf, upper[:nv])
            x = qpsolvers.solve_qp(H, c, G, upper[nv:], lb=lb, ub=ub, solver=self.solver)
            if x is None:
                return None
        return x / dt
