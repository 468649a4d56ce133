"""Any solver of ``qpsolvers`` behind the QPBackend interface (stateless path).

This back-end is a **per-call (stateless) path**: qpsolvers has no workspace,
so every :meth:`~QPBackend.solve` assembles a ``qpsolvers.Problem``
(``P`` full symmetric, ``A z = b`` for the equality rows, ``G z <= h`` for the
one- and two-sided rows) from the numbers held here and calls
``qpsolvers.solve_problem``; the solver redoes its setup and factorisation
each time.  The index maps are built once at setup, but matrices *are*
constructed in ``solve`` (``stateful = False``).  Use it for comparisons and
as a fallback, not in the hot path.

Settings map (``QPSettings`` -> solver keyword), from qpsolvers' documented
solver keywords:

============ ========================== ============ ==================
solver       tolerances                 iteration cap time limit
============ ========================== ============ ==================
proxqp       eps_abs, eps_rel           max_iter      **not honoured**
piqp         eps_abs, eps_rel           max_iter      **not honoured**
osqp         eps_abs, eps_rel           max_iter      time_limit
clarabel     tol_gap_abs/rel, tol_feas  max_iter      time_limit
daqp         primal_tol                 iter_limit    time_limit
highs        primal/dual_feasibility_   --            time_limit
             tolerance
scs          eps_abs, eps_rel           max_iters     time_limit_secs
ecos         abstol, reltol, feastol    max_iters     **not honoured**
qpalm        eps_abs, eps_rel           max_iter      **not honoured**
cvxopt       abstol, reltol, feastol    maxiters      **not honoured**
hpipm        tol_stat, tol_eq, tol_ineq iter_max      **not honoured**
quadprog     --                         --            **not honoured**
others       --                         --            **not honoured**
============ ========================== ============ ==================

Status: from the solver's own status where qpsolvers passes it in
``Solution.extras`` (osqp, clarabel, proxqp, piqp); otherwise (daqp,
quadprog, highs, ...) a failed solve is classified by
:func:`solvers._diagnose.classify_failure` (HiGHS LPs: infeasible ->
PRIMAL_INFEASIBLE, unbounded along a recession direction -> DUAL_INFEASIBLE,
else NUMERICAL_ERROR).  Such solvers therefore never report MAX_ITER or
TIME_LIMIT.  Solver exceptions become NUMERICAL_ERROR.

``warm_start(z)`` is kept and passed as ``initvals`` (solvers that ignore it:
daqp, piqp, quadprog, clarabel); ``y`` is ignored.  ``solve_time_s`` is
qpsolvers' timing of the solver call (including the solver's own setup).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp

from solvers._diagnose import classify_failure
from solvers._layout import ConeForm, SymmetricPattern
from solvers.base import QPBackend, QPResult, QPSettings, QPStatus, SOCBlocks

__all__ = ["QpsolversBackend", "solver_kwargs"]


def solver_kwargs(solver: str, s: QPSettings) -> dict[str, Any]:
    """Map :class:`QPSettings` onto ``solver``'s own keywords (see module table)."""
    tl = s.time_limit
    kw: dict[str, Any]
    if solver in ("proxqp", "piqp", "qpalm"):
        kw = {"eps_abs": s.eps_abs, "eps_rel": s.eps_rel, "max_iter": s.max_iter}
    elif solver == "osqp":
        kw = {"eps_abs": s.eps_abs, "eps_rel": s.eps_rel, "max_iter": s.max_iter,
              "polishing": False}
        if tl is not None:
            kw["time_limit"] = tl
    elif solver == "clarabel":
        kw = {"tol_gap_abs": s.eps_abs, "tol_gap_rel": s.eps_rel, "tol_feas": s.eps_abs,
              "max_iter": s.max_iter}
        if tl is not None:
            kw["time_limit"] = tl
    elif solver == "daqp":
        kw = {"primal_tol": s.eps_abs, "iter_limit": s.max_iter}
        if tl is not None:
            kw["time_limit"] = tl
    elif solver == "highs":
        kw = {"primal_feasibility_tolerance": s.eps_abs,
              "dual_feasibility_tolerance": s.eps_abs}
        if tl is not None:
            kw["time_limit"] = tl
    elif solver == "scs":
        kw = {"eps_abs": s.eps_abs, "eps_rel": s.eps_rel, "max_iters": s.max_iter}
        if tl is not None:
            kw["time_limit_secs"] = tl
    elif solver == "ecos":
        kw = {"abstol": s.eps_abs, "reltol": s.eps_rel, "feastol": s.eps_abs,
              "max_iters": s.max_iter}
    elif solver == "cvxopt":
        kw = {"abstol": s.eps_abs, "reltol": s.eps_rel, "feastol": s.eps_abs,
              "maxiters": s.max_iter}
    elif solver == "hpipm":
        kw = {"tol_stat": s.eps_abs, "tol_eq": s.eps_abs, "tol_ineq": s.eps_abs,
              "iter_max": s.max_iter}
    else:
        kw = {}
    kw.update(s.options)
    return kw


