"""The QP data of one shooting problem and its calls into a back-end.

A :class:`QPWorkspace` owns the frozen sparsity (from
:class:`~sqp_tube.ocp.structure.SparsityBuilder`), the value arrays written in
place each step (``P_data``, ``A_data``, ``q``, ``l``, ``u`` and the cone data),
and one :class:`solvers.QPBackend`. It hands the numbers to the back-end in two
calls that match the RTI phases — :meth:`push` (everything, in the preparation
phase) and :meth:`push_bounds` (only ``l``/``u``, after the measurement) — and
wraps :meth:`solve` so that a failing back-end never raises and never yields a
non-finite solution marked usable. The workspace keeps the frozen bound pattern
itself (its infinite entries are never written), so it uses the back-ends'
unchecked ``update_trusted`` / ``warm_start_trusted``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

import solvers
from solvers import QPBackend, QPStatus, SOCBlocks
from solvers.base import STATUS_TEXT, USABLE_STATUSES, all_finite

__all__ = ["QPWorkspace", "SolveInfo", "INF"]

INF = np.inf


@dataclass(slots=True)
class SolveInfo:
    """Outcome of one QP solve.

    Attributes
    ----------
    usable : bool
        Status solved / solved_inaccurate and a finite primal solution — or a solve cut
        short by its time limit whose last iterate the workspace accepts
        (:attr:`QPWorkspace.cut_short_tol`; ``status`` stays ``"time_limit"``).
    status : str
        Normalised :class:`solvers.QPStatus` value, or ``"exception"``.
    iterations : int
    solver_time_s : float
        Solve time reported by the solver.
    wall_time_s : float
        Wall time of the back-end call, measured here with ``perf_counter_ns``.
    z, y : ndarray
        Primal and row-dual solution (copies owned by the workspace).
    lq : bool
        The QP was solved without the back-end, by the Riccati recursion with a small active
        set (:class:`sqp_tube.ocp.active_lq.ActiveSetLQ`).
    ipm : bool
        The QP was solved without the back-end, by the compiled interior point
        (:class:`sqp_tube.ocp.cone_ipm.ConeInteriorPoint`); ``iterations`` and the times are
        its own.
    """

    usable: bool = False
    status: str = "unsolved"
    iterations: int = 0
    solver_time_s: float = 0.0
    wall_time_s: float = 0.0
    z: np.ndarray | None = None
    y: np.ndarray | None = None
    y_cone: np.ndarray | None = None
    error: str = ""
    lq: bool = False
    ipm: bool = False


def _copy(a) -> np.ndarray:
    return np.array(a, dtype=float)


def _own(a: np.ndarray) -> np.ndarray:
    return a


def _hot(backend: QPBackend, checked: str, trusted: str):
    """``backend.<trusted>`` if its class keeps the base class's ``<checked>``, else
    ``backend.<checked>``."""
    if getattr(type(backend), checked, None) is getattr(QPBackend, checked):
        return getattr(backend, trusted)
    return getattr(backend, checked)


class QPWorkspace:
    """QP data arrays of fixed structure plus one back-end.

    Parameters
    ----------
    P, A : scipy.sparse.csc_matrix
        Frozen patterns (P upper triangle); their values are ignored — write
        ``P_data`` / ``A_data`` before :meth:`setup`.
    G : scipy.sparse.csc_matrix or None
        Pattern of the second-order-cone rows, with ``cone_sizes``.
    backend : str or solvers.QPBackend
        A registry name for :func:`solvers.get` or a back-end instance.
    settings : dict
        Settings passed to :func:`solvers.get` when ``backend`` is a name.
    """

    def __init__(
        self,
        P: sp.csc_matrix,
        A: sp.csc_matrix,
        backend: str | QPBackend,
        G: sp.csc_matrix | None = None,
        cone_sizes: tuple[int, ...] = (),
        settings: dict | None = None,
    ) -> None:
        self.P_pattern, self.A_pattern, self.G_pattern = P, A, G
        self.cone_sizes = tuple(cone_sizes)
        self.n, self.m = A.shape[1], A.shape[0]
        self.P_data = np.zeros(P.nnz)
        self.A_data = np.zeros(A.nnz)
        self.q = np.zeros(self.n)
        self.l = np.full(self.m, -INF)
        self.u = np.full(self.m, INF)
        self.G_data = np.zeros(G.nnz) if G is not None else None
        self.g = np.zeros(G.shape[0]) if G is not None else None
        self.backend = (
            solvers.get(backend, **(settings or {})) if isinstance(backend, str) else backend
        )
        if G is not None and not self.backend.supports_cones:
            raise ValueError(
                f"back-end {self.backend.name!r} cannot take second-order cones; "
                "use norm_mode='linearized' or backend='clarabel'"
            )
        # the unchecked hot-path calls, unless a wrapper overrides the checked ones (e.g. a
        # fault-injecting or recording back-end): then its own update/warm_start are used
        b = self.backend
        self._update = _hot(b, "update", "update_trusted")
        self._warm_start = _hot(b, "warm_start", "warm_start_trusted")
        #: ``P_data`` holds constraint curvature on top of the cost Hessian
        self.P_curved = False
        #: ``P_data`` changed since the last :meth:`push` (sent with the next one)
        self.P_dirty = False
        self.last = SolveInfo()
        self._zero_y = np.zeros(self.m)
        #: A solve under a step budget (:meth:`solve` with ``budgeted``) cut short by its time
        #: limit is usable if its last iterate's residuals (the back-end's
        #: :attr:`~solvers.base.QPResult.primal_residual` and ``dual_residual``) are both at
        #: most this; 0 (default): never. NaN residuals (unknown) never are.
        self.cut_short_tol = 0.0

    def _matrix(self, pattern: sp.csc_matrix, data: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((data.copy(), pattern.indices, pattern.indptr), shape=pattern.shape)

    def setup(self) -> None:
        """Hand structure and current values to the back-end (once, at construction)."""
        cones = None
        if self.G_pattern is not None:
            cones = SOCBlocks(
                self._matrix(self.G_pattern, self.G_data), self.g.copy(), self.cone_sizes
            )
        self.backend.setup(
            self._matrix(self.P_pattern, self.P_data),
            self.q.copy(),
            self._matrix(self.A_pattern, self.A_data),
            self.l.copy(),
            self.u.copy(),
            cones=cones,
        )

    def push(self) -> None:
        """Send all time-varying values (``q``, ``l``, ``u``, ``A_data``, cone data, and
        ``P_data`` if it changed: :attr:`P_dirty`)."""
        P_data = self.P_data if self.P_dirty else None
        self.P_dirty = False
        if self.G_pattern is not None:
            self._update(
                q=self.q,
                l=self.l,
                u=self.u,
                P_data=P_data,
                A_data=self.A_data,
                cone_data=self.G_data,
                cone_offset=self.g,
            )
        else:
            self._update(q=self.q, l=self.l, u=self.u, P_data=P_data, A_data=self.A_data)

    def push_bounds(self) -> None:
        """Send only the bounds (and cone offsets): the feedback phase's update."""
        if self.G_pattern is not None:
            self._update(l=self.l, u=self.u, cone_offset=self.g)
        else:
            self._update(l=self.l, u=self.u)

    def set_time_limit(self, seconds: float | None) -> None:
        """Time limit of the next solves (``None``: the settings'), see
        :meth:`solvers.base.QPBackend.set_time_limit`."""
        self.backend.set_time_limit(seconds)

    def warm_start(self, z: np.ndarray | None, y: np.ndarray | None) -> None:
        """Warm-start the back-end (a no-op where the solver cannot).

        ``y=None`` means "no dual guess" and sends zeros: a stateful solver would
        otherwise keep its own duals from an unrelated earlier solve (after a
        failure or a reset)."""
        self._warm_start(z, self._zero_y if y is None else y)

    def solve(self, budgeted: bool = False) -> SolveInfo:
        """Solve; never raises for a solver failure. The result is ``self.last``.

        ``budgeted``: the solve's time limit is a step budget's, whose cut-short iterate may
        be usable (:attr:`cut_short_tol`); a solve outside any budget (``initialize()``, a
        limit that is only ``qp_time_limit``) that runs out of time is not."""
        info = self.last
        t0 = time.perf_counter_ns()
        try:
            res = self.backend.solve()
        except Exception as exc:  # a back-end fault must not take the controller down
            info.usable, info.status, info.iterations = False, "exception", 0
            info.solver_time_s = 0.0
            info.wall_time_s = (time.perf_counter_ns() - t0) * 1e-9
            info.error = f"{type(exc).__name__}: {exc}"
            return info
        info.wall_time_s = (time.perf_counter_ns() - t0) * 1e-9
        status = res.status
        text = STATUS_TEXT[status] if type(status) is QPStatus else None  # (None: never usable)
        info.status = str(status) if text is None else text
        info.iterations = int(res.iterations)
        info.solver_time_s = float(res.solve_time_s)
        info.error = ""
        z, y = res.z, res.y
        checked = res.finite and z.shape == (self.n,)  # (z and y known finite: not checked again)
        finite = checked or (z is not None and z.shape == (self.n,) and all_finite(z))
        info.usable = text is not None and status in USABLE_STATUSES and finite
        if (
            budgeted and status is QPStatus.TIME_LIMIT and finite and res.primal_residual <= self.cut_short_tol
            and res.dual_residual <= self.cut_short_tol
        ):  # (an iterate the solver's own residuals put close to the solution)
            info.usable = True
        # a fresh result's arrays are the result's own: kept as they are, else copied
        own = _own if res.fresh else _copy
        info.z = own(z) if finite else None
        info.y = own(y) if checked or (y is not None and all_finite(y)) else None
        info.y_cone = None if res.y_cone is None else own(res.y_cone)
        if not finite and info.usable is False and info.status == QPStatus.SOLVED.value:
            info.status = QPStatus.NUMERICAL_ERROR.value
        return info
