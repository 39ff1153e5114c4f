"""The retargeter's quadratic program, assembled in place each IK iteration.

`mink.solve_ik` rebuilds the whole QP per call: it allocates and stacks every task's weighted
Jacobian, builds each limit's rows from scratch (the joint-range and joint-speed rows are
constant matrices, rebuilt every time), wraps the result in a qpsolvers problem and checks the
configuration against its limits. On a frame of 2 iterations that Python overhead is most of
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

from bwm.retarget.limits import FloorLimit, SelfCollisionLimit

_FIXED_ROWS = (mink.ConfigurationLimit, mink.VelocityLimit)


class RetargetQP:
    """`mink.solve_ik`'s QP for fixed tasks and limits, built into preallocated buffers.

    Tasks: any `mink.Task`, error and Jacobian asked each iteration, except a `PostureTask`
    (and so a `DampingTask`), whose Jacobian is constant: its part of the Hessian,
    (cost J)^T (cost J), is summed once with the regularisation, and its part of the linear
    term is its error times a matrix made once (nothing at all for gain 0, a damping task's).
    Such a task's cost is read once; the others' costs are read every iteration. Limits:
    first any `mink.ConfigurationLimit` (hinge and slide joints) and `mink.VelocityLimit`,
    then limits with `num_rows` (the most rows) and `fill` (writes them, returns how many: the
    floor and self-collision limits of `bwm.retarget.limits`), whose rows are stacked without
    gaps; the last of these can be left out of a solve.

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
        self._varying: list[tuple[mink.Task, int, int]] = []
        self._constant: list[tuple[mink.Task, np.ndarray]] = []
        self._H_const = np.eye(nv) * damping
        rows = 0
        for task in tasks:
            if isinstance(task, mink.PostureTask):
                jac = task.compute_jacobian(configuration)
                weighted = task.cost[:, None] * jac
                self._H_const += weighted.T @ weighted
                if task.gain > 0 or task.lm_damping > 0:
                    # -(e @ W) with e = -gain cost err: err @ (gain cost^2 J).
                    self._constant.append((task, task.gain * task.cost[:, None] * weighted))
            else:
                n = task.cost.shape[0]
                self._varying.append((task, rows, rows + n))
                rows += n
        self._W, self._e = np.zeros((rows, nv)), np.zeros(rows)
        self._H, self._c, self._err = np.empty((nv, nv)), np.empty(nv), np.empty(nv)
        fixed = [isinstance(x, _FIXED_ROWS) for x in limits]
        if fixed != sorted(fixed, reverse=True):
            raise ValueError("joint range and speed limits come before the others")
        ranges = [x for x in limits if isinstance(x, mink.ConfigurationLimit)]
        speeds = [x for x in limits if isinstance(x, mink.VelocityLimit)]
        if len(ranges) > 1 or len(speeds) > 1:
            raise ValueError("at most one joint range limit and one joint speed limit")
        for limit in ranges:
            if len(limit._ball_qposadr) or limit.projection_matrix is None:
                raise ValueError("ball joints or no limited joint: not supported")
        # Every bounded coordinate with its range (q_max - q is the tangent difference itself
        # for hinge and slide joints; +-inf where none) and its speed (inf where none).
        idx = sorted({int(i) for x in ranges + speeds for i in x.indices})
        self._bounded = np.array(idx, dtype=np.int64)
        n = len(idx)
        self._range_gain = ranges[0].gain if ranges else 1.0
        self._q_max, self._q_min = np.full(n, np.inf), np.full(n, -np.inf)
        self._adr = np.zeros(n, dtype=np.int64)
        self._v_max = np.full(n, np.inf)
        for limit in ranges:
            pos = np.searchsorted(self._bounded, limit.indices)
            adr = model.jnt_qposadr[model.dof_jntid[limit.indices]]
            self._adr[pos], self._q_max[pos], self._q_min[pos] = (
                adr,
                limit.upper[adr],
                limit.lower[adr],
            )
        for limit in speeds:
            self._v_max[np.searchsorted(self._bounded, limit.indices)] = limit.limit
        self._hi, self._lo = np.empty(n), np.empty(n)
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

    def _objective(self) -> tuple[np.ndarray, np.ndarray]:
        conf, W, e, H, c = self.conf, self._W, self._e, self._H, self._c
        mu_total = 0.0
        for task, a, b in self._varying:
            cost = task.cost
            np.multiply(cost[:, None], task.compute_jacobian(conf), out=W[a:b])
            # e holds -(mink's e) = gain cost err, so that c = e @ W.
            np.multiply(cost, task.compute_error(conf), out=e[a:b])
            if task.gain != 1.0:
                e[a:b] *= task.gain
            if task.lm_damping:
                mu_total += task.lm_damping * float(e[a:b] @ e[a:b])
        np.matmul(W.T, W, out=H)
        H += self._H_const
        np.matmul(e, W, out=c)
        for task, weight in self._constant:
            if type(task) is mink.PostureTask:
                # Its error without the copies (the free joint's entries meet zero weights).
                err = self._err
                mujoco.mj_differentiatePos(conf.model, err, 1.0, task.target_q, conf.data.qpos)
            else:
                err = task.compute_error(conf)
            c += err @ weight
            if task.lm_damping:
                scaled = task.gain * task.cost * err
                mu_total += task.lm_damping * float(scaled @ scaled)
        if mu_total:
            H.flat[:: self.nv + 1] += mu_total
        return H, c

    def _constraints(self, dt: float) -> tuple[int, int]:
        """Fill the bounds and the rows; returns the rows without and with the last limit."""
        nv, conf, gain, hi, lo = self.nv, self.conf, self._range_gain, self._hi, self._lo
        # mink's rows dq <= gain (q_max - q), -dq <= gain (q - q_min) and |dq| <= dt v_max,
        # as the tighter bound of each pair; the coordinates without a limit keep +-1e30.
        q = conf.data.qpos[self._adr]
        step = dt * self._v_max
        np.subtract(self._q_max, q, out=hi)
        hi *= gain
        np.minimum(hi, step, out=hi)
        self._upper[self._bounded] = hi
        np.subtract(q, self._q_min, out=lo)
        lo *= gain
        np.minimum(lo, step, out=lo)
        np.negative(lo, out=lo)
        self._lower[self._bounded] = lo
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