#: Solvers whose qpsolvers wrapper uses ``initvals``.
_USES_INITVALS = frozenset({"proxqp", "osqp", "qpalm", "scs", "cvxopt", "highs", "hpipm"})


def _decode_osqp(extras: dict[str, Any]) -> tuple[QPStatus, int] | None:
    from solvers.osqp_ import osqp_status

    info = extras.get("info")
    return None if info is None else (osqp_status(info.status_val), int(info.iter))


def _decode_clarabel(extras: dict[str, Any]) -> tuple[QPStatus, int] | None:
    from solvers.clarabel_ import clarabel_status

    status = extras.get("status")
    return None if status is None else (clarabel_status(status), 0)


def _decode_proxqp(extras: dict[str, Any]) -> tuple[QPStatus, int] | None:
    from proxsuite import proxqp

    info = extras.get("info")
    if info is None:
        return None
    out = proxqp.QPSolverOutput
    table = {
        out.PROXQP_SOLVED: QPStatus.SOLVED,
        out.PROXQP_MAX_ITER_REACHED: QPStatus.MAX_ITER,
        out.PROXQP_PRIMAL_INFEASIBLE: QPStatus.PRIMAL_INFEASIBLE,
        out.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: QPStatus.PRIMAL_INFEASIBLE,
        out.PROXQP_DUAL_INFEASIBLE: QPStatus.DUAL_INFEASIBLE,
    }
    return table.get(info.status, QPStatus.NUMERICAL_ERROR), int(info.iter)


def _decode_piqp(extras: dict[str, Any]) -> tuple[QPStatus, int] | None:
    import piqp

    info = extras.get("info")
    if info is None:
        return None
    table = {
        piqp.PIQP_SOLVED: QPStatus.SOLVED,
        piqp.PIQP_MAX_ITER_REACHED: QPStatus.MAX_ITER,
        piqp.PIQP_PRIMAL_INFEASIBLE: QPStatus.PRIMAL_INFEASIBLE,
        piqp.PIQP_DUAL_INFEASIBLE: QPStatus.DUAL_INFEASIBLE,
    }
    return table.get(info.status, QPStatus.NUMERICAL_ERROR), int(info.iter)


def _iterations(extras: dict[str, Any] | None) -> int:
    """Iteration count from generic extras (quadprog: ``iterations[0]``), else 0."""
    value = (extras or {}).get("iterations", 0)
    return int(np.ravel(value)[0]) if np.size(value) else 0


_DECODERS: dict[str, Callable[[dict[str, Any]], tuple[QPStatus, int] | None]] = {
    "osqp": _decode_osqp,
    "clarabel": _decode_clarabel,
    "proxqp": _decode_proxqp,
    "piqp": _decode_piqp,
}


