"""The QP of a shooting problem solved without the back-end while few inequalities are active.

:class:`ActiveSetLQ` holds, for one :class:`~sqp_tube.ocp.problem.ShootingProblem`, the
index maps from its QP's data arrays to the stages of an LQ problem (states, inputs, their
Hessian blocks, the dynamics rows, the other rows by row) and calls the compiled
:func:`sqp_tube.kernels.lq.active_set_lq`: one Riccati recursion on the initial-state and
dynamics rows, every other variable (the exact-penalty slacks) at zero, and a small active
set of the other rows added and dropped one at a time. Where that ends in a solution that
meets the QP's KKT conditions, it is the QP's optimum and the back-end is neither updated
nor called; otherwise the caller solves the QP with its back-end as before. A QP with
second-order cones is solved here only where the solution meets all of them (checked on the
QP's own cone data by :func:`sqp_tube.kernels.lq.soc_excess`): an active cone is the
back-end's.

Problem 1 uses it (``TubeMPCConfig.p1_lq_solve``): its nominal state decays towards the
reference, so that after the approach its QPs have no active inequality, and in the approach
only a few (thrust rows at their limits, the terminal set's cut).
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.sparse as sp

from sqp_tube.kernels import lq as _klq
from sqp_tube.ocp.qp import QPWorkspace, SolveInfo

__all__ = ["ActiveSetLQ", "ROW_TOL", "MAX_ACTIVE", "MAX_CHANGES", "AT_BOUND", "MIN_NORM_ITERATIONS"]

#: How far (absolute, in the rows' own units) a row of the LQ solution may lie outside its
#: bounds for the solution to count as the QP's: the dynamics rows hold to rounding, and an
#: inequality row this close to its bound is met to within 1e-9 (OSQP's own tolerance at
#: the settings of this package is 1e-5).
ROW_TOL = 1e-9
#: The most rows the active set may hold (the approach of the paper's scenarios has up to 8
#: after the first step; the first Problem 2 of paper-w1, from the cold guess, 22–24).
MAX_ACTIVE = 48
#: The most additions and removals of rows in one solve before the back-end takes over.
MAX_CHANGES = 40
#: How close (absolute) to a bound a last-stage row must be for the least-norm multipliers
#: to give it a share (``min_norm_last_stage``): as :data:`ROW_TOL`.
AT_BOUND = ROW_TOL
#: The most active-set iterations of the least-norm multipliers (the paper's scenarios: 25).
MIN_NORM_ITERATIONS = 100


def _csc_position(pattern: sp.csc_matrix, row: int, col: int) -> int:
    """Position of entry ``(row, col)`` in the data of the CSC ``pattern``, −1 if absent."""
    lo, hi = pattern.indptr[col], pattern.indptr[col + 1]
    hits = np.flatnonzero(pattern.indices[lo:hi] == row)
    return int(lo + hits[0]) if hits.size else -1


def _rows_on(A_csr: sp.csr_matrix, variables: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """Mask of the rows of ``A_csr`` with an entry on ``variables`` and none on another
    variable, the ``fixed`` ones aside."""
    inside, is_fixed = set(variables.tolist()), set(fixed.tolist())
    out = np.zeros(A_csr.shape[0], dtype=bool)
    for r in range(A_csr.shape[0]):
        cols = {c for c in A_csr.indices[A_csr.indptr[r] : A_csr.indptr[r + 1]].tolist() if c not in is_fixed}
        out[r] = bool(cols) and cols <= inside
    return out


def _upper_positions(pattern: sp.csc_matrix, idx: np.ndarray) -> np.ndarray:
    """``(n, n)`` positions of the block ``idx × idx`` of the upper-triangle ``pattern``."""
    n = idx.size
    pos = np.full((n, n), -1, dtype=np.int64)
    for i in range(n):
        for j in range(n):
            a, b = sorted((int(idx[i]), int(idx[j])))
            pos[i, j] = _csc_position(pattern, a, b)
    return pos


class ActiveSetLQ:
    """The Riccati and active-set solve of one shooting problem's QP (module docstring).

    Parameters
    ----------
    ws : QPWorkspace
        The problem's QP data (frozen patterns).
    states : ndarray of int, shape (N+1, nx)
        State variables ``Z_k``; ``Z_0`` is fixed by ``init_rows``.
    inputs : ndarray of int, shape (N, nu)
        Input variables ``V_k``.
    dyn_rows : ndarray of int, shape (N, nx)
        The rows ``Z_{k+1} − A_k Z_k − B_k V_k = c_k``.
    init_rows : ndarray of int, shape (nx,)
        The rows ``Z_0 = z_0``.
    fixed : ndarray of int
        Every other variable (held at zero: slacks whose only bound is ``s ≥ 0``).
    fixed_rows : ndarray of int
        The row ``s ≥ 0`` of each of ``fixed``.
    min_norm_last_stage : bool
        Replace the multipliers of the last stage's rows (those whose variables other than
        ``fixed`` are all ``Z_N``) by the least-norm ones with the same gradient on ``Z_N``
        (:func:`sqp_tube.kernels.lq.last_stage_min_norm`): for a QP whose last stage is pinned
        (Problem 2's terminal equality), where they are not unique. They are computed
        after the solve, by :meth:`refine_duals` (the caller's, once the thrust is out).
    row_shift : ndarray of int, optional
        The problem's stage-wise row shift (:attr:`ShootingProblem.row_shift`): with it, the
        solve can be split into :meth:`prepare` (everything that does not read the initial
        state or the stage-0 rows' bounds, with the active set guessed from the last
        solution's, shifted) and :meth:`solve` (the rest: a feedback phase's work).

    Raises
    ------
    ValueError
        If the QP's patterns are not those of such a problem (a Hessian entry coupling two
        stages, a state with an input, or a slack with anything; a dynamics row touching
        other variables than its stage's; a slack row with more than its slack).
    """

    def __init__(
        self,
        ws: QPWorkspace,
        states: np.ndarray,
        inputs: np.ndarray,
        dyn_rows: np.ndarray,
        init_rows: np.ndarray,
        fixed: np.ndarray,
        fixed_rows: np.ndarray,
        min_norm_last_stage: bool = False,
        row_shift: np.ndarray | None = None,
    ) -> None:
        Z, V = np.asarray(states, dtype=np.int64), np.asarray(inputs, dtype=np.int64)
        dyn, init = np.asarray(dyn_rows, dtype=np.int64), np.asarray(init_rows, dtype=np.int64)
        fixed, fixed_rows = np.asarray(fixed, dtype=np.int64).ravel(), np.asarray(fixed_rows, dtype=np.int64).ravel()
        N, nx = dyn.shape
        nu = V.shape[1]
        if Z.shape != (N + 1, nx) or V.shape != (N, nu) or init.shape != (nx,) or fixed.shape != fixed_rows.shape:
            raise ValueError("ActiveSetLQ: states (N+1, nx), inputs (N, nu), dyn_rows (N, nx), init_rows (nx,) "
                             f"and one row per fixed variable expected; got {Z.shape}, {V.shape}, {dyn.shape}, "
                             f"{init.shape}, {fixed.shape} / {fixed_rows.shape}")  # fmt: skip
        n = ws.n
        if np.sort(np.concatenate([Z.ravel(), V.ravel(), fixed])).tolist() != list(range(n)):
            raise ValueError("ActiveSetLQ: states, inputs and fixed variables must be the QP's variables, each once")
        # the stage of every variable: ("Z", k) -> 2k, ("V", k) -> 2k + 1, fixed -> their own
        block = np.empty(n, dtype=np.int64)
        block[Z] = 2 * np.arange(N + 1)[:, None]
        block[V] = 2 * np.arange(N)[:, None] + 1
        block[fixed] = 2 * (N + 1) + np.arange(fixed.size)
        P = ws.P_pattern.tocoo()
        if np.any(block[P.row] != block[P.col]):
            raise ValueError("ActiveSetLQ: the Hessian couples variables of different stages (or a state with an "
                             "input, or a slack with another variable)")  # fmt: skip
        A = ws.A_pattern
        A_csr = A.tocsr()
        for k in range(N):
            allowed = set(Z[k].tolist()) | set(Z[k + 1].tolist()) | set(V[k].tolist())
            for r in dyn[k]:
                cols = A_csr.indices[A_csr.indptr[r] : A_csr.indptr[r + 1]]
                if not set(cols.tolist()) <= allowed:
                    raise ValueError(f"ActiveSetLQ: dynamics row {r} (stage {k}) has entries outside its stage")
        for i, r in enumerate(init):
            if A_csr.indices[A_csr.indptr[r] : A_csr.indptr[r + 1]].tolist() != [Z[0, i]]:
                raise ValueError(f"ActiveSetLQ: initial-state row {r} must have one entry, on Z_0[{i}]")
        for j, r in zip(fixed, fixed_rows, strict=True):
            if A_csr.indices[A_csr.indptr[r] : A_csr.indptr[r + 1]].tolist() != [j]:
                raise ValueError(f"ActiveSetLQ: the row {r} of fixed variable {j} must have one entry, on it")
        pos = lambda r, c: _csc_position(A, int(r), int(c))  # noqa: E731
        self.ws = ws
        # the QP's second-order cones (if any), checked on its own data (G_data, g)
        G = ws.G_pattern
        self._cones = None if G is None else (
            G.indptr.astype(np.int64), G.indices.astype(np.int64),
            np.concatenate([[0], np.cumsum(ws.cone_sizes)]).astype(np.int64), np.zeros(G.shape[0]),
        )  # fmt: skip
        args = (
            A.indptr.astype(np.int64), A.indices.astype(np.int64), Z, V,
            np.stack([_upper_positions(ws.P_pattern, Z[k]) for k in range(N + 1)]),
            np.stack([_upper_positions(ws.P_pattern, V[k]) for k in range(N)]),
            np.array([[[pos(dyn[k, i], Z[k, j]) for j in range(nx)] for i in range(nx)] for k in range(N)]),
            np.array([[[pos(dyn[k, i], V[k, j]) for j in range(nu)] for i in range(nx)] for k in range(N)]),
            np.array([[pos(dyn[k, i], Z[k + 1, i]) for i in range(nx)] for k in range(N)]),
            dyn, init, np.array([pos(init[i], Z[0, i]) for i in range(nx)], dtype=np.int64),
            fixed, fixed_rows, np.array([pos(r, j) for j, r in zip(fixed, fixed_rows, strict=True)], dtype=np.int64),
        )  # fmt: skip
        if np.any(args[8] < 0):  # (entries on Z_k and V_k may be absent: zero coefficients)
            raise ValueError("ActiveSetLQ: a dynamics row lacks its entry on Z_{k+1}")
        # row-wise access to the CSC data, each variable's kind / stage / component, and the
        # rows that may become active (all but the initial-state and dynamics rows)
        order = np.lexsort((np.repeat(np.arange(n), np.diff(A.indptr)), A.indices))
        rows_sorted = A.indices[order]
        rows = (
            np.searchsorted(rows_sorted, np.arange(ws.m + 1)).astype(np.int64), order.astype(np.int64),
            np.repeat(np.arange(n), np.diff(A.indptr))[order].astype(np.int64),
        )  # fmt: skip
        kind, stage, comp = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64)
        kind[Z], stage[Z], comp[Z] = 0, np.arange(N + 1)[:, None], np.arange(nx)[None, :]
        kind[V], stage[V], comp[V] = 1, np.arange(N)[:, None], np.arange(nu)[None, :]
        kind[fixed], stage[fixed], comp[fixed] = 2, np.arange(fixed.size), 0
        variables = (kind, stage, comp)
        candidate = np.ones(ws.m, dtype=np.bool_)
        candidate[dyn.ravel()] = candidate[init] = False
        indptr, indices, *stages = args  # (the kernel's fixed arguments, in its order)
        self._maps = (indptr, indices, *rows, *variables, *stages)  # (kernels.lq.MAP_NDIMS' order)
        self._candidate = candidate
        self._w = np.zeros(n)
        self._y = np.zeros(ws.m)
        self._Aw = np.zeros(ws.m)
        self._work = _klq.lq_work(N, nx, nu, n, fixed.size, MAX_ACTIVE)  # (fwork, iwork)
        views = _klq.lq_views(*self._work)
        self._act, self._side = views[28], views[29]  # (the active rows and sides in them, read here)
        #: the most changes of the active set in one solve (0: only a QP without an active row
        #: is solved here)
        self.max_changes = MAX_CHANGES
        self._y_cone = None if ws.G_pattern is None else np.zeros(ws.G_pattern.shape[0])
        on_last = _rows_on(A_csr, Z[N], fixed)  # (the rows on the last stage's states and slacks only)
        self._min_norm = self._last_stage_rows(on_last & candidate, Z[N], pos) if min_norm_last_stage else None
        self._q_solved = np.zeros(n)  # (the linear term of the last solve, for refine_duals)
        #: the last solve's multipliers are the recursion's; :meth:`refine_duals` is due
        self.duals_pending = False
        # the split solve: the prepared guess of the active set, from the last solution
        self.prepares = row_shift is not None
        self._row_shift = self._guessable = None
        if self.prepares:
            on_first = _rows_on(A_csr, np.concatenate([Z[0], V[0]]), fixed)
            self._row_shift = self._guess_map(np.asarray(row_shift, dtype=np.int64), on_first, on_last)
            # the rows guessed where no last active set is known: no dynamics, initial-state
            # or slack row, none on the first stage's variables (the measurement moves them)
            self._guessable = candidate & ~on_first
            self._guessable[fixed_rows] = False
        self._row_side = np.zeros(ws.m)
        self._guess = np.zeros(MAX_ACTIVE, dtype=np.int64)
        self._guess_side = np.zeros(MAX_ACTIVE)
        self._n_last = 0  # rows of the last solution's active set (the work arrays hold them)
        #: the last solve was this solver's: its active set is the guess
        self._solved_last = False
        self._prepared = False
        self._prepare_s = 0.0
        # the maps in one buffer, as the kernels take them (:func:`sqp_tube.kernels.lq.lq_maps`)
        self._imap = _klq.lq_maps(*self._maps)
        #: the active-set iterations of the last least-norm multipliers (``min_norm_last_stage``;
        #: :data:`sqp_tube.kernels.lq.MIN_NORM_FAILED`: the solve's own multipliers were kept)
        self.last_min_norm = 0
        #: the code of the last attempt (:data:`sqp_tube.kernels.lq.LQ_SOLVED` …), its active
        #: rows and its changes of the active set
        self.last_code, self.last_active, self.last_changes = -1, 0, 0
        #: the wall time (s) of the last attempt, the row check and its preparation (if it had
        #: one: :meth:`prepare`) included
        self.last_s = 0.0

    def _last_stage_rows(self, which: np.ndarray, z_last: np.ndarray, pos) -> tuple:
        """The arguments of :func:`~sqp_tube.kernels.lq.last_stage_min_norm` that do not
        change: the rows ``which`` (the candidate rows on the last stage's states and fixed
        variables only), the positions of their coefficients on those states, the slacks'
        columns and rows."""
        rows = np.flatnonzero(which).astype(np.int64)
        g_pos = np.array([[pos(r, c) for c in z_last] for r in rows], dtype=np.int64).reshape(rows.size, z_last.size)
        m = self._maps  # (a_indptr, a_indices; fixed, fixed_rows, fixed_pos)
        return rows, g_pos, m[0], m[1], *m[18:21], _klq.min_norm_work(z_last.size, rows.size)

    def _cones_met(self) -> bool:
        """The solution meets every second-order cone of the QP (an active cone: not met)."""
        indptr, indices, starts, work = self._cones
        return _klq.soc_excess(indptr, indices, self.ws.G_data, self.ws.g, starts, self._w, work) <= 0.0

    @staticmethod
    def _guess_map(row_shift: np.ndarray, on_first: np.ndarray, on_last: np.ndarray) -> np.ndarray:
        """The row shift for the guessed active set (−1: never guessed): a row on the last
        stage's states (``on_last``) stays there (it was active because that stage is the
        last) and is not shifted into the stage before; a row on the first stage's variables
        alone (``on_first``) is never guessed: the new measurement moves that stage most (and
        with its tube growth at its bound too, Problem 2's ``S_N`` would be pinned, the last
        stage's box rows dependent)."""
        guess = row_shift.copy()
        guess[on_first] = -1
        guess[on_last[row_shift] & (row_shift != np.arange(row_shift.size))] = -1
        return guess

    def prepare(self, q: np.ndarray, shift: bool) -> bool:
        """The solve's preparation for the QP now in the workspace with the linear term ``q``
        (``row_shift`` given): factorisation, the backward pass, the responses of the active
        set guessed from the last solution's (``shift``: one stage on, for the next sampling
        instant's QP). The initial state and stage-0 rows' bounds may change until
        :meth:`solve` (with the same ``q``), nothing else. Returns whether it is prepared (else
        :meth:`solve` does everything).

        Where the last solve was not this solver's (none since :meth:`reset`, the back-end's,
        an exact-cone solve) the guess is the equality rows
        (:func:`sqp_tube.kernels.lq.equality_rows`: Problem 2's terminal rows), which every
        solution has active. After the cold start's exact-cone Problem 2 the next instant's
        feedback phase, from no guess, added 18–20 rows one at a time; the 6 terminal rows
        guessed take 10–11 changes and about 0.1 ms off it (``docs/results/hot-path-limits.md``,
        nineteenth session). The rows at their bounds at the linearisation point guessed
        worse (28 changes on paper-w1), the shifted active set of the first instant's own
        linearised QP hardly better than none (19)."""
        t0 = time.perf_counter_ns()
        ws, work = self.ws, self._work
        act, side = self._act, self._side
        guess, guess_side, n_guess = act, side, self._n_last  # (the same set: lq_prepare reads it first)
        if not self._solved_last:
            guess, guess_side = self._guess, self._guess_side
            n_guess = _klq.equality_rows(ws.l, ws.u, self._guessable, guess, guess_side)
        elif shift:
            guess, guess_side = self._guess, self._guess_side
            n_guess = _klq.shifted_active_set(act, side, n_guess, self._row_shift, self._row_side, guess, guess_side)
        code = _klq.lq_prepare(ws.P_data, q, ws.A_data, ws.l, ws.u, self._imap, guess, guess_side, n_guess, *work)
        self._prepared = code == _klq.LQ_SOLVED
        self._prepare_s = (time.perf_counter_ns() - t0) * 1e-9
        return self._prepared

    def solve(self, q: np.ndarray, time_limit: float = math.inf) -> SolveInfo | None:
        """The QP's optimum from the workspace's current data with the linear term ``q``
        (the workspace's own, or with the linearisation's curvature term added), or
        ``None`` if the active-set solve does not end at it (an active cone, dependent active
        rows, a slack off zero, an active set that does not settle: the back-end must
        solve). The result is a new :class:`SolveInfo` (status ``"solved"``, 0 iterations,
        ``lq`` set) whose arrays are its own. ``time_limit``: not used (a solve is bounded by
        :data:`MAX_CHANGES`)."""
        return self.solution() if self.attempt(q) else None

    def solution(self) -> SolveInfo:
        """The last successful :meth:`attempt`'s solution as a new :class:`SolveInfo` (status
        ``"solved"``, 0 iterations, ``lq`` set) whose arrays are its own."""
        return SolveInfo(
            usable=True, status="solved", z=self._w.copy(), y=self._y.copy(),
            y_cone=None if self._y_cone is None else self._y_cone.copy(), lq=True,
        )  # fmt: skip

    def attempt(self, q: np.ndarray, time_limit: float = math.inf) -> bool:
        """:meth:`solve` without its result object: whether the solve ended at the QP's
        optimum (its solution then in :meth:`solution`). ``time_limit``: not used."""
        t0 = time.perf_counter_ns()
        ws = self.ws
        self.duals_pending = False
        prepare_s = 0.0
        if self._prepared:
            self._prepared = False
            prepare_s = self._prepare_s
            code, self.last_active, self.last_changes = _klq.lq_feedback(
                ws.P_data, q, ws.A_data, ws.l, ws.u, self._imap, self._candidate, ROW_TOL, self.max_changes, True,
                self._w, self._y, self._Aw, *self._work,
            )  # fmt: skip
        else:
            code, self.last_active, self.last_changes = _klq.active_set_lq(
                ws.P_data, q, ws.A_data, ws.l, ws.u, self._imap, self._candidate, ROW_TOL, self.max_changes,
                self._w, self._y, self._Aw, *self._work,
            )  # fmt: skip
        self.last_code = code
        ok = code == _klq.LQ_SOLVED and (self._cones is None or self._cones_met())
        self._n_last = self.last_active if ok else 0
        self._solved_last = ok
        if ok and self._min_norm is not None:
            self._q_solved[:] = q
            self.duals_pending = True
        self.last_s = (time.perf_counter_ns() - t0) * 1e-9 + prepare_s
        return ok

    def refine_duals(self, y: np.ndarray) -> int:
        """The last solve's multipliers ``y`` (its own, or the caller's copy of them) with the
        last stage's replaced by the least-norm ones (``min_norm_last_stage``,
        :func:`sqp_tube.kernels.lq.last_stage_min_norm`), in place, before another solve;
        returns its iterations (:data:`sqp_tube.kernels.lq.MIN_NORM_FAILED`: ``y`` unchanged)."""
        if not self.duals_pending:
            return 0
        self.duals_pending = False
        ws = self.ws
        rows, g_pos, a_indptr, a_indices, fixed, fixed_rows, fixed_pos, work = self._min_norm
        self.last_min_norm = _klq.last_stage_min_norm(
            ws.A_data, self._q_solved, ws.l, ws.u, self._Aw, y, rows, g_pos, a_indptr, a_indices, fixed, fixed_rows,
            fixed_pos, AT_BOUND, MIN_NORM_ITERATIONS, *work,
        )  # fmt: skip
        return self.last_min_norm

    def begin_solve(self) -> None:
        """A solve of the problem begins (:meth:`ShootingProblem.solve_from`): nothing to do
        here (the active set guessed from the last solution carries over)."""

    def reset(self) -> None:
        """Forget the last solution: nothing prepared or pending, and the next preparation's
        guess of the active set is the equality rows (:meth:`prepare`)."""
        self._n_last, self._prepared, self.duals_pending, self._solved_last = 0, False, False, False

    def warm_up(self, q: np.ndarray) -> None:
        """Run every kernel of :meth:`prepare`, :meth:`solve` and :meth:`refine_duals` once on
        the workspace's data (numba compiles them, or loads them from its cache, here and not
        inside a step), then forget the outcome: no guess, nothing prepared or pending."""
        if self.prepares:
            self.prepare(q, shift=True)  # (no last solve: the equality rows' guess)
            self._solved_last = True
            self.prepare(q, shift=True)  # (the last solution's active set, shifted)
        self.solve(q)
        if self._min_norm is not None:
            self.duals_pending = True
            self._q_solved[:] = q
            self.refine_duals(self._y.copy())
        self.reset()
        self.last_code, self.last_active, self.last_changes, self.last_min_norm = -1, 0, 0, 0
