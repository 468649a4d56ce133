"""Problem 1's QP with exact cones solved by the compiled stage-structured interior point.

:class:`ConeInteriorPoint` solves the QP of an SQP iteration of a
:class:`~sqp_tube.nominal.NominalProblem` with ``norm_mode="soc"`` (the cold start's problem,
:class:`sqp_tube.cold_start.ColdStartSolver`) without its back-end: it reads the problem's
linearisation (the RK4 sensitivities, the thrust map and its Jacobian, the point they were
taken at) and calls :func:`sqp_tube.kernels.cone_qp.cone_qp_solve`, whose Newton systems are
Riccati recursions on the horizon's stages. The solution and its multipliers come back in
the problem's own layout (``P z + q + Aᵀ y − Gᵀ y_cone = 0``, as a back-end's), so the SQP
loop of :meth:`~sqp_tube.ocp.problem.ShootingProblem.solve_from`, its line search and the
warm start carry on unchanged. Where it does not end at the QP's optimum (a breakdown, its
iterations or time used up) it returns None and the back-end (Clarabel) solves.

It sits where the problem's :attr:`~sqp_tube.ocp.problem.ShootingProblem.lq` solver does:
the active-set Riccati solve (:class:`~sqp_tube.ocp.active_lq.ActiveSetLQ`), which solves
the QPs without an active cone, is tried first, the interior point after it.

Measured on the cold starts of paper-w1 / paper-w2 (``docs/results/cold-start.md``): the
same 5 / 13 SQP iterations as on Clarabel, the QPs' objectives within 1e-6 relative, 35 /
177 interior-point iterations in all at 13–20 µs each, against 0.5–0.8 ms a QP on Clarabel.
"""

from __future__ import annotations

import math
import time

import numpy as np

from sqp_tube.budget import IterationTime
from sqp_tube.kernels import cone_qp as _kcq
from sqp_tube.ocp.norms import NormMode
from sqp_tube.ocp.qp import SolveInfo

__all__ = ["ConeInteriorPoint", "CONE_QP_TOL", "CONE_QP_MAX_ITER", "WARM_DELTA", "FIRST_ITERATION_S", "RECENT_SOLVES"]

#: The interior point's tolerance on its primal and dual residuals and on μ (absolute; the
#: problem is scaled: thrust rows by their half-range, slacks by κ). 1e-6 took 55 / 313
#: iterations on paper-w1 / paper-w2's cold starts from the identity, 1e-7 87 / 311, with
#: the same SQP iterations and plans within 1e-3 of Clarabel's.
CONE_QP_TOL = 1e-6
#: The most interior-point iterations of one QP (the paper's first QPs: 21–28 cold).
CONE_QP_MAX_ITER = 40
#: A warm start's floor on the last solve's slacks and multipliers (measured: 1e-2, 1e-1,
#: 1 gave 44 / 201, 35 / 179 and 35 / 177 iterations on the cold starts above).
WARM_DELTA = 1.0
#: First estimate (s) of one interior-point iteration, until one is measured: a budget
#: caps the iterations by the time left over it …
FIRST_ITERATION_S = 30e-6
#: … the largest of the last this many solves' CPU time per iteration
#: (:class:`sqp_tube.budget.IterationTime`).
RECENT_SOLVES = 3