class QpsolversBackend(QPBackend):
    """Stateless back-end over ``qpsolvers.solve_problem`` (one conversion per solve).

    Parameters
    ----------
    solver_name : str
        A name in ``qpsolvers.available_solvers`` (e.g. ``"proxqp"``, ``"daqp"``).
    settings : QPSettings, optional
    sparse : bool, optional
        Pass sparse matrices (default: when the solver is in
        ``qpsolvers.sparse_solvers`` and not in ``qpsolvers.dense_solvers``).
    **overrides
        QPSettings fields or solver keywords (into ``options``).
    """

    name = "qpsolvers"
    supports_cones = False
    stateful = False

    def __init__(
        self,
        solver_name: str,
        settings: QPSettings | None = None,
        *,
        sparse: bool | None = None,
        **overrides: Any,
    ) -> None:
        import qpsolvers

        if solver_name not in qpsolvers.available_solvers:
            raise ValueError(
                f"qpsolvers solver {solver_name!r} is not available; available: "
                f"{sorted(qpsolvers.available_solvers)}"
            )
        super().__init__(settings, **overrides)
        self.solver_name = solver_name
        self.name = f"qpsolvers:{solver_name}"  # type: ignore[misc]
        if sparse is None:
            sparse = (solver_name in qpsolvers.sparse_solvers
                      and solver_name not in qpsolvers.dense_solvers)
        self.sparse = bool(sparse)
        self._kwargs = solver_kwargs(solver_name, self.settings)

    def _setup(
        self,
        P: sp.csc_matrix | sp.csc_array,
        q: np.ndarray,
        A: sp.csc_matrix | sp.csc_array,
        cones: SOCBlocks | None,
    ) -> None:
        self._sym = SymmetricPattern.from_upper(P)
        self._form = ConeForm(self._layout, A, None)
        self._P_data = np.array(P.data, dtype=float)
        self._A_data = np.array(A.data, dtype=float)
        self._q = np.array(q, dtype=float)
        self._lug = np.zeros(2 * self._m)
        self._initvals: np.ndarray | None = None

    def _update(
        self,
        q: np.ndarray | None,
        bounds: bool,
        P_data: np.ndarray | None,
        A_data: np.ndarray | None,
        cone_data: np.ndarray | None,
        cone_offset: np.ndarray | None,
    ) -> None:
        if q is not None:
            np.copyto(self._q, q)
        if P_data is not None:
            np.copyto(self._P_data, P_data)
        if A_data is not None:
            np.copyto(self._A_data, A_data)

    def _warm_start(self, z: np.ndarray | None, y: np.ndarray | None) -> None:
        """Keep ``z`` as ``initvals`` for the next solve; ``y`` is ignored."""
        if z is not None:
            self._initvals = z.copy()

    def _problem_data(self) -> tuple[Any, ...]:
        """Per-call ``(P, A_eq, b_eq, G, h)`` in the solver's preferred format."""
        form = self._form
        m = self._m
        self._lug[:m] = self._l
        self._lug[m:] = self._u
        b = form.fill_b(self._lug, np.empty(form.rows))
        data = form.stack.fill(self._A_data, np.empty(form.stack.nnz))
        if self.sparse:
            P = self._sym.matrix(self._P_data)
            C = form.stack.matrix(data)
        else:
            P = self._sym.dense(self._P_data)
            C = form.stack.dense(data)
        e = form.n_zero
        A_eq = C[:e] if e else None
        G = C[e:] if form.n_nonneg else None
        return P, A_eq, (b[:e] if e else None), G, (b[e:] if form.n_nonneg else None)

    def _solve(self) -> QPResult:
        import qpsolvers

        P, A_eq, b_eq, G, h = self._problem_data()
        q = self._q.copy()
        problem = qpsolvers.Problem(P, q, G, h, A_eq, b_eq)
        initvals = self._initvals if self.solver_name in _USES_INITVALS else None
        t0 = self._clock()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sol = qpsolvers.solve_problem(
                    problem, self.solver_name, initvals=initvals,
                    verbose=self.settings.verbose, **self._kwargs,
                )
        except Exception:
            wall = self._clock() - t0
            status = classify_failure(P, q, A_eq, b_eq, G, h)
            return self._result(
                np.full(self._n, np.nan), np.full(self._m, np.nan), None,
                status, 0, wall * 1e-9, wall, np.nan,
            )
        wall = self._clock() - t0
        return self._map_solution(sol, P, q, A_eq, b_eq, G, h, wall)

    def _map_solution(
        self, sol: Any, P: Any, q: np.ndarray, A_eq: Any, b_eq: Any, G: Any, h: Any, wall: int
    ) -> QPResult:
        decoder = _DECODERS.get(self.solver_name)
        decoded = decoder(sol.extras or {}) if decoder is not None else None
        iterations = decoded[1] if decoded is not None else _iterations(sol.extras)
        if sol.found:
            status = decoded[0] if decoded is not None else QPStatus.SOLVED
        elif decoded is not None and decoded[0] is not QPStatus.SOLVED:
            status = decoded[0]
        else:
            status = classify_failure(P, q, A_eq, b_eq, G, h)
        n, form = self._n, self._form
        z = np.full(n, np.nan) if sol.x is None else np.array(sol.x, dtype=float)
        y_eq = np.zeros(form.n_zero) if sol.y is None or np.size(sol.y) != form.n_zero else sol.y
        z_in = (np.zeros(form.n_nonneg) if sol.z is None or np.size(sol.z) != form.n_nonneg
                else sol.z)
        y = form.row_duals(np.concatenate([np.asarray(y_eq, float), np.asarray(z_in, float)]))
        if np.all(np.isfinite(z)):
            Pz = P @ z
            objective = float(0.5 * z @ Pz + q @ z)
        else:
            objective = np.nan
        solve_time = float(sol.solve_time) if sol.solve_time is not None else wall * 1e-9
        return self._result(z, y, None, status, iterations, solve_time, wall, objective)
