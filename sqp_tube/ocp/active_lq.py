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

import time

import numpy as np
import scipy.sparse as sp

from sqp_tube.kernels import lq as _klq
from sqp_tube.ocp.qp import QPWorkspace, SolveInfo

__all__ = ["ActiveSetLQ", "ROW_TOL", "MAX_ACTIVE", "MAX_CHANGES"]

#: How far (absolute, in the rows' own units) a row of the LQ solution may lie outside its
#: bounds for the solution to count as the QP's: the dynamics rows hold to rounding, and an
#: inequality row this close to its bound is met to within 1e-9 (OSQP's own tolerance at
#: the settings of this package is 1e-5).
ROW_TOL = 1e-9
#: The most rows the active set may hold (the approach of the paper's scenarios has up to 8).
MAX_ACTIVE = 24
#: The most additions and removals of rows in one solve before the back-end takes over.
MAX_CHANGES = 40


def _csc_position(pattern: sp.csc_matrix, row: int, col: int) -> int:
    """Position of entry ``(row, col)`` in the data of the CSC ``pattern``, −1 if absent."""
    lo, hi = pattern.indptr[col], pattern.indptr[col + 1]
    hits = np.flatnonzero(pattern.indices[lo:hi] == row)
    return int(lo + hits[0]) if hits.size else -1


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
        self._maps = (indptr, indices, *rows, *variables, *stages, candidate)
        self._w = np.zeros(n)
        self._y = np.zeros(ws.m)
        self._Aw = np.zeros(ws.m)
        self._work = _klq.lq_work(N, nx, nu, n, fixed.size, MAX_ACTIVE)
        #: the most changes of the active set in one solve (0: only a QP without an active row
        #: is solved here)
        self.max_changes = MAX_CHANGES
        self._y_cone = None if ws.G_pattern is None else np.zeros(ws.G_pattern.shape[0])
        #: the code of the last attempt (:data:`sqp_tube.kernels.lq.LQ_SOLVED` …), its active
        #: rows and its changes of the active set
        self.last_code, self.last_active, self.last_changes = -1, 0, 0
        #: the wall time (s) of the last attempt, the row check included
        self.last_s = 0.0

    def _cones_met(self) -> bool:
        """The solution meets every second-order cone of the QP (an active cone: not met)."""
        indptr, indices, starts, work = self._cones
        return _klq.soc_excess(indptr, indices, self.ws.G_data, self.ws.g, starts, self._w, work) <= 0.0

    def solve(self, q: np.ndarray) -> SolveInfo | None:
        """The QP's optimum from the workspace's current data with the linear term ``q``
        (the workspace's own, or with the linearisation's curvature term added), or
        ``None`` if the active-set solve does not end at it (an active cone, dependent active
        rows, a slack off zero, an active set that does not settle: the back-end must
        solve). The result is a new :class:`SolveInfo` (status ``"solved"``, 0 iterations,
        ``lq`` set) whose arrays are its own."""
        t0 = time.perf_counter_ns()
        ws = self.ws
        code, self.last_active, self.last_changes = _klq.active_set_lq(
            ws.P_data, q, ws.A_data, ws.l, ws.u, *self._maps, ROW_TOL, self.max_changes, self._w, self._y,
            self._Aw, self._work,
        )  # fmt: skip
        self.last_code = code
        ok = code == _klq.LQ_SOLVED and (self._cones is None or self._cones_met())
        self.last_s = (time.perf_counter_ns() - t0) * 1e-9
        if not ok:
            return None
        return SolveInfo(
            usable=True, status="solved", z=self._w.copy(), y=self._y.copy(),
            y_cone=None if self._y_cone is None else self._y_cone.copy(), lq=True,
        )  # fmt: skip
