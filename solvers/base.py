"""Common interface of the QP back-ends.

Every back-end solves

.. math::

    \\min_z \\tfrac12 z^T P z + q^T z
    \\quad \\text{s.t.} \\quad l \\le A z \\le u,
    \\quad G z + g \\in \\mathcal{K}_{\\mathrm{SOC}}

with ``P`` given as the upper triangle of a symmetric positive semidefinite
matrix (scipy CSC), ``A`` in CSC and optional second-order-cone blocks
(:class:`SOCBlocks`).  The structure (sparsity of ``P``, ``A``, ``G``, the
equality rows and the infinite bounds) is frozen at :meth:`QPBackend.setup`;
afterwards :meth:`QPBackend.update` only rewrites numbers, in the frozen CSC
``.data`` order of the matrices given at setup.

Frozen structure
----------------
* Explicit structural zeros stored in ``P``, ``A`` or ``G`` at setup are part
  of the pattern: their values may become nonzero later.
* A bound of magnitude ``>= 1e20`` (see :data:`INFINITY`) is infinite.  Which
  entries of ``l`` and ``u`` are infinite is frozen at setup: an update keeps
  them infinite whatever value is passed, and a finite entry must stay finite
  (checked only when ``QPSettings.debug_checks`` is set).
* A row with ``l == u`` at setup is an equality row forever.  On update its
  value is taken from ``u`` when ``u`` is passed, else from ``l``, and both
  bounds are set to it.
"""

from __future__ import annotations

import abc
import dataclasses
import math
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp

from solvers._layout import BoundLayout, is_canonical_csc

__all__ = ["QPBackend", "QPResult", "QPSettings", "QPStatus", "SOCBlocks"]


class QPStatus(str, Enum):  # noqa: UP042  (the interface fixes str + Enum)
    """Normalised termination status, mapped from every solver's own codes."""

    SOLVED = "solved"
    SOLVED_INACCURATE = "solved_inaccurate"
    MAX_ITER = "max_iter"
    TIME_LIMIT = "time_limit"
    PRIMAL_INFEASIBLE = "primal_infeasible"
    DUAL_INFEASIBLE = "dual_infeasible"
    NUMERICAL_ERROR = "numerical_error"

    @property
    def usable(self) -> bool:
        """True when the primal solution may be applied (SOLVED, SOLVED_INACCURATE)."""
        return self is QPStatus.SOLVED or self is QPStatus.SOLVED_INACCURATE


