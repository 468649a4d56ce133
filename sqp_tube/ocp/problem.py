"""Base of a multiple-shooting problem solved by RTI-SQP on a fixed-structure QP.

A subclass lays out its variables, rows and cost in ``_layout`` (once), and
implements ``_linearize(w)`` (write this step's data at iterate ``w``),
``_nlp_rows(w)`` (the nonlinear constraint functions in the QP's row layout,
for the merit function and KKT checks) and a guess. The base class provides
the shift maps for warm starts, the cost helpers, the QP call with timing,
and the optional full SQP with a merit-function line search
(``sqp_iterations > 1``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

import solvers
from solvers import QPBackend
from sqp_tube.budget import time_left
from sqp_tube.kernels import step as _kstep
from sqp_tube.kernels.tiny import TINY, flush_tiny
from sqp_tube.ocp.active_lq import ActiveSetLQ
from sqp_tube.ocp.qp import QPWorkspace, SolveInfo
from sqp_tube.ocp.structure import Slot, SparsityBuilder

__all__ = ["ShootingProblem", "PhaseTiming", "quadratic_entries", "MIN_QP_S"]

#: The shortest time (s) worth giving a QP under a step budget: below it the solve is
#: not started (a QP of these problems takes 0.05–1 ms).
MIN_QP_S = 30e-6
#: First estimate (s) of an SQP iteration's work after its QP under a budget (the line
#: search and the next linearisation), before it is measured.
SQP_POST_QP_S = 200e-6
#: Cap (s) of the overshoot of a QP time limit that the budget plans for (one solver
#: iteration: ~5 µs for OSQP, ~0.1 ms for Clarabel on these problems).
MAX_OVERSHOOT_S = 0.3e-3
#: The QP time limit leaves this multiple of the measured time of one solver iteration.
OVERSHOOT_SAFETY = 1.5


@dataclass(slots=True)
class PhaseTiming:
    """Per-problem timings of one sampling instant, in seconds, and the QP outcome."""

    qp_wall_s: float = 0.0
    qp_solver_s: float = 0.0
    status: str = "unsolved"
    iterations: int = 0
    sqp_iterations: int = 0
    usable: bool = False
    error: str = ""
    #: the step budget ended the solve early (fewer SQP iterations, or a QP at its limit)
    cut_short: bool = False
    #: under a step budget, the largest time (s) a QP of this instant ran past the time
    #: limit it was given (0 if none did): a solver checks its limit after every iteration
    #: (microseconds here), so an overrun of a fraction of a millisecond is time the process
    #: was not running inside the solver call
    qp_overrun_s: float = 0.0
    #: the last QP was solved without the back-end, by the Riccati recursion with a small
    #: active set (:class:`~sqp_tube.ocp.active_lq.ActiveSetLQ`)
    lq: bool = False
    #: wall time (s) of this call's Riccati solves, taken or not, with their preparation
    #: where it was split off (:meth:`ActiveSetLQ.prepare`): our own QP solver's time
    lq_s: float = 0.0
    #: the last QP was solved without the back-end, by the compiled stage-structured interior
    #: point (exact cones: :class:`~sqp_tube.ocp.cone_ipm.ConeInteriorPoint`,
    #: :class:`~sqp_tube.ocp.tube_ipm.TubeInteriorPoint`); its time is a QP solver's
    ipm: bool = False

    def skipped(self, usable: bool) -> None:
        """No QP ran in this call, for the step budget's sake (``cut_short``, status
        ``"unsolved"``); ``usable``: whether the problem keeps a plan it can go on with."""
        self.qp_wall_s = self.qp_solver_s = self.lq_s = 0.0
        self.iterations = self.sqp_iterations = 0
        self.status, self.usable, self.cut_short, self.lq = "unsolved", usable, True, False
        self.ipm = False

    def copy_from(self, other: PhaseTiming) -> None:
        """Every field of ``other`` (in place: the records and budgets hold this object)."""
        for f in fields(self):
            setattr(self, f.name, getattr(other, f.name))

    def after_failed(self, failed: PhaseTiming) -> None:
        """This timing is a rescue's, after the solve of ``failed`` did not succeed: keep the
        failed solve's status, add its QP times and iterations."""
        self.status = failed.status
        self.qp_wall_s += failed.qp_wall_s
        self.qp_solver_s += failed.qp_solver_s
        self.iterations += failed.iterations
        self.sqp_iterations += failed.sqp_iterations


