"""Problem 2's QP with exact cones solved by the compiled stage-structured interior point.

:class:`TubeInteriorPoint` solves the QP of a real-time iteration of an
:class:`~sqp_tube.ancillary.AncillaryProblem` with ``norm_mode="soc"`` without its back-end:
it reads the problem's linearisation (the RK4 sensitivities, the thrust map and its
Jacobian, the point they were taken at, the measurement), poses the QP in the stage form of
:mod:`sqp_tube.kernels.tube_qp` and calls :func:`sqp_tube.kernels.stage_ipm.stage_qp_solve`,
whose Newton systems are Riccati recursions on the horizon's stages. The solution and its
multipliers come back in the problem's own layout (``P z + q + Aᵀ y − Gᵀ y_cone = 0``, as a
back-end's). Where it does not end at the QP's optimum (a breakdown, its iterations or time
used up) it returns None and the back-end (Clarabel) solves.

It sits where the problem's :attr:`~sqp_tube.ocp.problem.ShootingProblem.lq` solver does
(Problem 2's Riccati solve needs the linearised norms: with exact cones the tube's cones
are active on every step, so an active-set solve would not end at the optimum).
"""

from __future__ import annotations

import math
import time

import numpy as np

from sqp_tube.budget import IterationTime
from sqp_tube.kernels import stage_ipm as _ksi
from sqp_tube.kernels import tube_qp as _ktq
from sqp_tube.ocp.norms import NormMode
from sqp_tube.ocp.qp import SolveInfo

__all__ = ["TubeInteriorPoint", "TUBE_QP_TOL", "TUBE_QP_MAX_ITER", "FIRST_ITERATION_S", "RECENT_SOLVES", "WARM_DELTA"]

#: The interior point's tolerance on its primal and dual residuals and on μ (absolute; the
#: problem is scaled: thrust rows by their half-range, slacks by κ).
TUBE_QP_TOL = 1e-8
#: The most interior-point iterations of one QP.
TUBE_QP_MAX_ITER = 40
#: First estimate (s) of one interior-point iteration, until one is measured (a budget caps
#: the iterations by the time left over it) …
FIRST_ITERATION_S = 40e-6
#: … the largest of the last this many solves' CPU time per iteration
#: (:class:`sqp_tube.budget.IterationTime`).
RECENT_SOLVES = 3
#: A warm start's floor on the last solve's slacks and multipliers (the last instant's QP's,
#: in its stage layout, unshifted).
WARM_DELTA = 1e-2