class ConeInteriorPoint:
    """The QPs of a Problem 1 with exact cones by the stage-structured interior point.

    Parameters
    ----------
    problem : NominalProblem
        Laid out with ``norm_mode="soc"`` (the state and terminal sets as cones with
        ``Q̄ = I``); its :attr:`~sqp_tube.ocp.problem.ShootingProblem.lq` solver, if it has
        one, is tried first.
    """

    def __init__(self, problem) -> None:
        if problem.state_set.mode is not NormMode.SOC:
            raise ValueError("ConeInteriorPoint needs a problem with norm_mode='soc'")
        for fam in (problem.state_set, problem.terminal):
            if not np.array_equal(fam.Qbar, np.eye(6)):
                raise ValueError("ConeInteriorPoint needs the identity as the sets' shape Q̄")
        cfg, N = problem.cfg, problem.N
        self.problem, self.N = problem, N
        self.first = problem.lq  # (the active-set solve: QPs without an active cone)
        self.prepares = False
        self.duals_pending = False
        self.last_s = 0.0
        #: The outcome of the last interior-point solve (:data:`sqp_tube.kernels.cone_qp.CONE_QP_SOLVED`
        #: …; −1 before the first or when the active-set solve solved) and its iterations.
        self.last_status, self.last_iterations = -1, 0
        self.tol, self.max_iter = CONE_QP_TOL, CONE_QP_MAX_ITER
        self._args = (
            np.ascontiguousarray(problem.params.mass_matrix_diag, dtype=float), problem.f_min, problem.f_max,
            np.ascontiguousarray(cfg.Q, dtype=float), np.ascontiguousarray(cfg.R, dtype=float),
            np.ascontiguousarray(cfg.terminal_weight, dtype=float), float(cfg.dt), float(cfg.varsigma),
            float(cfg.sigma), float(problem.kappa), float(cfg.slack_l2),
        )  # fmt: skip
        self._rho = 0.5 * (problem.f_max - problem.f_min)
        m = 7 * N + 1 + 7 * (N + 1)
        self._x, self._uu, self._s = np.zeros((N + 1, 6)), np.zeros((N, 3)), np.zeros(N + 1)
        self._u, self._z, self._lam, self._info = np.zeros(m), np.zeros(m), np.zeros((N + 1, 6)), np.zeros(6)
        self._w = np.zeros(problem.n)  # the linearisation point
        self._Z, self._V = np.zeros((N + 1, 6)), np.zeros((N, 3))
        self._d = np.zeros((N, 6))
        self._warm = False
        #: The next solve's first QP starts warm from the last solve's last one, without the
        #: active-set attempt where the last solve needed the interior point (set by the
        #: budgeted cold start across steps, :meth:`ColdStartSolver.advance`, for one solve:
        #: its QPs are the last step's, one instant on; from the identity, paper-w2's took
        #: 28 interior-point iterations there, warm about 10). Otherwise each solve starts
        #: from the identity and its outcome depends on its own data only.
        self.carry_warm = False
        #: the interior point solved a QP of this solve: its later QPs skip the active-set
        #: attempt (in the cold start it fails on an active cone, 20-30 µs a QP)
        self._cones_active = False
        self._iteration_s = IterationTime(FIRST_ITERATION_S, RECENT_SOLVES)
        self._solution: SolveInfo | None = None
        self._from_first = False
        # the problem's rows and variables in the kernel's order
        p = problem
        self._thrust_rows = p.thrust.rows.reshape(N, 3)
        self._slack_rows = np.ravel(p.slack_rows)
        self._s_vars = np.concatenate([np.ravel(p.s_state)[1:], np.ravel(p.s_term)])  # (stages 1 … N, terminal)
        self._s0 = int(np.ravel(p.s_state)[0])
        self._z0 = np.ravel(p.Z[0])
        self._init_rows = np.ravel(p.init_rows)

    def linearized_at(self, w: np.ndarray) -> None:
        """The problem was linearised at ``w`` (its :meth:`_linearize` tells us)."""
        np.copyto(self._w, w)

    # -- the lq solver's interface (ShootingProblem.lq) ----------------------------------
    def solve(self, q: np.ndarray, time_limit: float = math.inf) -> SolveInfo | None:
        """The QP's optimum by the active-set solve or else the interior point, or None if
        neither ends at it within ``time_limit`` (s; the interior point's iterations are
        capped by it over their measured time); a new :class:`SolveInfo` (``lq`` set if the
        active-set solve solved it, ``ipm`` if the interior point did)."""
        return self.solution() if self.attempt(q, time_limit) else None

    def solution(self) -> SolveInfo:
        """The last successful :meth:`attempt`'s solution."""
        if self._from_first:
            return self.first.solution()
        return self._solution

    def attempt(self, q: np.ndarray, time_limit: float = math.inf) -> bool:
        """:meth:`solve` without its result object. :attr:`last_s` is the active-set solve's
        time (the problem's ``lq_s``); the interior point's is its solution's
        ``wall_time_s`` (a QP solver's, as a back-end's)."""
        first = None if self._cones_active else self.first
        self.duals_pending = False
        self._from_first = first is not None and first.attempt(q)
        self.last_s = first.last_s if first is not None else 0.0
        if self._from_first:
            self.duals_pending = first.duals_pending
            self.last_status, self.last_iterations = -1, 0
            return True
        return self._interior_point(time_limit - self.last_s)

    def refine_duals(self, y: np.ndarray) -> int:
        """The active-set solve's least-norm multipliers, where its solution was taken."""
        if not self.duals_pending:
            return 0
        self.duals_pending = False
        return self.first.refine_duals(y)

    def begin_solve(self) -> None:
        """A solve of the problem begins (:meth:`ShootingProblem.solve_from`): its first QP
        starts from the identity, its later ones warm (so that a solve's outcome depends on
        its own data only, not on the solves before it) — unless :attr:`carry_warm`: then
        the first QP starts warm too, and skips the active-set attempt if the last solve
        needed the interior point (the last step's QPs one instant on have their cones
        active as well: the attempt failed there on every step, 40–90 µs of a 2 ms step)."""
        if not self.carry_warm:
            self._warm = False
            self._cones_active = False
        if self.first is not None:
            self.first.begin_solve()

    def reset(self) -> None:
        """Forget the last solution: the next interior point starts from the identity."""
        self._warm = self._cones_active = False
        self._solution = None
        if self.first is not None:
            self.first.reset()

    def warm_up(self, q: np.ndarray) -> None:
        """Compile (or load) the kernels on the problem's current data and time one
        iteration (the first estimate of a budget's cap), then forget the outcome."""
        if self.first is not None:
            self.first.warm_up(q)
        self._interior_point(math.inf)  # (numba compiles or loads it: not an iteration's time)
        self._iteration_s.forget()
        self._interior_point(math.inf)
        self.reset()

    # -- the interior point --------------------------------------------------------------
    def _interior_point(self, time_limit: float) -> bool:
        p = self.problem
        w = self._w
        Z, V = self._Z, self._V
        Z[:] = w[p.Z]
        V[:] = w[p.V]
        if not np.array_equal(Z[0], p.z_nom0):  # (the kernel's first state is the iterate's)
            self.last_status, self.last_iterations = _kcq.CONE_QP_FAILED, 0
            return False
        max_iter = self._iteration_s.cap(self.max_iter, time_limit)
        if max_iter < 1:
            self.last_status, self.last_iterations = _kcq.CONE_QP_ITERATIONS, 0
            return False
        lin = p.lin
        np.subtract(lin.Xn, Z[1:], out=self._d)
        t0, cpu0 = time.perf_counter_ns(), time.thread_time_ns()
        status = _kcq.cone_qp_solve(
            Z, V, lin.Ad, lin.Bd, self._d, lin.F0, lin.J, *self._args, max_iter, self.tol,
            self._x, self._uu, self._s, self._u, self._z, self._lam, self._info, self._warm, WARM_DELTA,
        )  # fmt: skip
        its = int(self._info[1])
        self._iteration_s.took(cpu0, its)
        self.last_status, self.last_iterations = status, its
        self._warm = status == _kcq.CONE_QP_SOLVED
        if status != _kcq.CONE_QP_SOLVED:
            return False
        self._cones_active = True
        self._solution = info = self._result(w)
        info.wall_time_s = info.solver_time_s = (time.perf_counter_ns() - t0) * 1e-9
        return True

    def _result(self, w: np.ndarray) -> SolveInfo:
        """The kernel's solution in the problem's layout."""
        p, N = self.problem, self.N
        z = w.copy()
        z[p.Z] = self._Z + self._x
        z[p.V] = self._V + self._uu
        z[self._s0] = 0.0
        z[self._s_vars] = self._s
        y = np.zeros(p.m)
        y[p.dyn.rows] = self._lam[1:]
        zt = self._z[: 6 * N].reshape(N, 6)
        md = self._args[0]
        y[self._thrust_rows] = (zt[:, 3:] - zt[:, :3]) * (md / self._rho)
        y[self._slack_rows[1:]] = -self._z[6 * N : 7 * N + 1]
        y[self._slack_rows[0]] = -p.ws.q[self._s0]  # (the unconstrained stage-0 slack, at zero)
        y_cone = self._z[7 * N + 1 :].copy()
        # the initial-state rows' multipliers: the stationarity at Z_0 (A's rows there are I)
        r = p.cost_gradient(z)
        r += np.bincount(p._a_cols, weights=p.ws.A_data * y[p._a_rows], minlength=p.n)
        y[self._init_rows] = -r[self._z0]
        its = self.last_iterations
        return SolveInfo(usable=True, status="solved", iterations=its, z=z, y=y, y_cone=y_cone, ipm=True)