def quadratic_entries(
    builder: SparsityBuilder, idx: np.ndarray, W: np.ndarray
) -> tuple[int, np.ndarray]:
    """Register the cost ``Σ_k x_kᵀ W x_k`` for variable blocks ``idx`` (K, d).

    Returns the handle and the per-block values ``2 W_ij`` of the upper-triangle
    entries (the ``½ zᵀPz`` convention), to be scaled per block by the caller.
    """
    W = np.asarray(W, dtype=float)
    i, j = np.nonzero(np.triu(np.abs(W) > 0.0) | np.eye(W.shape[0], dtype=bool))
    handle = builder.p_entries(idx[:, i], idx[:, j])
    return handle, 2.0 * W[i, j]


class ShootingProblem:
    """Common machinery of Problem 1, Problem 2 and the comparison controllers."""

    #: This problem's OSQP options under the configuration's (``qp_options`` overrides them),
    #: for a back-end built from the name ``"osqp"``; one built by the caller keeps its own.
    OSQP_OPTIONS: ClassVar[dict] = {}
    #: :attr:`solvers.osqp_.OSQPBackend.rho_restore` of that back-end.
    OSQP_RHO_RESTORE: ClassVar[bool] = False
    #: This problem's Clarabel options under the configuration's, for a back-end built from
    #: the name ``"clarabel"`` (:data:`solvers.clarabel_.MPC_DEFAULTS` under both).
    CLARABEL_OPTIONS: ClassVar[dict] = {}
    #: The compiled interior point for this problem's QPs with exact cones
    #: (:meth:`use_interior_point`; its constructor takes the problem), None if it has none.
    INTERIOR_POINT: ClassVar[type | None] = None

    @classmethod
    def osqp_backend(cls, settings: dict, extra: dict | None = None) -> QPBackend:
        """The OSQP back-end this problem builds from ``settings`` (a configuration's
        ``qp_settings()``): :attr:`OSQP_OPTIONS` under the settings' options, ``extra`` over
        both (a benchmark's variant), and :attr:`OSQP_RHO_RESTORE`."""
        options = {**cls.OSQP_OPTIONS, **settings["options"], **(extra or {})}
        backend = solvers.get("osqp", **{**settings, "options": options})
        backend.rho_restore = cls.OSQP_RHO_RESTORE
        return backend

    @classmethod
    def named_backend(cls, name: str, settings: dict, extra: dict | None = None) -> str | QPBackend:
        """The back-end this problem builds from the registry name ``name`` and ``settings``
        (a configuration's ``qp_settings()``): OSQP and Clarabel with this problem's own
        options under the settings' (:meth:`osqp_backend`, :attr:`CLARABEL_OPTIONS`), and
        ``extra`` over both (a benchmark's variant); without options of its own or
        ``extra``, the name as it is (the workspace builds it)."""
        if name == "osqp":
            return cls.osqp_backend(settings, extra)
        own = cls.CLARABEL_OPTIONS if name == "clarabel" else {}
        if not own and not extra:
            return name
        return solvers.get(name, **{**settings, "options": {**own, **settings["options"], **(extra or {})}})

    def __init__(self, backend, settings: dict, sqp_iterations: int = 1, sqp_tol: float = 1e-8):
        if isinstance(backend, str):  # (the problem's own options: named_backend)
            backend = self.named_backend(backend, settings)
        self.sqp_iterations = int(sqp_iterations)
        self.sqp_tol = float(sqp_tol)
        self.builder = SparsityBuilder()
        self._staged_vars: list[np.ndarray] = []
        self._staged_rows: list[np.ndarray] = []
        self._layout()
        b = self.builder
        P, A, G, self.slots = b.build()
        self.n, self.m = b.n, b.m
        self.ws = QPWorkspace(P, A, backend, G=G, cone_sizes=tuple(b.cone_sizes), settings=settings)
        self._linearize_s = 0.0  # the last linearisation + push (s), for the budget's estimates
        self._qp_overshoot_s = 0.0  # the largest measured overshoot of a QP time limit (s)
        self._deadline_ns: int | None = None  # the line search's, during a budgeted solve
        self.accepted_violation: float | None = None  # the last line search's, at its step
        limit = settings.get("time_limit")
        self._qp_limit = float("inf") if limit is None else float(limit)  # cap of budgeted QPs
        self._q_curv = np.zeros(self.n)  # linear part of the curvature terms
        #: the QP solved as its LQ subproblem while no inequality is active (a subclass sets
        #: it, :class:`~sqp_tube.ocp.active_lq.ActiveSetLQ`); None: always by the back-end
        self.lq: ActiveSetLQ | None = None
        self._cone_qp = None  # (the attached interior point, :meth:`use_interior_point`; the lq solver then)
        self._lq_y: np.ndarray | None = None  # (the multipliers of the lq solver's last solution)
        self._push_pending = False  # a _push() whose data the back-end has not had yet
        self._write_constant()
        self._P_const = self.ws.P_data.copy()  # cost Hessian; constraint curvature adds to it
        # multipliers for the curvature terms (the shifted duals in the RTI QP, the last QP's
        # in later SQP iterations; None: cost Hessian only, e.g. on a cold start)
        self.y_lin: np.ndarray | None = None
        self._q_curv_active = False
        self._q_cost = np.zeros(self.n)  # the cost's q while the curvature's is sent
        self.var_shift = self._shift_map(self.n, self._staged_vars)
        self.row_shift = self._shift_map(self.m, self._staged_rows)
        # nnz -> (row, col) of A and P, for matrix-vector products without sparse matrices
        self._a_rows = A.indices.astype(np.int64)
        self._a_cols = np.repeat(np.arange(A.shape[1]), np.diff(A.indptr))
        self._p_rows = P.indices.astype(np.int64)
        self._p_cols = np.repeat(np.arange(P.shape[1]), np.diff(P.indptr))
        self._p_offdiag = (self._p_rows != self._p_cols).astype(float)
        self.z: np.ndarray | None = None  # last accepted primal solution
        self.y: np.ndarray | None = None  # last accepted dual solution
        #: where the first QP of a solve starts: ``"shifted"``, warm-started from the iterate
        #: the preparation linearised at (the shifted solution); ``"solver"``, from the
        #: back-end's own last iterate while that is the solution this problem accepted last
        #: (:attr:`solvers.base.QPBackend.continues_from_last`), else as ``"shifted"``
        self.qp_start = "shifted"
        # the back-end's iterate epoch just after the solve whose solution is self.z (None:
        # self.z came from elsewhere, a line search, a fallback or another solver)
        self._solved_epoch: int | None = None
        self.timing = PhaseTiming()
        self._merit_nu = 1.0
        self.nonlinear_rows = np.concatenate([np.ravel(r) for r in self._nonlinear_row_blocks()])

    # -- to implement --------------------------------------------------------------
    def _layout(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _write_constant(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _linearize(self, w: np.ndarray) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _nonlinear_row_blocks(self) -> list[np.ndarray]:  # pragma: no cover - abstract
        """Row blocks whose NLP constraint function is nonlinear (for the merit penalty)."""
        raise NotImplementedError

    def _nlp_rows(
        self, w: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover
        """Nonlinear constraint values and their bounds ``(c(w), l_nlp, u_nlp)``."""
        raise NotImplementedError

    # -- helpers for subclasses --------------------------------------------------------
    def staged(self, idx: np.ndarray, kind: str) -> np.ndarray:
        """Declare a block whose first axis is the stage, for the warm-start shift."""
        (self._staged_vars if kind == "var" else self._staged_rows).append(idx)
        return idx

    @staticmethod
    def _shift_map(size: int, blocks: list[np.ndarray]) -> np.ndarray:
        shift = np.arange(size)
        for blk in blocks:
            if blk.shape[0] > 1:
                shift[blk[:-1].ravel()] = blk[1:].ravel()
        return shift

    def slot(self, handle: int) -> Slot:
        return self.slots[handle]

    def reset_hessian(self) -> None:
        """``P_data`` back to the cost Hessian, before this linearisation's curvature terms
        (a copy, and a P update for the back-end, only if curvature was added before)."""
        if self.ws.P_curved:
            self.ws.P_data[:] = self._P_const
            self.ws.P_curved = False
            self.ws.P_dirty = True

    def _write_linearization(self, w: np.ndarray, R: np.ndarray, init_vals: np.ndarray) -> None:
        """Linearise at ``w`` through the compiled :class:`~sqp_tube.ocp.linearization.Linearization`
        (``self.lin``), with the norm curvature at ``y_lin`` in
        linearised mode: ``P_data`` is first reset to the cost Hessian, and the curvature's
        flags are set if any was added."""
        self.reset_hessian()
        self._q_curv_active = False
        if self.lin.write(w, R, init_vals, self.y_lin):
            self.ws.P_curved = self.ws.P_dirty = self._q_curv_active = True
        if self._cone_qp is not None:  # (it reads the linearisation point)
            self._cone_qp.linearized_at(w)

    @property
    def interior_point(self):
        """The compiled interior point solving this problem's QPs (:meth:`use_interior_point`),
        or None."""
        return self._cone_qp

    def use_interior_point(self, enabled: bool = True):
        """Solve this problem's QPs (exact cones) by its compiled stage-structured interior
        point (:attr:`INTERIOR_POINT`), after the solver it takes the place of as :attr:`lq`
        (its ``first``: the active-set solve, if there is one), before the back-end; returns
        it. ``enabled=False``: by that solver and the back-end again (returns None).

        Parameters
        ----------
        enabled : bool, optional
            Attach the interior point (default) or detach it.
        """
        if not enabled:
            if self._cone_qp is not None:
                self.lq, self._cone_qp = self._cone_qp.first, None
            return None
        if self.INTERIOR_POINT is None:
            raise ValueError(f"{type(self).__name__} has no compiled interior point")
        if self._cone_qp is None:
            self._cone_qp = self.lq = self.INTERIOR_POINT(self)
        return self._cone_qp

    def _push(self, shift: bool = False) -> None:
        """Send this linearisation's QP data, with the curvature's linear term in ``q``
        (``ws.q`` itself keeps the cost's) — or, with an :attr:`lq` solver, only note
        that they are to be sent: the solve sends them (:meth:`_flush_push`) if the back-end
        has to solve, and a QP solved without it sends nothing. An :attr:`lq` solver that
        splits its solve prepares it here (``shift``: the QP is the next sampling instant's,
        its active set guessed from the last solution's one stage on)."""
        if self.lq is not None:
            self._push_pending = True
            if self.lq.prepares:
                self.lq.prepare(self._lq_q(), shift)
            return
        self._send()

    def linearize_at(self, w: np.ndarray, y: np.ndarray | None = None, shift: bool = False) -> None:
        """Pose the QP at ``w`` and send it, or note it to be sent (:meth:`_push`): what a
        preparation does, and what restores it after a solve that linearised elsewhere.

        Parameters
        ----------
        w : ndarray
            The iterate to linearise at.
        y : ndarray, optional
            Multipliers for the norms' curvature (linearised mode; none by default).
        shift : bool, optional
            The QP is the next sampling instant's (an :attr:`lq` solver that prepares
            guesses its active set from the last solution's one stage on).
        """
        self.y_lin = y
        self._linearize(w)
        self._push(shift)
        self.y_lin = None

    def _flush_push(self) -> None:
        """Send the data of a :meth:`_push` that was put off (nothing if none was)."""
        if self._push_pending:
            self._push_pending = False
            self._send()

    def _send(self) -> None:
        if not self._q_curv_active:
            self.ws.push()
            return
        self._q_cost[:] = self.ws.q
        self.ws.q += self._q_curv
        self.ws.push()
        self.ws.q[:] = self._q_cost

    def _solve_lq(self, time_limit: float = math.inf) -> SolveInfo | None:
        """The QP solved by the Riccati recursion with a small active set (:attr:`lq`), or
        ``None`` if there is no such solver or it does not end at the QP's optimum (the
        back-end must solve). ``time_limit`` (s): what a solver that iterates may take."""
        lq = self.lq
        if lq is None:
            return None
        info = lq.solve(self._lq_q(), time_limit)
        self._lq_y = None if info is None else info.y
        return info

    def _lq_q(self) -> np.ndarray:
        """The QP's linear term for the :attr:`lq` solver: ``ws.q``, with the curvature's
        term added in a scratch array if there is one (:meth:`_send` sets it again before it
        uses it)."""
        if not self._q_curv_active:
            return self.ws.q
        self._q_cost[:] = self.ws.q
        self._q_cost += self._q_curv
        return self._q_cost

    def finish_multipliers(self) -> None:
        """The :attr:`lq` solver's least-norm multipliers of the last stage
        (:meth:`ActiveSetLQ.refine_duals`) in the accepted ``y``, if its last solve's are
        still those of the recursion (once the thrust is out: the next linearisation reads
        them, the thrust does not)."""
        lq = self.lq
        if lq is not None and lq.duals_pending and self.y is not None and self.y is self._lq_y:
            lq.refine_duals(self.y)
            flush_tiny(self.y, TINY)

    def matvec_A(self, w: np.ndarray) -> np.ndarray:
        """``A w`` with the current ``A_data`` (no sparse matrix is built)."""
        return np.bincount(self._a_rows, weights=self.ws.A_data * w[self._a_cols], minlength=self.m)

    def cost(self, w: np.ndarray) -> float:
        """NLP cost ``½ wᵀPw + qᵀw`` with the cost Hessian (the costs are quadratic;
        the QP's ``P_data`` may also hold constraint curvature)."""
        return _kstep.quadratic_cost(self._P_const, self._p_rows, self._p_cols, self._p_offdiag, self.ws.q, w)

    def cost_gradient(self, w: np.ndarray) -> np.ndarray:
        """Gradient of :meth:`cost`."""
        d = self._P_const
        g = np.bincount(self._p_rows, weights=d * w[self._p_cols], minlength=self.n)
        g += np.bincount(
            self._p_cols, weights=d * w[self._p_rows] * self._p_offdiag, minlength=self.n
        )
        return g + self.ws.q

    def reset_warm_start(self) -> None:
        """Forget the last accepted iterate: the next preparation starts cold (the :attr:`lq`
        solver's guess of the active set too)."""
        self.z = self.y = None
        self._solved_epoch = None
        if self.lq is not None:
            self.lq.reset()

    def _continues_solver(self) -> bool:
        """The first QP of this solve starts from the back-end's own iterate, not warm-started
        (:attr:`qp_start` ``"solver"``): only while that iterate is the solution of the solve
        this problem accepted last, no solve, warm start or reset of the back-end since."""
        if self.qp_start != "solver" or self._solved_epoch is None:
            return False
        backend = self.ws.backend
        return backend.continues_from_last and backend.iterate_epoch == self._solved_epoch

    def adopt(self, w: np.ndarray, y: np.ndarray | None = None) -> None:
        """Take ``(w, y)`` as the last accepted iterate (the next warm start shifts it)."""
        self._keep(w, y)

    def _keep(self, w: np.ndarray, y: np.ndarray | None) -> None:
        """Store ``(w, y)`` as the iterate the next warm start shifts, with the entries below
        :data:`~sqp_tube.kernels.tiny.TINY` set to zero: shifted and warm-started step after
        step, they would otherwise decay into subnormal numbers, which slow every later
        solve (:mod:`sqp_tube.kernels.tiny`)."""
        flush_tiny(w, TINY)
        if y is not None:
            flush_tiny(y, TINY)
        self.z, self.y = w, y
        self._solved_epoch = None  # (solve_from sets it when w is its QP's own solution)

    def reject(self, w: np.ndarray, y: np.ndarray | None, own_qp: bool = True) -> None:
        """After a failed solve from ``(w, y)``: the iterate the next instant's warm start
        shifts. The shifted plan ``w`` with zero duals (OSQP keeps its own on y=None) — or,
        when the step budget stopped the QP, the QP's last iterate and multipliers, so that
        the next instant goes on from where the solver stopped (the thrust of this instant
        is the fallback's, never this iterate's). ``own_qp=False``: the failed solve was
        another problem's (a hand-over to exact cones), whose iterate is not this back-end's;
        the shifted plan then — as when the budget left no time for a QP iteration at all:
        ``ws.last`` is then an earlier instant's solve, and keeping it froze the plan while the
        nominal state went on with its first input (measured: the nominal state grew by 1 a
        step under a 0.5 ms budget)."""
        last = self.ws.last
        ran = self.timing.iterations > 0  # (this instant's QP did iterate)
        if own_qp and ran and self.timing.cut_short and last.z is not None and last.y is not None:
            self._keep(last.z.copy(), last.y.copy())
        else:
            self._keep(w, np.zeros(self.m))

    def warm_up(self, w: np.ndarray) -> None:
        """Call this problem's per-step kernels once on ``w`` — linearisation, cost, slacks,
        the NLP's violation (the line search's), the :attr:`lq` solver's — so that numba
        compiles them, or loads them from its cache, at construction and not inside a step
        (loading one inside a budgeted step took 5.6–9.5 ms). It writes the QP arrays, which
        the next preparation rewrites; no back-end is touched."""
        self._linearize(w)
        self.cost(w), self.max_slack(w), self.constraint_violation(w)
        if self.lq is not None:  # (the Riccati solve's kernels)
            self.lq.warm_up(self._lq_q())

    def max_slack(self, w: np.ndarray) -> float:
        """The largest unscaled slack of the iterate ``w`` (``slacks`` stored as ``κ s``)."""
        return _kstep.scaled_max(w, self.slacks, self.kappa)

    def constraint_violation(self, w: np.ndarray) -> float:
        """L1 violation of the NLP's constraints at ``w``: the rows, plus the norm
        constraints held as exact cones (they have no rows)."""
        c, lo, hi = self._nlp_rows(w)
        return _kstep.bound_excess_l1(c, lo, hi) + self._cone_violation(w)

    def _cone_violation(self, w: np.ndarray) -> float:
        """L1 violation of the SOC-held norm constraints (0 without cones)."""
        return 0.0

    # -- solve ------------------------------------------------------------------------
    def solve_from(
        self,
        w: np.ndarray,
        y: np.ndarray | None,
        *,
        linearized: bool = False,
        iterations: int | None = None,
        deadline_ns: int | None = None,
        reserve_s: float = 0.0,
        tol: float | None = None,
        resume_qp: bool = False,
        until=None,
        continued: bool = False,
        lq_only: bool = False,
    ) -> SolveInfo:
        """Linearise at ``w`` (unless already done), warm-start, solve; SQP if requested.

        ``iterations`` overrides ``sqp_iterations`` for this call (the controller
        iterates to convergence on a cold start, where the guess is poor).
        Returns the QP outcome; on success ``self.z`` / ``self.y`` hold the new
        iterate (full step for RTI; line-searched steps for full SQP).

        With a ``deadline_ns`` (``perf_counter_ns`` time) the solve ends ``reserve_s``
        before it: each QP's time limit is the time left (capped by the settings'), and
        another SQP iteration starts only if the last one would still fit; a solve cut
        short keeps its last accepted iterate (``timing.cut_short``), and one with no time
        for even its first QP fails with status ``time_limit``. ``tol`` overrides
        ``sqp_tol``, the step size that ends the SQP. ``resume_qp``: the back-end holds the
        QP of ``(w, y)`` from a solve that ran out of time; its first QP continues from the
        solver's own iterate (no new data, no warm start: an ADMM solve spread over calls).
        ``until(w, k)``, if given, ends the SQP after its ``k``-th iteration when true.
        ``continued``: the call goes on with an SQP of an earlier call (``y`` its last
        multipliers), so its first linearisation takes the norms' curvature at ``y`` as
        every later iteration does. ``lq_only``: every QP by the :attr:`lq` solver, none by
        the back-end (nothing is sent to it): at the first QP the former does not solve, the
        solve ends unusable (status ``"unsolved"``, even after accepted iterations; the
        caller solves otherwise).

        A real-time iteration (one iteration from a linearised ``(w, y)``) whose QP the
        :attr:`lq` solver solves takes its solution without the SQP loop (:meth:`_take_lq`);
        where the Riccati solve does not end at the optimum the loop's back-end solves it (the
        attempt's time counted in ``timing.lq_s``).
        """
        sqp_tol = self.sqp_tol if tol is None else float(tol)
        n_iter = max(1, self.sqp_iterations if iterations is None else int(iterations))
        if self.lq is not None:
            self.lq.begin_solve()
        lq_tried = False  # (the first QP's Riccati solve ran already, and did not end at its optimum)
        if n_iter == 1 and linearized and not resume_qp and self.lq is not None:
            lq_limit = math.inf if deadline_ns is None else self._qp_time_limit(deadline_ns, reserve_s, 0.0)
            if lq_limit is not None:  # (an lq solver that iterates gets the time left)
                if self.lq.attempt(self._lq_q(), lq_limit):
                    return self._take_lq()
                self._lq_y, lq_tried = None, True
        t_qp_wall = 0.0
        t_qp_solver = 0.0
        t_lq = 0.0
        iters = 0
        info = None
        self.timing.sqp_iterations = 1
        self.timing.cut_short = False
        self.timing.qp_overrun_s = overrun = 0.0
        # the merit penalty is monotone within one solve, not across sampling instants
        self._merit_nu = 1.0
        good_status = None
        viol_w = None  # the NLP's constraint violation at w, once known
        last_iter_s = 0.0
        # an SQP iteration's work after its QP (line search, next linearisation); the first
        # iteration's estimate is replaced by the measured one
        post_qp_s = SQP_POST_QP_S if n_iter > 1 else 0.0
        for it in range(n_iter):
            t_it = time.perf_counter_ns()
            if deadline_ns is not None:
                limit = self._qp_time_limit(deadline_ns, reserve_s, post_qp_s, last_iter_s if it > 0 else 0.0)
                if limit is None:
                    self.timing.cut_short = True
                    if good_status is None:
                        info = self._out_of_time()
                    break
                self._deadline_ns = deadline_ns - int((reserve_s + MIN_QP_S) * 1e9)  # for the line search
            resumed = resume_qp and it == 0
            if (it > 0 or not linearized) and not resumed:
                # later SQP iterations: norm curvature with the last QP's multipliers
                self.y_lin = y if (it > 0 or continued) else None
                t_lin = time.perf_counter_ns()
                self._linearize(w)
                self._push()
                self._linearize_s = (time.perf_counter_ns() - t_lin) * 1e-9
            solved = None
            if self.lq is not None and not (resumed or lq_tried):  # (one that iterates gets the time left)
                lq_limit = math.inf if deadline_ns is None else self._qp_time_limit(deadline_ns, reserve_s, post_qp_s)
                solved = self._solve_lq(0.0 if lq_limit is None else lq_limit)
            if self.lq is not None and not resumed:
                t_lq += self.lq.last_s
            if solved is not None:
                info = solved
            elif lq_only:  # (the caller solves otherwise: the iterates so far are not kept)
                info = SolveInfo(error=f"SQP iteration {it + 1}: not solved without the back-end")
                break
            else:  # the back-end solves: the data it has not had yet first
                self._flush_push()
                if deadline_ns is not None and not resumed:  # (the time left after the attempt)
                    limit = self._qp_time_limit(deadline_ns, reserve_s, post_qp_s)
                    if limit is None:
                        self.timing.cut_short = True
                        if good_status is None:
                            info = self._out_of_time()
                        break
                if deadline_ns is not None:
                    self.ws.set_time_limit(limit)
                if not (resumed or (it == 0 and self._continues_solver())):
                    self.ws.warm_start(w, y)
                info = self.ws.solve(budgeted=deadline_ns is not None)
            t_qp_wall += info.wall_time_s
            t_qp_solver += info.solver_time_s
            iters += info.iterations
            if deadline_ns is not None and not (info.lq or info.ipm):  # (the back-end's solves only)
                if info.status == "time_limit":
                    self.timing.cut_short = True
                overrun = max(overrun, info.wall_time_s - limit)
                # a solver stops at its limit after the iteration in progress: plan for one
                # iteration's time (a decaying maximum over the recent solves)
                per_iter = info.wall_time_s / max(info.iterations, 1)
                self._qp_overshoot_s = min(max(0.9 * self._qp_overshoot_s, per_iter), MAX_OVERSHOOT_S)
            if not info.usable:
                if good_status is not None:  # a later SQP iteration failed: keep the accepted iterate w
                    info.error = f"SQP iteration {it + 1} failed ({info.status}); kept iterate {it}"
                    info.usable, info.status = True, good_status
                    y = np.zeros(self.m)  # as after any failure: no duals carried into the next solve
                break
            good_status = info.status
            dw = None if n_iter <= 1 else info.z - w  # (a real-time iteration takes its QP's step)
            if dw is None or float(np.max(np.abs(dw))) < sqp_tol:
                w, y = info.z, info.y
                self.timing.sqp_iterations = it + 1
                break
            t_post = time.perf_counter_ns()
            # (the violation at w is the last search's at its accepted step, if it had one)
            step = self._line_search(w, dw, info.y, info.y_cone, viol_w)
            viol_w = self.accepted_violation
            y_new = info.y if y is None or info.y is None else y + step * (info.y - y)
            w = w + step * dw
            y = y_new
            self.timing.sqp_iterations = it + 1
            if step * float(np.max(np.abs(dw))) < sqp_tol or (until is not None and until(w, it + 1)):
                break
            now = time.perf_counter_ns()
            last_iter_s = (now - t_it) * 1e-9
            post_qp_s = max(post_qp_s if it > 0 else 0.0, (now - t_post) * 1e-9 + self._linearize_s)
        self.y_lin = None
        self._deadline_ns = None
        if info is not None and info.usable:
            self._keep(w, y)
            if w is info.z and not (info.lq or info.ipm):  # the back-end's own solution (or the iterate a
                self._solved_epoch = self.ws.backend.iterate_epoch  # budget took up), full step
        self._set_timing(info, t_qp_wall, t_qp_solver, t_lq, overrun, iters)
        return info

    def _take_lq(self) -> SolveInfo:
        """The :attr:`lq` solver's solution as this problem's real-time iteration: what the
        SQP loop of :meth:`solve_from` does with the QP of its one iteration, solved."""
        info = self.lq.solution()
        self._lq_y = info.y
        self.y_lin = None
        self._keep(info.z, info.y)
        timing = self.timing
        timing.sqp_iterations, timing.cut_short = 1, False
        # (an active-set solution has no QP time or iterations; an interior point's has them)
        self._set_timing(info, info.wall_time_s, info.solver_time_s, self.lq.last_s, 0.0, info.iterations)
        return info

    def _set_timing(
        self, info: SolveInfo | None, qp_wall_s: float, qp_solver_s: float, lq_s: float, overrun_s: float,
        iterations: int,
    ) -> None:  # fmt: skip
        """This instant's :attr:`timing` from a solve's outcome ``info`` (None: no QP ran)."""
        timing = self.timing
        timing.qp_wall_s, timing.qp_solver_s, timing.lq_s = qp_wall_s, qp_solver_s, lq_s
        timing.qp_overrun_s, timing.iterations = overrun_s, iterations
        if info is None:
            timing.status, timing.lq, timing.usable, timing.error = "unsolved", False, False, ""
            timing.ipm = False
        else:
            timing.status, timing.error = info.status, info.error
            timing.lq, timing.usable, timing.ipm = bool(info.lq), bool(info.usable), bool(info.ipm)

    def _qp_time_limit(self, deadline_ns: int, reserve_s: float, post_qp_s: float, need_s: float = 0.0) -> float | None:
        """The time limit of a QP started now under the deadline ``deadline_ns``, ``reserve_s``
        kept after the solve, ``post_qp_s`` for the SQP iteration's work after its QP, one
        iteration's measured overshoot in hand — or ``None`` if less than
        ``max(MIN_QP_S + post_qp_s, need_s)`` is left."""
        left = time_left(deadline_ns, reserve_s)
        if left < max(MIN_QP_S + post_qp_s, need_s):
            return None
        return min(left - post_qp_s - OVERSHOOT_SAFETY * self._qp_overshoot_s, self._qp_limit)

    def _out_of_time(self) -> SolveInfo:
        """The outcome of a solve that had no time for its first QP."""
        return SolveInfo(usable=False, status="time_limit", error="step budget: no time left for a QP")

    def _line_search(
        self,
        w: np.ndarray,
        dw: np.ndarray,
        y_qp: np.ndarray | None,
        y_cone: np.ndarray | None = None,
        viol0: float | None = None,
    ) -> float:
        """Backtracking on the exact L1 merit ``f + ν·viol`` (Armijo, Nocedal & Wright 18.3);
        ``viol0``, if given, is the constraint violation at ``w`` (the last search's at its
        accepted step: an SQP iteration does not evaluate it twice).

        A search the step budget ends (``timing.cut_short``) returns the trial step with the
        lowest merit below ``w``'s among those it evaluated, else 0 (``w`` kept): never a step
        it has not evaluated. Before, it returned the step it was about to try — the full
        step where the deadline fell before the first trial — and on paper-w2 under a 2 ms
        budget that full step (its thrust rows violated by 40, against 0.7 at ``w``) became
        the cold start's iterate in 2 runs of 12, whose closed-loop cost was then +105 %
        against the NLP's instead of −12.5 %."""
        if y_cone is not None and y_cone.size:
            self._merit_nu = max(self._merit_nu, 1.1 * float(np.max(np.abs(y_cone))))
        if y_qp is not None and self.nonlinear_rows.size:
            # only rows that iterates can violate count (linear rows hold along the step)
            self._merit_nu = max(
                self._merit_nu, 1.1 * float(np.max(np.abs(y_qp[self.nonlinear_rows])))
            )
        nu = self._merit_nu
        if viol0 is None:
            viol0 = self.constraint_violation(w)
        phi0 = self.cost(w) + nu * viol0
        slope = float(self.cost_gradient(w) @ dw) - nu * viol0
        step = 1.0
        deadline = self._deadline_ns
        self.accepted_violation = None
        best_step, best_merit, best_viol = 0.0, phi0, viol0
        for _ in range(30):
            if deadline is not None and time.perf_counter_ns() > deadline:
                self.timing.cut_short = True  # the budget ends the search: its best trial, or w
                self.accepted_violation = best_viol
                return best_step
            trial = w + step * dw
            viol = self.constraint_violation(trial)
            merit = self.cost(trial) + nu * viol
            if merit <= phi0 + 1e-4 * step * min(slope, 0.0):
                self.accepted_violation = viol  # the constraint violation at the new iterate
                return step
            if merit < best_merit:
                best_step, best_merit, best_viol = step, merit, viol
            step *= 0.5
        return step

    def kkt_residuals(self, w: np.ndarray, y: np.ndarray, jac: np.ndarray) -> dict[str, float]:
        """KKT residuals of the NLP at ``(w, y)`` given the constraint Jacobian ``jac``
        (m, n) (the caller computes it, e.g. by finite differences, for an
        independent check). Returns stationarity, primal feasibility and
        complementarity (inf-norms)."""
        c, lo, hi = self._nlp_rows(w)
        stat = self.cost_gradient(w) + jac.T @ y
        feas = np.maximum(np.maximum(c - hi, lo - c), 0.0)
        y_up, y_lo = np.maximum(y, 0.0), np.maximum(-y, 0.0)
        gap_up = np.where(np.isfinite(hi), hi - c, 0.0)
        gap_lo = np.where(np.isfinite(lo), c - lo, 0.0)
        comp = np.maximum(np.abs(y_up * gap_up), np.abs(y_lo * gap_lo))
        return {
            "stationarity": float(np.max(np.abs(stat))),
            "primal": float(np.max(feas)) if feas.size else 0.0,
            "complementarity": float(np.max(comp)) if comp.size else 0.0,
        }