class TubeInteriorPoint:
    """The QPs of a Problem 2 with exact cones by the stage-structured interior point.

    Parameters
    ----------
    problem : AncillaryProblem
        Laid out with ``norm_mode="soc"`` and the identity as the norms' shape ``Q̄``.
    """

    prepares = False  # (nothing to do in the preparation phase: the solve poses the QP)
    first = None  # (no solver before it: detached, the problem's QPs are the back-end's)

    def __init__(self, problem) -> None:
        if problem.tube.mode is not NormMode.SOC:
            raise ValueError("TubeInteriorPoint needs a problem with norm_mode='soc'")
        for fam in (problem.tube, problem.xset):
            if not np.array_equal(fam.Qbar, np.eye(6)):
                raise ValueError("TubeInteriorPoint needs the identity as the norms' shape Q̄")
        p, cfg, N = problem, problem.cfg, problem.N
        self.problem, self.N = problem, N
        self.duals_pending = False
        self.last_s = 0.0
        #: The outcome of the last solve (:data:`sqp_tube.kernels.stage_ipm.STAGE_QP_SOLVED`
        #: …; −1 before the first) and its iterations.
        self.last_status, self.last_iterations = -1, 0
        self.tol, self.max_iter = TUBE_QP_TOL, TUBE_QP_MAX_ITER
        self._md = np.ascontiguousarray(p.params.mass_matrix_diag, dtype=float)
        self._f_lo = np.ascontiguousarray(p.f_min, dtype=float)
        self._f_hi = np.ascontiguousarray(p.f_max, dtype=float)
        self._rho = 0.5 * (self._f_hi - self._f_lo)
        self._kappa = float(p.kappa)
        nv, nx, nu = _ktq.NV, _ktq.NX, _ktq.NU
        # the stage layout's variables in the problem (−1: not a variable of the kernel)
        src = np.full((N + 1, nv), -1, dtype=np.int64)
        for k in range(N + 1):
            src[k, _ktq.X_SLOT : _ktq.X_SLOT + 6] = p.X[k]
            src[k, _ktq.S_SLOT] = p.S[k]
            if k < N:
                src[k, _ktq.U_SLOT : _ktq.U_SLOT + 3] = p.U[k]
                src[k, _ktq.G_SLOT] = p.gamma[k]
            if k > 0:
                src[k, _ktq.TUBE_SLOT] = p.s_tube[k]
                src[k, _ktq.SET_SLOT] = p.s_set[k]
        src[N, _ktq.T_SLOT : _ktq.T_SLOT + 6] = p.s_term[0]
        self._src, self._n_src = src, np.ascontiguousarray(p.s_term[1], dtype=np.int64)
        # the cost Hessian in the stage layout (the cost is stage by stage)
        stage = np.full(p.n, -1, dtype=np.int64)
        slot = np.full(p.n, -1, dtype=np.int64)
        for k in range(N + 1):
            for j in range(nv):
                if src[k, j] >= 0:
                    stage[src[k, j]], slot[src[k, j]] = k, j
        H0 = np.zeros((N + 1, nv, nv))
        # (not in it: the stage-0 slacks, at zero, and n, whose weight is p's: t = p + n carries it)
        outside = {int(p.s_tube[0]), int(p.s_set[0]), *map(int, self._n_src)}
        for r, c_, val, off in zip(p._p_rows, p._p_cols, p._P_const, p._p_offdiag, strict=True):
            if val == 0.0 or (r == c_ and int(r) in outside):
                continue
            if stage[r] < 0 or stage[c_] < 0:
                raise ValueError(f"TubeInteriorPoint: a cost entry on variables {r}, {c_} outside the stage layout")
            if stage[r] != stage[c_]:
                raise ValueError("TubeInteriorPoint: the cost couples two stages")
            H0[stage[r], slot[r], slot[c_]] += val
            if off:
                H0[stage[r], slot[c_], slot[r]] += val
        self._H0 = H0
        NR, NC = _ktq.NR, _ktq.NC
        self._nr = np.zeros(N + 1, dtype=np.int64)
        self._ns = np.zeros(N + 1, dtype=np.int64)
        self._nc = np.zeros(N + 1, dtype=np.int64)
        self._R = np.zeros((N + 1, NR, nv))
        self._C = np.zeros((N + 1, NC, 7, nv))
        _ktq.tube_qp_constant(N, self._md, self._rho, self._kappa, self._nr, self._ns, self._nc, self._R, self._C)
        self._c0r = np.zeros((N + 1, NR))
        self._c0c = np.zeros((N + 1, NC, 7))
        self._A, self._B, self._d = np.zeros((N, nx, nx)), np.zeros((N, nx, nu)), np.zeros((N, nx))
        self._g0, self._vhat, self._v = np.zeros((N + 1, nv)), np.zeros((N + 1, nv)), np.zeros((N + 1, nv))
        self._lam = np.zeros((N + 1, nx))
        m = int(self._nr.sum()) + 7 * int(self._nc.sum())
        self._u, self._z, self._info = np.zeros(m), np.zeros(m), np.zeros(6)
        nf, ni = _ksi.stage_work_size(N, NR, NC, m, int(self._nc.sum()))
        self._fw, self._iw = np.zeros(nf), np.zeros(ni, dtype=np.int64)  # (the kernel's work arrays)
        self._consts = (
            float(cfg.dt), float(cfg.S_max), float(cfg.gamma_max), np.ascontiguousarray(p.mu, dtype=float),
            float(cfg.c), self._kappa,
        )  # fmt: skip
        self._w = np.zeros(p.n)  # the linearisation point
        self._iteration_s = IterationTime(FIRST_ITERATION_S, RECENT_SOLVES)
        self._solution: SolveInfo | None = None
        self._warm = False
        # the problem's rows in the kernel's order
        self._roff = np.concatenate([[0], np.cumsum(self._nr)]).astype(np.int64)
        self._coff = int(self._nr.sum())
        self._n_cone = int(sum(p.ws.cone_sizes))
        i64 = lambda a: np.ascontiguousarray(a, dtype=np.int64)  # noqa: E731
        self._maps = (
            src, self._n_src, i64(p.X[0]), int(p.S[0]), i64([p.s_tube[0], p.s_set[0]]), self._kappa, p.z_bar,
            self._md, self._rho, i64(p.dyn.rows), i64(p.sdyn_rows), i64(p.thrust.rows), i64(p.gbound_rows),
            i64(p.sbound_rows), i64(p.slack_rows), i64(p.term_rows), i64(p.init_rows),
            i64(p.tube.cone_rows), i64(p.xset.cone_rows), p._p_rows, p._p_cols, p._P_const, p._p_offdiag,
        )  # fmt: skip
        pat = p.ws.A_pattern
        self._a_csc = (i64(pat.indptr), i64(pat.indices), p.ws.A_data)
        self._g = np.empty(p.n)

    def linearized_at(self, w: np.ndarray) -> None:
        """The problem was linearised at ``w`` (its :meth:`_linearize` tells us)."""
        np.copyto(self._w, w)

    # -- the lq solver's interface (ShootingProblem.lq) ----------------------------------
    def solve(self, q: np.ndarray, time_limit: float = math.inf) -> SolveInfo | None:
        """The QP's optimum by the interior point, or None if it does not end at it within
        ``time_limit`` (s; its iterations are capped by it over their measured time); a new
        :class:`SolveInfo` (``ipm`` set)."""
        return self._solution if self.attempt(q, time_limit) else None

    def solution(self) -> SolveInfo:
        """The last successful :meth:`attempt`'s solution."""
        return self._solution

    def attempt(self, q: np.ndarray, time_limit: float = math.inf) -> bool:
        """:meth:`solve` without its result object; the solution's ``wall_time_s`` is the
        interior point's time (a QP solver's, as a back-end's)."""
        self.last_s = 0.0
        return self._interior_point(q, time_limit)

    def refine_duals(self, y: np.ndarray) -> int:
        """Nothing to refine (the interior point's multipliers are the QP's)."""
        return 0

    def begin_solve(self) -> None:
        """A solve of the problem begins (its first QP starts warm from the last solve's
        multipliers, if that one solved: the QPs of successive instants are alike)."""

    def reset(self) -> None:
        """Forget the last solution: the next solve starts from the rows' values and the
        identity."""
        self._solution = None
        self._warm = False

    def warm_up(self, q: np.ndarray) -> None:
        """Compile (or load) the kernels on the problem's current data and time one solve's
        iterations (the first estimate of a budget's cap), then forget the outcome."""
        self._interior_point(q, math.inf)
        self._iteration_s.forget()
        self._interior_point(q, math.inf)
        self.reset()

    # -- the interior point --------------------------------------------------------------
    def _interior_point(self, q: np.ndarray, time_limit: float) -> bool:
        p = self.problem
        max_iter = self._iteration_s.cap(self.max_iter, time_limit)
        if max_iter < 1:
            self.last_status, self.last_iterations = _ksi.STAGE_QP_ITERATIONS, 0
            return False
        t0, cpu0 = time.perf_counter_ns(), time.thread_time_ns()
        lin = p.lin
        _ktq.tube_qp_data(
            self._w, q, self._src, self._n_src, p.x0, float(p.s0), self._H0, lin.Xh, lin.Xn, lin.Ad, lin.Bd,
            lin.F0, lin.J, lin.F0_x0[0], self._md, self._f_lo, self._f_hi, self._rho, *self._consts, p.z_bar,
            self._vhat, self._A, self._B, self._d, self._g0, self._R, self._c0r, self._c0c,
        )  # fmt: skip
        status = _ksi.stage_qp_solve(
            self._A, self._B, self._d, self._H0, self._g0, self._nr, self._R, self._c0r, self._nc, self._C,
            self._c0c, self._ns, max_iter, self.tol, self._v, self._lam, self._u, self._z, self._info, self._warm,
            WARM_DELTA, self._fw, self._iw,
        )  # fmt: skip
        its = int(self._info[1])
        self._iteration_s.took(cpu0, its)
        self.last_status, self.last_iterations = status, its
        self._warm = status == _ksi.STAGE_QP_SOLVED
        if status != _ksi.STAGE_QP_SOLVED:
            return False
        self._solution = info = self._result(q)
        info.wall_time_s = info.solver_time_s = (time.perf_counter_ns() - t0) * 1e-9
        return True

    def _result(self, q: np.ndarray) -> SolveInfo:
        """The kernel's solution in the problem's layout (new arrays: the solution is kept)."""
        p = self.problem
        z, y, yc = np.empty(p.n), np.empty(p.m), np.empty(self._n_cone)
        _ktq.tube_qp_solution(
            self._w, p.x0, float(p.s0), self._vhat, self._v, self._lam, self._z, self._roff, self._coff,
            *self._maps, q, *self._a_csc, self._g, z, y, yc,
        )  # fmt: skip
        its = self.last_iterations
        return SolveInfo(usable=True, status="solved", iterations=its, z=z, y=y, y_cone=yc, ipm=True)