@dataclass
class QPSettings:
    """Solver-independent settings; each back-end maps them onto its own.

    Attributes
    ----------
    eps_abs : float
        Absolute tolerance (OSQP ``eps_abs``; Clarabel ``tol_gap_abs`` and
        ``tol_feas``; the qpsolvers path maps it per solver).
    eps_rel : float
        Relative tolerance (OSQP ``eps_rel``; Clarabel ``tol_gap_rel``).
    max_iter : int
        Iteration cap; reaching it gives :attr:`QPStatus.MAX_ITER`.
    time_limit : float or None
        Wall-clock limit of one solve in seconds, ``None`` for none.  Not every
        solver honours it (see each back-end's docstring).
    verbose : bool
        Let the solver print its log.
    debug_checks : bool
        Verify in :meth:`QPBackend.update` that the frozen bound pattern is
        respected (finite stays finite, equality rows stay equalities,
        ``l <= u``) and raise ``ValueError`` otherwise.  Off by default: the hot
        path trusts the caller.
    options : dict
        Solver-specific extras passed through unchanged (e.g. OSQP ``rho``,
        Clarabel ``equilibrate_enable``); they override the mapped values.
    """

    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    max_iter: int = 4000
    time_limit: float | None = None
    verbose: bool = False
    debug_checks: bool = False
    options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("eps_abs", "eps_rel"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise TypeError(f"{name} must be a float, got {value!r}")
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int | np.integer):
            raise TypeError(f"max_iter must be an int, got {self.max_iter!r}")
        if self.max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {self.max_iter!r}")
        if self.time_limit is not None:
            if isinstance(self.time_limit, bool) or not isinstance(self.time_limit, int | float):
                raise TypeError(f"time_limit must be a float or None, got {self.time_limit!r}")
            if not (np.isfinite(self.time_limit) and self.time_limit > 0.0):
                raise ValueError(f"time_limit must be finite and > 0, got {self.time_limit!r}")
        for name in ("verbose", "debug_checks"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise TypeError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if not isinstance(self.options, dict):
            raise TypeError(f"options must be a dict, got {self.options!r}")
        self.options = dict(self.options)

    @classmethod
    def build(cls, settings: QPSettings | None = None, **overrides: Any) -> QPSettings:
        """Return ``settings`` (or defaults) with ``overrides`` applied.

        Keywords naming a field replace it; any other keyword goes into
        ``options`` (solver-specific extras).
        """
        base = settings if settings is not None else cls()
        if not isinstance(base, QPSettings):
            raise TypeError(f"settings must be a QPSettings or None, got {base!r}")
        names = {f.name for f in dataclasses.fields(cls)}
        known = {k: v for k, v in overrides.items() if k in names}
        extra = {k: v for k, v in overrides.items() if k not in names}
        options = dict(known.pop("options", base.options))
        options.update(extra)
        return dataclasses.replace(base, options=options, **known)


@dataclass(frozen=True)
class SOCBlocks:
    """Second-order-cone constraints ``w = G z + g``, stacked block by block.

    Block ``b`` occupying rows ``r0 .. r0+size-1`` of ``w`` means
    ``w[r0] >= ||w[r0+1 : r0+size]||_2``.

    Attributes
    ----------
    G : scipy.sparse CSC matrix, shape (k, n)
        Canonical CSC; its stored entries (zeros included) are the pattern.
    g : ndarray, shape (k,)
        Offset.
    sizes : tuple of int
        Block sizes, each ``>= 2``, summing to ``k``.
    """

    G: sp.csc_matrix | sp.csc_array
    g: np.ndarray
    sizes: tuple[int, ...]

    def __post_init__(self) -> None:
        if not sp.issparse(self.G) or self.G.format != "csc":
            raise TypeError(f"SOCBlocks.G must be a scipy CSC matrix, got {type(self.G).__name__}")
        sizes = tuple(int(s) for s in self.sizes)
        if any(s < 2 for s in sizes):
            raise ValueError(f"SOCBlocks.sizes must all be >= 2, got {sizes}")
        k = self.G.shape[0]
        if sum(sizes) != k:
            raise ValueError(f"SOCBlocks.sizes sum to {sum(sizes)}, G has {k} rows")
        g = np.asarray(self.g, dtype=float)
        if g.shape != (k,):
            raise ValueError(f"SOCBlocks.g must have shape ({k},), got {g.shape}")
        object.__setattr__(self, "sizes", sizes)
        object.__setattr__(self, "g", g)

    @property
    def k(self) -> int:
        """Number of cone rows."""
        return int(self.G.shape[0])


@dataclass(slots=True)
class QPResult:
    """Outcome of one solve.

    Attributes
    ----------
    z : ndarray, shape (n,)
        Primal solution; on MAX_ITER / TIME_LIMIT the last iterate.  Only to be
        applied when ``status.usable``.
    y : ndarray, shape (m,)
        Row duals, OSQP convention: ``P z + q + A^T y - G^T y_cone = 0``,
        ``y_i > 0`` when the upper bound is active, ``< 0`` when the lower is.
    y_cone : ndarray, shape (k,), or None
        Cone duals (None without cones), convention
        ``P z + q + A^T y - G^T y_cone = 0`` with ``y_cone`` in the dual cone
        (the SOC is self-dual: ``y_cone[r0] >= ||y_cone[r0+1 : r0+size]||``)
        and ``(G z + g)^T y_cone = 0`` block by block.
    status : QPStatus
        Normalised termination status.
    iterations : int
        Solver iterations (0 when the solver does not report them).
    solve_time_s : float
        Solver-reported time of this solve in seconds (see the back-end).
    wall_time_s : float
        ``time.perf_counter_ns`` around the solver call, in seconds.
    objective : float
        ``0.5 z^T P z + q^T z`` at ``z`` (NaN when unknown).
    primal_residual, dual_residual : float
        The solver's own residuals (∞-norm, unscaled) of the returned iterate, as its
        termination test computed them, where the back-end reports them (OSQP:
        ``‖A z − z_proj‖`` and ``‖P z + q + Aᵀ y‖``); NaN when unknown. A TIME_LIMIT result
        with small residuals is an iterate close to the solution (see
        :attr:`sqp_tube.ocp.qp.QPWorkspace.cut_short_tol`).
    fresh : bool
        ``z``, ``y`` and ``y_cone`` are float64 arrays of this result's own: made for it, not
        views of the solver's memory, not kept by the back-end. A caller may keep them
        without a copy (the controller's workspace does). False (default): copy them.
    finite : bool
        ``z`` and ``y`` were checked finite by the back-end (callers need not check them
        again). False (default): not known. Whatever changes ``z`` or ``y`` after the
        back-end (a wrapper such as :class:`solvers.faults.FaultInjectingBackend`) must
        set it to False.
    """

    z: np.ndarray
    y: np.ndarray
    y_cone: np.ndarray | None
    status: QPStatus
    iterations: int
    solve_time_s: float
    wall_time_s: float
    objective: float
    primal_residual: float = math.nan
    dual_residual: float = math.nan
    fresh: bool = False
    finite: bool = False


#: The statuses whose primal solution may be applied (:attr:`QPStatus.usable`), for the hot
#: path's membership test (an Enum property costs a Python call per access).
USABLE_STATUSES = frozenset((QPStatus.SOLVED, QPStatus.SOLVED_INACCURATE))
#: Each status's plain string (``QPStatus.value`` is a descriptor: a Python call per access).
STATUS_TEXT = {s: s.value for s in QPStatus}

_add_reduce = np.add.reduce  # (a C call: ndarray.sum goes through a Python wrapper)


def all_finite(a: np.ndarray) -> bool:
    """Every entry finite (a finite sum decides it at once, the entries only otherwise)."""
    return math.isfinite(_add_reduce(a, axis=None)) or bool(np.all(np.isfinite(a)))


def both_finite(a: np.ndarray, b: np.ndarray) -> bool:
    """Every entry of ``a`` and of ``b`` finite, as :func:`all_finite` of each (one test of
    the two sums decides it at once where both are finite: a sum with an infinite or NaN
    entry is never finite)."""
    return math.isfinite(_add_reduce(a, axis=None) + _add_reduce(b, axis=None)) or (all_finite(a) and all_finite(b))


def _vector(value: Any, size: int, name: str) -> np.ndarray:
    """Float view of ``value`` with shape ``(size,)`` or ValueError naming ``name``."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {arr.shape}")
    return arr


def _csc(value: Any, name: str, shape: tuple[int, int] | None = None) -> sp.csc_matrix:
    """Validate a canonical CSC matrix and return it (structure untouched)."""
    if not sp.issparse(value) or value.format != "csc":
        raise TypeError(f"{name} must be a scipy CSC matrix, got {type(value).__name__}")
    if shape is not None and value.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {value.shape}")
    if not is_canonical_csc(value):
        raise ValueError(f"{name} must be canonical CSC (sorted indices, no duplicates)")
    return value


class QPBackend(abc.ABC):
    """Stateful QP back-end: ``setup`` once, then ``update`` / ``solve`` per step.

    Parameters
    ----------
    settings : QPSettings, optional
        Settings; defaults to ``QPSettings()``.
    **overrides
        QPSettings fields to replace, or solver-specific extras that go into
        ``settings.options``.

    Notes
    -----
    Subclasses implement ``_setup``, ``_update``, ``_warm_start`` and
    ``_solve``; the base class validates at the boundary and keeps the bound
    vectors ``_l``/``_u`` (frozen infinite pattern enforced) up to date.
    """

    name: ClassVar[str] = "abstract"
    supports_cones: ClassVar[bool] = False
    stateful: ClassVar[bool] = True
    #: The back-end can stop a solve at a time limit set per solve
    #: (:meth:`set_time_limit`); only such back-ends can run under a step budget.
    supports_time_limit: ClassVar[bool] = False
    #: A solve without a warm start since the last one starts from the solver's own last
    #: iterate (primal and dual, kept through data updates), e.g. OSQP with
    #: ``warm_starting``; :attr:`iterate_epoch` says whether that iterate is still the one
    #: of a given solve. False: such a solve starts from the solver's own default.
    continues_from_last: bool = False

    def __init__(self, settings: QPSettings | None = None, **overrides: Any) -> None:
        self.settings = QPSettings.build(settings, **overrides)
        self._check_options()
        self._ready = False
        self._n = 0
        self._m = 0
        self._k = 0
        #: Wall time (s) inside the solver library's own data-update calls since
        #: construction (OSQP's ``update_data_vec`` / ``update_data_mat``, Clarabel's
        #: ``update``: their matrix refactorisation included; our copies into the solver's
        #: arrays are not); 0 for back-ends whose solver takes its data only when it solves.
        #: Controllers record its increase per step (``StepRecord.qp_update_s``).
        self.update_wall_s = 0.0
        #: Changes whenever the solver's own iterate may have: :meth:`setup`,
        #: :meth:`warm_start`, :meth:`solve` and :meth:`reset` (not the data updates). A
        #: caller that kept a solve's epoch knows, while it is unchanged, that the next solve
        #: without a warm start continues from that solve's solution
        #: (:attr:`continues_from_last`).
        self.iterate_epoch = 0

    def _check_options(self) -> None:
        """Check ``settings.options`` against the solver's own settings (names and types;
        :func:`solvers.options.check_against`) at construction; no check by default."""
        return None

    # -- dimensions ---------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of variables."""
        return self._n

    @property
    def m(self) -> int:
        """Number of linear constraint rows."""
        return self._m

    # -- public API ---------------------------------------------------------
    def setup(
        self,
        P: sp.csc_matrix | sp.csc_array,
        q: np.ndarray,
        A: sp.csc_matrix | sp.csc_array,
        l: np.ndarray,
        u: np.ndarray,
        cones: SOCBlocks | None = None,
    ) -> None:
        """Freeze the structure and load the first numbers.

        Parameters
        ----------
        P : scipy CSC, shape (n, n)
            Upper triangle of the Hessian (entries below the diagonal rejected).
        q : ndarray, shape (n,)
        A : scipy CSC, shape (m, n)
        l, u : ndarray, shape (m,)
            Bounds; magnitudes ``>= 1e20`` are infinite.
        cones : SOCBlocks, optional
            Second-order-cone blocks; ``ValueError`` if the back-end has no cones.
        """
        if not sp.issparse(P) or P.format != "csc":
            raise TypeError(f"P must be a scipy CSC matrix, got {type(P).__name__}")
        n = P.shape[0]
        _csc(P, "P", (n, n))
        if P.nnz and np.any(P.indices > np.repeat(np.arange(n), np.diff(P.indptr))):
            raise ValueError("P must be upper triangular (entries below the diagonal found)")
        q = _vector(q, n, "q")
        if not sp.issparse(A) or A.format != "csc":
            raise TypeError(f"A must be a scipy CSC matrix, got {type(A).__name__}")
        m = A.shape[0]
        _csc(A, "A", (m, n))
        l = _vector(l, m, "l")
        u = _vector(u, m, "u")
        if np.any(np.isnan(l)) or np.any(np.isnan(u)):
            raise ValueError("l and u must not contain NaN")
        if np.any(l > u):
            bad = int(np.flatnonzero(l > u)[0])
            raise ValueError(f"l must be <= u; row {bad} has l={l[bad]}, u={u[bad]}")
        if cones is not None:
            if not isinstance(cones, SOCBlocks):
                raise TypeError(f"cones must be SOCBlocks or None, got {type(cones).__name__}")
            if not self.supports_cones:
                raise ValueError(
                    f"back-end {self.name!r} does not support second-order cones; "
                    "use 'clarabel' or linearise the cone constraints"
                )
            _csc(cones.G, "cones.G", (cones.k, n))
            if cones.k == 0:
                cones = None
        self._ready = False
        self._n, self._m = n, m
        self._k = 0 if cones is None else cones.k
        self._P_nnz = P.nnz
        self._A_nnz = A.nnz
        self._G_nnz = 0 if cones is None else cones.G.nnz
        self._layout = BoundLayout(l, u)
        self._l = self._layout.l.copy()
        self._u = self._layout.u.copy()
        self._setup(P, q, A, cones)
        self._ready = True
        self.iterate_epoch += 1

    def update(
        self,
        *,
        q: np.ndarray | None = None,
        l: np.ndarray | None = None,
        u: np.ndarray | None = None,
        P_data: np.ndarray | None = None,
        A_data: np.ndarray | None = None,
        cone_data: np.ndarray | None = None,
        cone_offset: np.ndarray | None = None,
    ) -> None:
        """Rewrite numbers in place (structure frozen at setup).

        Parameters
        ----------
        q : ndarray, shape (n,), optional
        l, u : ndarray, shape (m,), optional
            New bounds; the infinite pattern and equality rows are frozen
            (see the module docstring).
        P_data : ndarray, shape (nnz(P),), optional
            Values in the frozen CSC order of ``P`` given at setup.
        A_data : ndarray, shape (nnz(A),), optional
            Values in the frozen CSC order of ``A``.
        cone_data : ndarray, shape (nnz(G),), optional
            Values of ``G`` in its frozen CSC order.
        cone_offset : ndarray, shape (k,), optional
            New ``g``.
        """
        self._require_setup()
        if q is not None:
            q = _vector(q, self._n, "q")
        if P_data is not None:
            P_data = _vector(P_data, self._P_nnz, "P_data")
        if A_data is not None:
            A_data = _vector(A_data, self._A_nnz, "A_data")
        if cone_data is not None or cone_offset is not None:
            if self._k == 0:
                raise ValueError("cone_data/cone_offset given but the problem has no cones")
            if cone_data is not None:
                cone_data = _vector(cone_data, self._G_nnz, "cone_data")
            if cone_offset is not None:
                cone_offset = _vector(cone_offset, self._k, "cone_offset")
        bounds = l is not None or u is not None
        if bounds:
            if l is not None:
                l = _vector(l, self._m, "l")
            if u is not None:
                u = _vector(u, self._m, "u")
            l_new, u_new = self._l.copy(), self._u.copy()
            self._layout.write(l_new, u_new, l, u, check=self.settings.debug_checks)
            bad = ~(l_new <= u_new)  # (NaN compares false)
            if bad.any():
                row = int(np.flatnonzero(bad)[0])
                raise ValueError(
                    f"l and u: the bounds must satisfy l <= u and not be NaN; row {row} has "
                    f"l = {float(l_new[row])!r}, u = {float(u_new[row])!r} ({int(bad.sum())} such rows)"
                )
            self._l[:], self._u[:] = l_new, u_new
        self._update(q, bounds, P_data, A_data, cone_data, cone_offset)

    def update_trusted(
        self,
        *,
        q: np.ndarray | None = None,
        l: np.ndarray | None = None,
        u: np.ndarray | None = None,
        P_data: np.ndarray | None = None,
        A_data: np.ndarray | None = None,
        cone_data: np.ndarray | None = None,
        cone_offset: np.ndarray | None = None,
    ) -> None:
        """:meth:`update` without the boundary checks, for a caller that keeps the
        invariants itself (the controller's hot path): float64 arrays of the right
        sizes, bounds that keep the frozen pattern — entries infinite at setup still
        infinite, equality rows with ``l == u``. Nothing is validated or converted.

        Parameters
        ----------
        q, l, u, P_data, A_data, cone_data, cone_offset : ndarray, optional
            As for :meth:`update`.
        """
        bounds = l is not None or u is not None
        if l is not None:
            self._l[:] = l
        if u is not None:
            self._u[:] = u
        self._update(q, bounds, P_data, A_data, cone_data, cone_offset)

    def set_time_limit(self, seconds: float | None) -> None:
        """Wall-clock limit of the following solves in seconds (``inf``: none; ``None``: back
        to ``settings.time_limit``, checked as the solver checks it). A solve that reaches
        it returns ``TIME_LIMIT`` with its last iterate, within about one solver iteration
        of the limit.

        Parameters
        ----------
        seconds : float or None
            The limit (s).

        Raises
        ------
        NotImplementedError
            If the back-end cannot stop a solve at a limit (``supports_time_limit``).
        """
        if not self.supports_time_limit:
            raise NotImplementedError(f"back-end {self.name!r} cannot stop a solve at a time limit")
        self._set_time_limit(None if seconds is None else float(seconds))

    def _set_time_limit(self, seconds: float | None) -> None:  # pragma: no cover - per back-end
        raise NotImplementedError

    def warm_start_trusted(self, z: np.ndarray | None, y: np.ndarray | None) -> None:
        """:meth:`warm_start` without the shape checks (float64 arrays of sizes n, m).

        Parameters
        ----------
        z, y : ndarray or None
            As for :meth:`warm_start`.
        """
        self.iterate_epoch += 1
        self._warm_start(z, y)

    def warm_start(self, z: np.ndarray | None = None, y: np.ndarray | None = None) -> None:
        """Set the primal (``z``, shape (n,)) and/or row-dual (``y``, shape (m,)) start.

        Back-ends that cannot warm start accept and ignore the call (see each).

        Parameters
        ----------
        z : ndarray, shape (n,), optional
            Primal start.
        y : ndarray, shape (m,), optional
            Row-dual start.
        """
        self._require_setup()
        if z is not None:
            z = _vector(z, self._n, "z")
        if y is not None:
            y = _vector(y, self._m, "y")
        self.warm_start_trusted(z, y)

    def solve(self) -> QPResult:
        """Solve the current QP; never raises for solver failures (see the status)."""
        self._require_setup()
        self.iterate_epoch += 1
        return self._solve()

    def reset(self) -> None:
        """Forget what the solver carried over from earlier solves (not the data): the next
        solve starts as the first one after :meth:`setup` would, given the same data and
        warm start. Controllers call it from their ``reset()``, so that a second run of the
        same controller repeats the first (OSQP's adaptive ρ would otherwise start the
        second run from the first run's last value: up to 3 N of thrust difference on
        paper-w1). Nothing to forget by default (interior-point solvers, solvers set up
        per solve); not for the hot path (OSQP refactorises its KKT matrix here). Before
        :meth:`setup` there is nothing to forget.
        """
        if self._ready:
            self.iterate_epoch += 1
            self._reset()

    def _reset(self) -> None:
        """Per back-end part of :meth:`reset` (no state by default)."""
        return None

    # -- helpers for subclasses ---------------------------------------------
    def _require_setup(self) -> None:
        if not self._ready:
            raise RuntimeError(f"{type(self).__name__}: call setup() before update()/solve()")

    @staticmethod
    def _clock() -> int:
        return time.perf_counter_ns()

    def _result(
        self,
        z: np.ndarray,
        y: np.ndarray,
        y_cone: np.ndarray | None,
        status: QPStatus,
        iterations: int,
        solve_time_s: float,
        wall_ns: int,
        objective: float,
        primal_residual: float = math.nan,
        dual_residual: float = math.nan,
    ) -> QPResult:
        """Assemble a result; a non-finite ``z`` never leaves as usable."""
        if status.usable and not all_finite(z):
            status = QPStatus.NUMERICAL_ERROR
        return QPResult(
            z=z,
            y=y,
            y_cone=y_cone,
            status=status,
            iterations=int(iterations),
            solve_time_s=float(solve_time_s),
            wall_time_s=wall_ns * 1e-9,
            objective=float(objective),
            primal_residual=float(primal_residual),
            dual_residual=float(dual_residual),
        )

    # -- to implement -------------------------------------------------------
    @abc.abstractmethod
    def _setup(
        self,
        P: sp.csc_matrix | sp.csc_array,
        q: np.ndarray,
        A: sp.csc_matrix | sp.csc_array,
        cones: SOCBlocks | None,
    ) -> None:
        """Build the solver workspace; bounds are in ``self._l``, ``self._u``."""

    @abc.abstractmethod
    def _update(
        self,
        q: np.ndarray | None,
        bounds: bool,
        P_data: np.ndarray | None,
        A_data: np.ndarray | None,
        cone_data: np.ndarray | None,
        cone_offset: np.ndarray | None,
    ) -> None:
        """Push validated numbers; ``bounds`` says ``self._l``/``self._u`` changed."""

    @abc.abstractmethod
    def _warm_start(self, z: np.ndarray | None, y: np.ndarray | None) -> None:
        """Set a start point (validated shapes) or ignore it."""

    @abc.abstractmethod
    def _solve(self) -> QPResult:
        """Run the solver once and map its output."""
