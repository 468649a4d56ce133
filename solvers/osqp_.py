"""OSQP (>= 1.0) back-end: native stateful API, warm-started ADMM.

One ``osqp.OSQP`` workspace per back-end, built at :meth:`~QPBackend.setup`;
each step pushes numbers with ``OSQP.update(q=, l=, u=, Px=, Ax=)`` and solves
with ``solve(raise_error=False)``.  No re-setup per step.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from solvers.base import USABLE_STATUSES, QPBackend, QPResult, QPStatus, SOCBlocks, all_finite, both_finite

__all__ = ["OSQPBackend", "osqp_status"]

#: Deterministic MPC defaults (overridable through ``QPSettings.options``).
#:
#: ``scaling=3`` (OSQP's default is 10 Ruiz passes): OSQP re-runs its equilibration on
#: every matrix update, i.e. on every SQP linearisation, and 3 passes condition the tube
#: MPC's QPs about as well — measured on all six scenarios and both prediction holds, 300
#: steps each: Problem 2 needs 4–38 % fewer ADMM iterations on 10 of the 12 runs (78.6 →
#: 50.4 on paper-w2), up to 29 % more on the other two, and each ``update_data_mat``
#: costs about half (docs/results/osqp-scaling.md).
MPC_DEFAULTS: dict[str, Any] = {
    "adaptive_rho_interval": 25,
    "check_termination": 5,
    "polishing": False,
    "warm_starting": True,
    "scaling": 3,
}


def _status_table() -> dict[int, QPStatus]:
    from osqp import SolverStatus as S

    return {
        S.OSQP_SOLVED: QPStatus.SOLVED,
        S.OSQP_SOLVED_INACCURATE: QPStatus.SOLVED_INACCURATE,
        S.OSQP_PRIMAL_INFEASIBLE: QPStatus.PRIMAL_INFEASIBLE,
        S.OSQP_PRIMAL_INFEASIBLE_INACCURATE: QPStatus.PRIMAL_INFEASIBLE,
        S.OSQP_DUAL_INFEASIBLE: QPStatus.DUAL_INFEASIBLE,
        S.OSQP_DUAL_INFEASIBLE_INACCURATE: QPStatus.DUAL_INFEASIBLE,
        S.OSQP_MAX_ITER_REACHED: QPStatus.MAX_ITER,
        S.OSQP_TIME_LIMIT_REACHED: QPStatus.TIME_LIMIT,
        S.OSQP_NON_CVX: QPStatus.NUMERICAL_ERROR,  # P not PSD: no usable answer
        S.OSQP_SIGINT: QPStatus.NUMERICAL_ERROR,  # interrupted
        S.OSQP_UNSOLVED: QPStatus.NUMERICAL_ERROR,
    }


_STATUS: dict[int, QPStatus] = {}


def osqp_status(status_val: int) -> QPStatus:
    """Map an OSQP 1.x ``info.status_val`` to :class:`QPStatus`.

    The inaccurate infeasibility certificates map to the plain infeasible
    statuses, non-convex / interrupted / unsolved to NUMERICAL_ERROR.
    """
    if not _STATUS:
        _STATUS.update(_status_table())
    return _STATUS.get(int(status_val), QPStatus.NUMERICAL_ERROR)


class OSQPBackend(QPBackend):
    """OSQP 1.x back-end (ADMM; warm starts; no cones).

    Settings map: ``eps_abs``, ``eps_rel``, ``max_iter``, ``verbose`` as is;
    ``time_limit`` to OSQP's ``time_limit`` (``None`` leaves OSQP's default 1e10 s:
    OSQP 1.x rejects 0 at setup, unlike 0.6 where 0 meant "no limit").
    Defaults for MPC determinism and speed: ``adaptive_rho_interval=25``,
    ``check_termination=5``, ``polishing=False``, ``warm_starting=True``,
    ``scaling=3`` (see :data:`MPC_DEFAULTS`);
    ``options`` override them (any OSQP setting name).

    ``solve_time_s`` is OSQP's ``info.solve_time`` (+ ``polish_time``), the
    time of this solve only (setup/update times excluded).  Note that OSQP's
    time limit counts the setup (first solve) or update time as well.

    ``warm_start(z, y)`` passes both to OSQP; with ``warm_starting=True`` OSQP
    also starts each solve from the previous solution by itself (x, z and y, through data
    updates: :attr:`~solvers.base.QPBackend.continues_from_last`).

    An update OSQP rejects (``update_data_vec``: bounds with ``l > u`` once clipped at
    ±OSQP_INFTY; ``update_data_mat``: a KKT matrix it cannot factorise) leaves it with its
    old data, and OSQP would solve those and report SOLVED: the solves after it return
    NUMERICAL_ERROR without a solution until an update of the rejected parts is taken.

    ``rho_restore`` (attribute, default False): with adaptive ρ, a solve that changed ρ
    leaves it changed, and every later solve starts from where that one ended — the
    history of the run. With ``rho_restore`` ρ is set back to its setting before the next
    matrix update (:meth:`update` with ``P_data`` or ``A_data``, which refactorises the KKT
    matrix anyway; the iterate is kept), so that ρ adapts within a hard QP and each
    linearisation's QP starts from the same ρ.
    """

    name = "osqp"
    supports_cones = False
    stateful = True
    supports_time_limit = True
    #: Set ρ back to its setting before the next matrix update after a solve that changed it.
    rho_restore: bool = False

    def _check_options(self) -> None:
        from osqp.ext_builtin import OSQPSettings

        from solvers.options import check_against

        check_against(OSQPSettings(), self.settings.options, "OSQP")

    def _solver_settings(self) -> dict[str, Any]:
        s = self.settings
        opts: dict[str, Any] = dict(MPC_DEFAULTS)
        opts.update(
            eps_abs=s.eps_abs,
            eps_rel=s.eps_rel,
            max_iter=int(s.max_iter),
            verbose=bool(s.verbose),
        )
        if s.time_limit is not None:
            opts["time_limit"] = float(s.time_limit)
        opts.update(s.options)
        return opts

    def _setup(
        self,
        P: sp.csc_matrix | sp.csc_array,
        q: np.ndarray,
        A: sp.csc_matrix | sp.csc_array,
        cones: SOCBlocks | None,
    ) -> None:
        import osqp

        # Private copies: OSQP's wrapper caches P/A and rebinds their ``.data``
        # to the arrays passed on update, which must not be the caller's.
        self._Px = np.array(P.data, dtype=float)
        self._Ax = np.array(A.data, dtype=float)
        self._q = np.array(q, dtype=float)
        P_own = sp.csc_matrix((self._Px.copy(), P.indices.copy(), P.indptr.copy()), shape=P.shape)
        A_own = sp.csc_matrix((self._Ax.copy(), A.indices.copy(), A.indptr.copy()), shape=A.shape)
        self._solver = osqp.OSQP()
        opts = self._solver_settings()
        # (warm_starting: each solve starts from the last one's x, z, y unless warm-started)
        self.continues_from_last = bool(opts.get("warm_starting", True))
        try:
            self._solver.setup(P_own, self._q, A_own, self._l, self._u, **opts)
        except (ValueError, osqp.OSQPException) as exc:
            raise ValueError(f"OSQP setup failed: {exc!r}") from exc
        # The extension's solver object, called directly per step: the Python wrapper's
        # update() and solve() clip, copy and build namespaces on every call.
        self._ext = self._solver._solver
        self._stale: set[str] = set()  # parts of the data OSQP rejected on update (_mark_stale)
        self._infinity = float(self._solver.constant("OSQP_INFTY"))
        self._l_osqp = np.clip(self._l, -self._infinity, self._infinity)
        self._osqp_settings = self._solver.settings
        self._time_limit = self._osqp_settings.time_limit
        self._u_osqp = np.clip(self._u, -self._infinity, self._infinity)
        self._rho0 = float(self._ext.get_settings().rho)  # (adaptive ρ changes it: reset())
        self._rho_moved = False  # a solve changed ρ since (rho_restore)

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
            self._q[:] = q
        if bounds:  # OSQP takes ±OSQP_INFTY, not ±inf (l is never +inf, u never −inf)
            np.maximum(self._l, -self._infinity, out=self._l_osqp)
            np.minimum(self._u, self._infinity, out=self._u_osqp)
        clock = time.perf_counter_ns
        if q is not None or bounds:
            t0 = clock()
            failed = self._ext.update_data_vec(
                q=None if q is None else self._q,
                l=self._l_osqp if bounds else None,
                u=self._u_osqp if bounds else None,
            )
            self.update_wall_s += (clock() - t0) * 1e-9
            self._mark_stale(failed, ("q", q is not None), ("bounds", bounds))
        if P_data is not None or A_data is not None:
            if self._rho_moved:  # (rho_restore: the last solve adapted ρ)
                self._rho_moved = False
                self._ext.update_rho(self._rho0)
            if P_data is not None:
                self._Px[:] = P_data
            if A_data is not None:
                self._Ax[:] = A_data
            t0 = clock()
            failed = self._ext.update_data_mat(
                P_x=None if P_data is None else self._Px, P_i=None,
                A_x=None if A_data is None else self._Ax, A_i=None,
            )  # fmt: skip
            self.update_wall_s += (clock() - t0) * 1e-9
            self._mark_stale(failed, ("P", P_data is not None), ("A", A_data is not None))

    def _mark_stale(self, failed: int, *parts: tuple[str, bool]) -> None:
        """After an update call (``failed``: its exit code): the parts it carried are stale
        if OSQP rejected it, else up to date again. OSQP rejects an update it cannot take
        (bounds with ``l > u`` after the clip at ±OSQP_INFTY, a KKT matrix that is not
        quasi-definite), prints a line and keeps solving with the data it had: a solve on
        stale data must not report a solution of the caller's problem."""
        if not failed and not self._stale:  # (every step: nothing was stale, nothing is)
            return
        for name, carried in parts:
            if carried:
                if failed:
                    self._stale.add(name)
                else:
                    self._stale.discard(name)

    def _set_time_limit(self, seconds: float | None) -> None:
        if seconds is None:  # the settings' limit again
            seconds = self.settings.time_limit
        # OSQP takes a positive limit; 1e10 s is its "none"
        limit = 1e10 if seconds is None or not math.isfinite(seconds) else max(float(seconds), 1e-7)
        if limit != self._time_limit:
            self._time_limit = self._osqp_settings.time_limit = limit
            self._ext.update_settings(self._osqp_settings)

    def _warm_start(self, z: np.ndarray | None, y: np.ndarray | None) -> None:
        self._ext.warm_start(z, y)

    def _reset(self) -> None:
        # ρ back to its setting (a refactorisation), the iterate that warm_starting would
        # start from to zero
        self._ext.update_rho(self._rho0)
        self._rho_moved = False
        self._ext.warm_start(np.zeros(self._n), np.zeros(self._m))

    def _solve(self) -> QPResult:
        ext = self._ext
        t0 = self._clock()
        if self._stale:  # OSQP rejected an update since: its data are not the caller's
            return self._result(
                np.full(self._n, np.nan), np.full(self._m, np.nan), None, QPStatus.NUMERICAL_ERROR, 0, 0.0,
                self._clock() - t0, np.nan,
            )
        try:
            ext.solve()
        except Exception:  # solver failure must not escape the hot path
            wall = self._clock() - t0
            nan_z = np.full(self._n, np.nan)
            return self._result(
                nan_z, np.full(self._m, np.nan), None, QPStatus.NUMERICAL_ERROR, 0, 0.0, wall,
                np.nan,
            )
        wall = self._clock() - t0
        info = ext.info
        if self.rho_restore and info.rho_updates:
            self._rho_moved = True
        sol = ext.solution  # x and y are fresh float64 arrays (made per access, they own their data)
        status = _STATUS.get(info.status_val) or osqp_status(info.status_val)
        z, y = sol.x, sol.y
        finite = both_finite(z, y)  # (checked once here: the result says so, callers need not repeat it)
        if not finite and status in USABLE_STATUSES and not all_finite(z):  # (what _result does, without
            status = QPStatus.NUMERICAL_ERROR  # its conversions: the extension's fields are typed)
        objective = np.nan if status is QPStatus.NUMERICAL_ERROR else info.obj_val
        return QPResult(
            z, y, None, status, info.iter, info.solve_time + info.polish_time, wall * 1e-9, objective,
            info.prim_res, info.dual_res, fresh=True, finite=finite,
        )  # fmt: skip
