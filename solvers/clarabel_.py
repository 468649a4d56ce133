"""Clarabel back-end: interior point, exact second-order cones, in-place updates.

The QP is put in Clarabel's conic form ``A_c z + s = b``, ``s in K`` once at
setup (:class:`solvers._layout.ConeForm`): equality rows in a ZeroCone,
one-sided rows as one nonnegative row, two-sided rows as a pair of
nonnegative rows, free rows dropped (so ``b`` has no infinite entry), then the
SOC blocks with ``A_c = -G``, ``b = g``.  Updates go through
``DefaultSolver.update(q=, P=, A=, b=)`` with full data vectors in the frozen
CSC order; this needs ``presolve_enable=False`` and
``input_sparse_dropzeros=False`` (and no chordal decomposition), which this
back-end forces.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp

from solvers._layout import ConeForm
from solvers.base import QPBackend, QPResult, QPStatus, SOCBlocks

__all__ = ["ClarabelBackend", "clarabel_status"]

#: Settings forced so that in-place data updates stay allowed.
UPDATE_SAFE: dict[str, Any] = {
    "presolve_enable": False,
    "chordal_decomposition_enable": False,
    "input_sparse_dropzeros": False,
}

#: MPC defaults (overridable through ``QPSettings.options``). Clarabel equilibrates the
#: data once, at setup, and scales every later ``update`` with those factors: in an SQP
#: they were fitted to the first QP, not to the linearisations that follow. One Ruiz
#: pass instead of Clarabel's 10 keeps the stale factors mild — measured on four
#: scenarios with exact cones: 25–35 % fewer interior-point iterations and a 20 % shorter
#: step, the same closed loop (docs/results/clarabel-equilibration.md). The KKT solves'
#: iterative refinement stops at 1e-9 (Clarabel's default: 1e-13 relative, 1e-12
#: absolute): 12 runs with exact cones (six scenarios, both prediction holds, after
#: ``initialize()``) keep their interior-point iterations and closed-loop cost (to 5
#: digits), thrusts within 0.011 N, and every step median is shorter, by 1–43 % (median
#: 13.5 %); the golden runs stay within their tolerance. At 1e-8 the infeasible
#: second-order-cone test QP is reported a numerical error instead of primal infeasible;
#: at 1e-9 every status test holds.
MPC_DEFAULTS: dict[str, Any] = {
    "equilibrate_max_iter": 1,
    "iterative_refinement_reltol": 1e-9,
    "iterative_refinement_abstol": 1e-9,
}

_STATUS_NAMES: dict[str, QPStatus] = {
    "Solved": QPStatus.SOLVED,
    "AlmostSolved": QPStatus.SOLVED_INACCURATE,
    "PrimalInfeasible": QPStatus.PRIMAL_INFEASIBLE,
    "AlmostPrimalInfeasible": QPStatus.PRIMAL_INFEASIBLE,
    "DualInfeasible": QPStatus.DUAL_INFEASIBLE,
    "AlmostDualInfeasible": QPStatus.DUAL_INFEASIBLE,
    "MaxIterations": QPStatus.MAX_ITER,
    "MaxTime": QPStatus.TIME_LIMIT,
    "NumericalError": QPStatus.NUMERICAL_ERROR,
    "InsufficientProgress": QPStatus.NUMERICAL_ERROR,
    "Unsolved": QPStatus.NUMERICAL_ERROR,
    "CallbackTerminated": QPStatus.NUMERICAL_ERROR,
}
_STATUS: dict[Any, QPStatus] = {}


def clarabel_status(status: Any) -> QPStatus:
    """Map a ``clarabel.SolverStatus`` to :class:`QPStatus` (unknown -> NUMERICAL_ERROR)."""
    if not _STATUS:
        import clarabel

        for name, mapped in _STATUS_NAMES.items():
            member = getattr(clarabel.SolverStatus, name, None)
            if member is not None:
                _STATUS[member] = mapped
    found = _STATUS.get(status)
    if found is None:
        found = _STATUS_NAMES.get(str(status), QPStatus.NUMERICAL_ERROR)
    return found


def _callback_terminated() -> Any:
    import clarabel

    return clarabel.SolverStatus.CallbackTerminated


class _Deadline:
    """Clarabel's termination callback under a per-solve limit: whether our clock is past
    :attr:`ns` (``perf_counter_ns``). A cell of its own, not a bound method of the back-end:
    Clarabel's solver (not seen by Python's collector) holds the callback, and a callback
    that held the back-end made a reference cycle the collector cannot break, so every
    back-end with a limit stayed in memory after its controller was dropped."""

    __slots__ = ("ns", "clock")

    def __init__(self, clock: Callable[[], int]) -> None:
        self.ns = 0
        self.clock = clock  # (the back-end's clock, a plain function: no reference to it)

    def __call__(self, info: Any) -> bool:
        return self.clock() > self.ns


class ClarabelBackend(QPBackend):
    """Clarabel back-end (interior point; exact SOC; no warm start).

    Settings map: ``eps_abs`` -> ``tol_gap_abs`` and ``tol_feas``, ``eps_rel``
    -> ``tol_gap_rel``, ``max_iter``, ``time_limit`` (``None`` -> inf),
    ``verbose``; ``options`` set any other Clarabel setting by name, except
    the three update-safety settings, which are forced. Default for MPC:
    ``equilibrate_max_iter=1`` (see :data:`MPC_DEFAULTS`).

    ``solve_time_s`` is **measured here**, not taken from Clarabel:
    ``perf_counter_ns`` around the ``DefaultSolver.solve()`` call (so it equals
    ``wall_time_s``; the bench's "solver share" then shows the overhead of
    update and result mapping).  Clarabel 0.11's own ``solve_time`` is the
    total of its timers: the one-off setup time plus a "post-process" timer
    that accumulates over all solves plus this solve, so it exceeds the time
    of the solve and drifts upwards over a run.  The raw value is kept in
    :attr:`reported_solve_time_s` for comparison.

    ``warm_start`` is a no-op: Clarabel has no warm start (interior point).
    """

    name = "clarabel"
    supports_cones = True
    stateful = True
    supports_time_limit = True
    #: Clarabel checks the settings' time limit itself (False once :meth:`set_time_limit`
    #: hands the limit to our clock: the solver is then rebuilt without one)
    _native_limit = True

    def _check_options(self) -> None:
        import clarabel

        from solvers.options import check_against

        check_against(clarabel.DefaultSettings(), self.settings.options, "Clarabel")

    def _settings(self) -> Any:
        import clarabel

        s = self.settings
        st = clarabel.DefaultSettings()
        values: dict[str, Any] = {
            "verbose": bool(s.verbose),
            "max_iter": int(s.max_iter),
            "time_limit": float("inf") if s.time_limit is None or not self._native_limit else float(s.time_limit),
            "tol_gap_abs": s.eps_abs,
            "tol_gap_rel": s.eps_rel,
            "tol_feas": s.eps_abs,
        }
        values.update(MPC_DEFAULTS)
        values.update(s.options)
        values.update(UPDATE_SAFE)
        for key, value in values.items():
            if not hasattr(st, key):
                raise ValueError(f"unknown Clarabel setting {key!r} in options")
            setattr(st, key, value)
        return st

    def _setup(
        self,
        P: sp.csc_matrix | sp.csc_array,
        q: np.ndarray,
        A: sp.csc_matrix | sp.csc_array,
        cones: SOCBlocks | None,
    ) -> None:
        import clarabel

        G = None if cones is None else cones.G
        form = ConeForm(self._layout, A, G)
        self._form = form
        self._q = np.array(q, dtype=float)
        self._P_data = np.array(P.data, dtype=float)
        # concatenated source data of the stacked matrix: [A.data, G.data]
        self._src = np.zeros(A.nnz + self._G_nnz)
        self._src[: A.nnz] = A.data
        if cones is not None:
            self._src[A.nnz :] = cones.G.data
        self._Ac_data = form.stack.fill(self._src, np.empty(form.stack.nnz))
        # concatenated bound sources: [l, u, g]
        self._lug = np.zeros(2 * self._m + self._k)
        self._b = np.empty(form.rows)
        self._write_lug_bounds()
        if cones is not None:
            self._lug[2 * self._m :] = cones.g
        form.fill_b(self._lug, self._b)
        cone_list = []
        if form.n_zero:
            cone_list.append(clarabel.ZeroConeT(form.n_zero))
        if form.n_nonneg:
            cone_list.append(clarabel.NonnegativeConeT(form.n_nonneg))
        if cones is not None:
            cone_list.extend(clarabel.SecondOrderConeT(s) for s in cones.sizes)
        # Kept for rebuilding the solver without building new sparse matrices (see _solve).
        self._P_own = sp.csc_matrix((self._P_data.copy(), P.indices, P.indptr), shape=P.shape)
        self._A_own = form.stack.matrix(self._Ac_data.copy())
        self._cone_list = cone_list
        self._deadline = _Deadline(self._clock)
        self._build_solver()
        if not self._solver.is_data_update_allowed():
            raise RuntimeError("Clarabel refuses data updates with these settings")
        self.reported_solve_time_s = float("nan")
        self.rebuilds = 0
        self._limit_ns: int | None = None  # per-solve limit of set_time_limit (None: settings')

    def _build_solver(self) -> None:
        import clarabel

        np.copyto(self._P_own.data, self._P_data)
        np.copyto(self._A_own.data, self._Ac_data)
        self._drift0: float | None = None
        try:
            self._solver = clarabel.DefaultSolver(
                self._P_own, self._q, self._A_own, self._b, self._cone_list, self._settings()
            )
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # pyo3 panics derive from BaseException
            raise ValueError(f"Clarabel setup failed: {exc!r}") from exc
        if getattr(self, "_limit_ns", None) is not None:  # a rebuilt solver keeps the limit
            self._solver.set_termination_callback(self._deadline)

    def _refresh_timer_if_drifted(self, drift_s: float) -> None:
        """Clarabel 0.11 checks ``time_limit`` against a timer that accumulates over
        all solves of one solver object (about 1 µs per solve): after ~50 000 solves a
        50 ms limit is used up before a solve starts and every solve reports
        ``time_limit``. When the accumulated part exceeds 10 % of the limit, the
        solver is rebuilt from the current data (the CSC matrices are reused; about
        one setup every few thousand solves)."""
        limit = self.settings.time_limit
        if limit is None or not self._native_limit:  # no native limit to run out
            return
        if self._drift0 is None:  # first solve of this solver object: the setup time's share
            self._drift0 = drift_s
        elif drift_s - self._drift0 > 0.1 * limit:
            self._build_solver()
            self.rebuilds += 1

    def _write_lug_bounds(self) -> None:
        m = self._m
        self._lug[:m] = self._l
        self._lug[m : 2 * m] = self._u

    def _update(
        self,
        q: np.ndarray | None,
        bounds: bool,
        P_data: np.ndarray | None,
        A_data: np.ndarray | None,
        cone_data: np.ndarray | None,
        cone_offset: np.ndarray | None,
    ) -> None:
        # Clarabel's Python binding reads a data vector element by element through the
        # sequence protocol: from a NumPy array that makes a NumPy scalar per entry (about
        # 60 ns each), from a list it reads the Python floats (about 35 ns, the ``tolist``
        # included and timed as the update): Problem 2's full update (P, q, A, b: 1 302
        # entries) takes 44 instead of 83 µs, with the same values
        # (docs/results/hot-path-limits.md, tenth session).
        data: dict[str, np.ndarray] = {}
        if q is not None:
            np.copyto(self._q, q)
            data["q"] = self._q
        if P_data is not None:
            np.copyto(self._P_data, P_data)
            data["P"] = self._P_data
        if A_data is not None or cone_data is not None:
            if A_data is not None:
                self._src[: self._A_nnz] = A_data
            if cone_data is not None:
                self._src[self._A_nnz :] = cone_data
            self._form.stack.fill(self._src, self._Ac_data)
            data["A"] = self._Ac_data
        if bounds or cone_offset is not None:
            if bounds:
                self._write_lug_bounds()
            if cone_offset is not None:
                self._lug[2 * self._m :] = cone_offset
            self._form.fill_b(self._lug, self._b)
            data["b"] = self._b
        if data:
            t0 = time.perf_counter_ns()
            self._solver.update(**{key: values.tolist() for key, values in data.items()})
            self.update_wall_s += (time.perf_counter_ns() - t0) * 1e-9

    def _set_time_limit(self, seconds: float | None) -> None:
        """Per-solve limit through Clarabel's termination callback, checked against our own
        clock at every interior-point iteration (Clarabel's own ``time_limit`` is checked
        against a timer that accumulates over solves; see :meth:`_refresh_timer_if_drifted`)."""
        if seconds is None:
            if self._limit_ns is not None:  # back to Clarabel's own limit
                self._limit_ns = None
                self._native_limit = True
                self._build_solver()
            return
        if self._limit_ns is None:
            # our clock from now on: Clarabel's own (drifting) limit is switched off, once
            self._native_limit = False
            self._build_solver()
            self._solver.set_termination_callback(self._deadline)
        self._limit_ns = max(int(min(seconds, 1e9) * 1e9), 0)

    def _warm_start(self, z: np.ndarray | None, y: np.ndarray | None) -> None:
        """No-op: Clarabel cannot warm start."""

    def _solve(self) -> QPResult:
        t0 = self._clock()
        if self._limit_ns is not None:
            self._deadline.ns = t0 + self._limit_ns
        try:
            sol = self._solver.solve()
        except BaseException as exc:  # pyo3 panics derive from BaseException
            if isinstance(exc, KeyboardInterrupt | SystemExit):
                raise
            wall = self._clock() - t0
            return self._result(
                np.full(self._n, np.nan), np.full(self._m, np.nan),
                None if self._k == 0 else np.full(self._k, np.nan),
                QPStatus.NUMERICAL_ERROR, 0, 0.0, wall, np.nan,
            )
        wall = self._clock() - t0
        self.reported_solve_time_s = float(sol.solve_time)
        self._refresh_timer_if_drifted(self.reported_solve_time_s - wall * 1e-9)
        form = self._form
        z = np.asarray(sol.x, dtype=float)
        d = np.asarray(sol.z, dtype=float)
        y = form.row_duals(d[: form.n_linear])
        y_cone = d[form.n_linear :].copy() if self._k else None
        status = clarabel_status(sol.status)
        if self._limit_ns is not None and str(sol.status) == str(_callback_terminated()):
            status = QPStatus.TIME_LIMIT  # our deadline stopped it
        return self._result(
            z, y, y_cone, status, sol.iterations,
            wall * 1e-9, wall,
            sol.obj_val,
        )
