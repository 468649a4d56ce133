"""Step records (design §10), the bounded history of a run, and the ring buffer behind it.

Every controller step fills one :class:`StepRecord` (its fields are documented
there). :class:`History` keeps the last ``capacity`` records — scalars, statuses,
vectors and, as configured, the plans — in arrays preallocated once, so that a
long run neither grows nor allocates per step. :meth:`History.to_pandas` gives
them as a ``pandas.DataFrame`` with the columns of :func:`history_columns`.

Column names of vector fields, shared by :meth:`History.to_pandas`,
:meth:`sqp_tube.simulation.SimResult.to_pandas` and the campaign tables:

=================  ===================================================
``error_state``    ``x_e, y_e, psi_e, u_e, v_e, r_e``
``nominal_state``  ``z_x_e, z_y_e, z_psi_e, z_u_e, z_v_e, z_r_e``
``tau``            ``tau_u, tau_v, tau_r`` (surge, sway force; yaw moment)
vehicle state      ``x, y, psi, u, v, r`` (:data:`STATE_NAMES`)
=================  ===================================================
"""

from __future__ import annotations

import operator
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

__all__ = [
    "StepRecord",
    "History",
    "RingBuffer",
    "SCALAR_FIELDS",
    "STATUS_FIELDS",
    "VECTOR_FIELDS",
    "PLAN_FIELDS",
    "STATE_NAMES",
    "ERROR_STATE_NAMES",
    "NOMINAL_STATE_NAMES",
    "THRUST_NAMES",
    "history_columns",
    "require_pandas",
]

#: Vehicle state components ``x = [x, y, ψ, u, v, r]`` (m, m, rad, m/s, m/s, rad/s).
STATE_NAMES: tuple[str, ...] = ("x", "y", "psi", "u", "v", "r")
#: Error state components ``X̃_e = [x_e, y_e, ψ_e, u_e, v_e, r_e]``.
ERROR_STATE_NAMES: tuple[str, ...] = ("x_e", "y_e", "psi_e", "u_e", "v_e", "r_e")
#: Nominal error state components ``Z_nom`` (the error-state names prefixed ``z_``).
NOMINAL_STATE_NAMES: tuple[str, ...] = tuple(f"z_{n}" for n in ERROR_STATE_NAMES)
#: Thrust components ``τ = [τ_u, τ_v, τ_r]`` (N, N, N m).
THRUST_NAMES: tuple[str, ...] = ("tau_u", "tau_v", "tau_r")


@dataclass(slots=True)
class StepRecord:
    """What one controller step did and how long it took.

    Times are seconds measured with ``time.perf_counter_ns``. Fields a controller
    does not fill keep their defaults (``None`` for arrays, 0 / ``""`` otherwise).

    Attributes
    ----------
    t : float
        Sampling instant of the step (s); NaN for a held non-finite time.
    tau : ndarray, shape (3,)
        Thrust that left the controller (finite, inside the actuator limits).
    fallback : bool
        The thrust is not the solution of this step's QPs (failed solve, bad
        measurement, non-finite thrust); ``fallback_reason`` says why.
    fallback_reason : str
        ``""``, or e.g. ``"P1 max_iter"``, ``"P2 primal_infeasible"``,
        ``"QP numerical_error"``, ``"bad measurement: …"``, ``"non-finite thrust"``.
    bad_measurement : bool
        The measurement was rejected and the last safe thrust held
        (``on_bad_measurement="hold"``).
    saturated : bool
        Clipping to ``[τ_min, τ_max]`` moved the thrust.
    off_grid : bool
        The step's time was off the grid ``t_last + δ`` and accepted
        (``on_time_gap="reanchor"`` or hold mode; design §10.5).
    reprepared : bool
        ``feedback(t)`` followed a ``prepare(t')`` with ``t' ≠ t``: the preparation was redone
        inside the feedback phase (its time counts there).
    preparation_s : float
        The controller's preparation phase (all of Problem 1 plus Problem 2's
        preparation).
    feedback_s : float
        Measurement → thrust: error state, Problem 2's feedback, the thrust map
        and saturation.
    total_s : float
        The whole step (``preparation_s + feedback_s`` plus bookkeeping): its work, the
        completion of its record after the thrust included (wherever that ran:
        :mod:`sqp_tube.control_base`), the completion of an earlier step's record not.
    thrust_s : float
        The latency its caller saw: from the entry of the call that returned the thrust
        (``feedback()`` after a ``prepare()``, or ``step()``) to the return; the completion
        of the step before's record included when it ran at this call's start.
    prepare_call_s : float
        The latency of the ``prepare()`` call that prepared this step, the completion of the
        step before's record included (0 if the step prepared itself: ``step()``).
    budget_s, budget_left_s : float
        The step budget (``TubeMPCConfig.step_budget``; NaN without one) and the time
        left of it when the thrust was returned (negative: over budget).
    cut_short : bool
        The budget ended a solve early (fewer SQP iterations, a QP at its time limit,
        or the cold start still running across steps).
    p1_preparation_s, p2_preparation_s : float
        Shift, linearisation and QP data writes of Problem 1 / 2 (before the
        measurement).
    p1_feedback_s, p2_feedback_s : float
        Insertion of the initial state, the QP solve and the unpacking of the
        solution.
    p1_qp_wall_s, p2_qp_wall_s : float
        Our wall time around the back-end call.
    p1_qp_solver_s, p2_qp_solver_s : float
        The time the solver reports for that call.
    p1_lq_s, p2_lq_s : float
        Wall time of the step's Riccati solves of Problem 1 / 2 (``p1_lq_solve``,
        ``p2_lq_solve``), taken or not, with Problem 2's preparation of it: our own QP
        solver's time, part of neither ``p*_qp_wall_s`` nor ``qp_update_s``.
    qp_update_s : float
        Wall time of this step inside the QP solvers' own data-update calls, both problems
        and phases, and the cold start's solvers' where the step used them
        (:attr:`solvers.QPBackend.update_wall_s`: OSQP's and Clarabel's update calls, their
        matrix refactorisation included; our copies into their arrays are not); part of
        ``total_s``.
    p1_status, p2_status : str
        Status of the last QP solve of Problem 1 / 2: one of ``"solved"``,
        ``"solved_inaccurate"``, ``"max_iter"``, ``"time_limit"``,
        ``"primal_infeasible"``, ``"dual_infeasible"``, ``"numerical_error"``
        (:class:`solvers.QPStatus`), or ``""`` when the problem was not solved.
        Comparison controllers with one QP fill ``p1_*`` only.
    p1_iterations, p2_iterations : int
        Solver iterations of the last QP solve.
    p1_sqp_iterations, p2_sqp_iterations : int
        SQP iterations (QP solves) of this step: 1 for a real-time iteration.
    p1_fallback, p2_fallback : bool
        Problem 1 / 2 kept its shifted previous plan instead of this solve's.
    p1_rescued : bool
        Problem 1's solve failed and the cold start's own solver solved the instant's
        Problem 1 instead (``TubeMPCConfig.p1_rescue``): ``p1_status`` is the failed
        solve's, the times and iteration counts include the rescue's.
    p1_handed_over : bool
        Under a step budget, Problem 1 of this step was a real-time iteration of the cold
        start's problem (exact cones, interior point) instead of the own back-end's: one of
        the steps after a plan taken up from the cold start
        (``sqp_tube.cold_start.HANDOVER_STEPS``).
    p1_yielded : bool
        Under a step budget, Problem 1 of this step solved no QP and kept its plan shifted
        one stage, leaving the budget to Problem 2 after a Problem 2 QP that the budget cut
        short (``sqp_tube.controller.P1_YIELD_STEPS``): a decision of the budget, not a
        failed solve — not a fallback; the step is ``cut_short``, ``p1_status`` is
        ``"unsolved"``.
    p1_lq : bool
        Problem 1's QP of this instant was solved without the back-end, by the Riccati
        recursion with a small active set (``TubeMPCConfig.p1_lq_solve``,
        :class:`sqp_tube.ocp.active_lq.ActiveSetLQ`). ``p1_iterations`` is 0 and the QP times
        are 0: the recursion's time is the controller's own.
    p2_lq : bool
        Problem 2's QP of this instant was solved the same way (``TubeMPCConfig.p2_lq_solve``),
        its last stage's multipliers the least-norm ones. ``p2_iterations`` is 0 and the QP
        times are 0.
    p1_ipm, p2_ipm : bool
        Problem 1's / 2's QP of this instant (exact cones) was solved without the back-end, by
        the compiled stage-structured interior point (:class:`sqp_tube.ocp.cone_ipm.ConeInteriorPoint`,
        :class:`sqp_tube.ocp.tube_ipm.TubeInteriorPoint`). Its iterations and time are those of
        a QP solver's (``p1_iterations``, ``p1_qp_wall_s`` …).
    p1_ahead : bool
        Problem 1 of this instant was solved ahead, by :meth:`TubeMPC.initialize`
        (``TubeMPCConfig.initialize_lookahead``): the step took its plan up. ``p1_status``,
        ``p1_iterations`` and ``p1_sqp_iterations`` are that solve's; ``p1_qp_wall_s`` and
        ``p1_qp_solver_s`` are 0 (no solver ran in the step).
    p2_handed_over : bool
        Under a step budget, Problem 2 of this step was a real-time iteration with exact
        cones (interior point) instead of the own back-end's: one of the steps after a
        Problem 2 solve that failed (``sqp_tube.cold_start.P2_HANDOVER_STEPS``).
    tube_resized : bool
        Under a step budget that cannot hold Problem 2's hand-over, Problem 2 failed with the
        vehicle outside its tube, and the tube carried to the next step was re-sized to
        contain it (``tube_size_next``; :data:`sqp_tube.cold_start.TUBE_RESIZE_MARGIN`).
    p2_rescued : bool
        The same for Problem 2 (``TubeMPCConfig.p2_rescue``): its solve failed and the
        instant's Problem 2 with exact cones (the cold start's) was taken up instead.
    tube_size : float
        Tube size ``S(t_k)`` in force at this step.
    tube_size_next : float
        ``S(t_k + δ)`` from Problem 2's plan.
    tube_distance : float
        ``‖X̃_e(t_k) − Z_nom(t_k)‖_Q̄``.
    tube_violation : float
        ``tube_distance − tube_size`` (≤ 0 inside the tube).
    max_slack : float
        Largest constraint violation of the step, stage 0 included.
    max_slack_excl0 : float
        Largest slack of the QP solutions (stages 1 … N).
    nominal_cost : float
        Problem 1's cost at its solution.
    error_state : ndarray, shape (6,)
        Measured error state ``X̃_e(t_k)``.
    nominal_state : ndarray, shape (6,)
        Nominal error state ``Z_nom(t_k)``.
    nominal_plan : ndarray, shape (N1 + 1, 6)
        Problem 1's plan ``Z̄_0 … Z̄_N1``.
    nominal_inputs : ndarray, shape (N1, 3)
        Problem 1's inputs ``V̄_0 … V̄_{N1−1}``.
    ancillary_plan : ndarray, shape (N2 + 1, 6)
        Problem 2's states ``X_0 … X_N2``.
    ancillary_inputs : ndarray, shape (N2, 3)
        Problem 2's inputs ``U_0 … U_{N2−1}``.
    tube_plan : ndarray
        Problem 2's tube sizes ``S_0 … S_N2``.
    """

    t: float = 0.0
    tau: np.ndarray | None = None
    fallback: bool = False
    fallback_reason: str = ""
    bad_measurement: bool = False
    saturated: bool = False
    off_grid: bool = False
    reprepared: bool = False
    preparation_s: float = 0.0
    feedback_s: float = 0.0
    total_s: float = 0.0
    thrust_s: float = 0.0
    prepare_call_s: float = 0.0
    budget_s: float = float("nan")
    budget_left_s: float = float("nan")
    cut_short: bool = False
    p1_preparation_s: float = 0.0
    p1_feedback_s: float = 0.0
    p1_qp_wall_s: float = 0.0
    p1_qp_solver_s: float = 0.0
    qp_update_s: float = 0.0
    p1_status: str = ""
    p1_iterations: int = 0
    p1_sqp_iterations: int = 0
    p2_preparation_s: float = 0.0
    p2_feedback_s: float = 0.0
    p2_qp_wall_s: float = 0.0
    p2_qp_solver_s: float = 0.0
    p1_lq_s: float = 0.0
    p2_lq_s: float = 0.0
    p2_status: str = ""
    p2_iterations: int = 0
    p2_sqp_iterations: int = 0
    p1_fallback: bool = False
    p2_fallback: bool = False
    p1_rescued: bool = False
    p1_handed_over: bool = False
    p1_ahead: bool = False
    p1_yielded: bool = False
    p1_lq: bool = False
    p2_lq: bool = False
    p1_ipm: bool = False
    p2_ipm: bool = False
    p2_handed_over: bool = False
    tube_resized: bool = False
    p2_rescued: bool = False
    tube_size: float = 0.0
    tube_size_next: float = 0.0
    tube_distance: float = 0.0
    tube_violation: float = 0.0
    max_slack: float = 0.0
    max_slack_excl0: float = 0.0
    nominal_cost: float = 0.0
    error_state: np.ndarray | None = None
    nominal_state: np.ndarray | None = None
    nominal_plan: np.ndarray | None = None
    nominal_inputs: np.ndarray | None = None
    ancillary_plan: np.ndarray | None = None
    ancillary_inputs: np.ndarray | None = None
    tube_plan: np.ndarray | None = None

    def set_solve(self, problem: int, timing) -> None:
        """The outcome of problem ``problem``'s (1 or 2) solve: ``p{n}_qp_wall_s``,
        ``p{n}_qp_solver_s``, ``p{n}_status``, ``p{n}_iterations``, ``p{n}_sqp_iterations``
        from its :class:`~sqp_tube.ocp.problem.PhaseTiming` (one place for the columns).

        Parameters
        ----------
        problem : {1, 2}
            Problem 1 (nominal) or Problem 2 (ancillary).
        timing : PhaseTiming
            The problem's timing of this instant.
        """
        if problem == 1:
            self.p1_qp_wall_s, self.p1_qp_solver_s = timing.qp_wall_s, timing.qp_solver_s
            self.p1_status, self.p1_iterations = timing.status, timing.iterations
            self.p1_sqp_iterations = timing.sqp_iterations
            self.p1_lq, self.p1_lq_s, self.p1_ipm = timing.lq, timing.lq_s, timing.ipm
        else:
            self.p2_qp_wall_s, self.p2_qp_solver_s = timing.qp_wall_s, timing.qp_solver_s
            self.p2_status, self.p2_iterations = timing.status, timing.iterations
            self.p2_sqp_iterations = timing.sqp_iterations
            self.p2_lq, self.p2_lq_s, self.p2_ipm = timing.lq, timing.lq_s, timing.ipm


_DTYPES = {"float": np.float64, "int": np.int64, "bool": np.bool_}
#: Numeric fields (float, int, bool) of :class:`StepRecord`.
SCALAR_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(StepRecord) if f.type in _DTYPES)
#: Text fields: the QP statuses.
STATUS_FIELDS: tuple[str, ...] = ("p1_status", "p2_status")
_TEXT_FIELDS: tuple[str, ...] = (*STATUS_FIELDS, "fallback_reason")
#: Vector fields kept by every :class:`History`, with their component (column) names.
VECTOR_FIELDS: dict[str, tuple[str, ...]] = {
    "tau": THRUST_NAMES,
    "error_state": ERROR_STATE_NAMES,
    "nominal_state": NOMINAL_STATE_NAMES,
}
#: Plan fields, kept when ``History(plans=True)`` (their shapes come from the horizons).
PLAN_FIELDS: tuple[str, ...] = ("nominal_plan", "nominal_inputs", "ancillary_plan", "ancillary_inputs", "tube_plan")
_FIELD_TYPES = {f.name: f.type for f in fields(StepRecord)}


def require_pandas():
    """Import and return ``pandas``; an ``ImportError`` saying how to install it."""
    try:
        import pandas
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "DataFrames need pandas: pip install 'sqp_tube[data]' (or pip install pandas)"
        ) from exc
    return pandas


def _filled(shape: tuple[int, ...], dtype: Any) -> np.ndarray:
    """A new array of ``shape`` holding a column's fill value: NaN for floats, ``""`` for
    objects (text), else 0."""
    dtype = np.dtype(dtype)
    return np.full(shape, np.nan if dtype.kind == "f" else ("" if dtype.kind == "O" else 0), dtype=dtype)


class RingBuffer:
    """Preallocated ring buffer of named columns, each row of a fixed shape.

    Parameters
    ----------
    capacity : int
        Number of rows kept; older rows are overwritten.
    shapes : mapping of str to int or tuple of int
        Row shape of each column: ``()`` for a scalar, ``w`` or ``(w,)`` for a
        vector, any tuple for an array.
    dtypes : mapping of str to dtype, optional
        Per-column dtype (default ``float64``; ``object`` for text).

    Examples
    --------
    >>> log = RingBuffer(2, {"t": (), "d": 3})
    >>> for k in range(3):
    ...     log.append(t=k, d=[k, k, k])
    >>> log.column("t").tolist(), log.column("d").shape
    ([1.0, 2.0], (2, 3))
    """

    def __init__(
        self, capacity: int, shapes: Mapping[str, int | tuple[int, ...]], dtypes: Mapping[str, Any] | None = None
    ) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, int | np.integer) or capacity < 1:
            raise ValueError(f"capacity must be a positive integer, got {capacity!r}")
        self.capacity = int(capacity)
        self._cols: dict[str, np.ndarray] = {}
        dtypes = {} if dtypes is None else dict(dtypes)
        for name, shape in shapes.items():
            self.add_column(name, shape, dtypes.get(name, np.float64))
        self._next = 0
        self._count = 0

    def add_column(self, name: str, shape: int | tuple[int, ...], dtype: Any = np.float64) -> None:
        """Allocate a column (all rows, once); existing rows of it read as the fill value.

        Parameters
        ----------
        name : str
            Column name.
        shape : int or tuple of int
            Row shape (``()`` for a scalar).
        dtype : dtype, optional
            Element type (NaN-filled for floats, ``""`` for objects, else 0).
        """
        shape = (int(shape),) if isinstance(shape, int | np.integer) else tuple(int(s) for s in shape)
        self._cols[name] = _filled((self.capacity, *shape), dtype)

    def add_block(self, names: tuple[str, ...], dtype: Any = np.float64) -> np.ndarray:
        """Allocate scalar columns ``names`` of one dtype as the columns of one 2-D array,
        so that a row of them is written by one assignment; returns that array, shape
        ``(capacity, len(names))`` (the columns are views into it).

        Parameters
        ----------
        names : tuple of str
            Column names (new ones).
        dtype : dtype, optional
            Element type of all of them (filled as in :meth:`add_column`).
        """
        block = _filled((self.capacity, len(names)), dtype)
        for j, name in enumerate(names):
            self._cols[name] = block[:, j]
        return block

    @property
    def names(self) -> tuple[str, ...]:
        """The column names, in allocation order."""
        return tuple(self._cols)

    def row(self, name: str) -> np.ndarray | None:
        """The storage row that the next :meth:`commit` makes newest (a view), or ``None``.

        Parameters
        ----------
        name : str
            Column name.
        """
        col = self._cols.get(name)
        return None if col is None else col[self._next]

    def commit(self) -> None:
        """Make the row being written (see :meth:`row`) the newest one."""
        self._next = (self._next + 1) % self.capacity
        self._count = min(self._count + 1, self.capacity)

    def append(self, **values: Any) -> None:
        """Write one row: a value for every column (copied into the preallocated row).

        Parameters
        ----------
        **values
            One value per column, by name.
        """
        i = self._next
        for name, col in self._cols.items():
            col[i] = values[name]
        self.commit()

    def __len__(self) -> int:
        return self._count

    def clear(self) -> None:
        """Forget all rows (the storage is kept)."""
        self._next = self._count = 0

    def column(self, name: str) -> np.ndarray:
        """Values of one column, oldest first (a copy), shape ``(len(self), *row shape)``.

        Parameters
        ----------
        name : str
            Column name.
        """
        src = self._cols.get(name)
        if src is None:
            raise KeyError(f"unknown column {name!r}; known: {self.names}")
        if self._count < self.capacity:
            return src[: self._count].copy()
        return np.concatenate([src[self._next :], src[: self._next]])


class History:
    """The last ``capacity`` step records, in preallocated ring buffers.

    Keeps every scalar and text field of :class:`StepRecord`, the vectors of
    :data:`VECTOR_FIELDS` and, with ``plans=True``, the plans of
    :data:`PLAN_FIELDS`. A vector or plan row is allocated for all ``capacity``
    records the first time a record carries it (its shape follows the
    controller's horizons) and later records are copied into it with
    ``np.copyto``: appending does not allocate. A record without a vector
    field (``None``) reads as NaN in it.

    Parameters
    ----------
    capacity : int, optional
        Records kept (older ones are overwritten).
    plans : bool, optional
        Also keep the plans (``capacity × (N1 + N2) × 9`` floats or so).

    Examples
    --------
    >>> import numpy as np
    >>> h = History(capacity=3)
    >>> for i in range(5):
    ...     h.append(StepRecord(t=float(i), tau=np.full(3, i)))
    >>> len(h), h.column("t").tolist(), h.column("tau")[:, 0].tolist()
    (3, [2.0, 3.0, 4.0], [2.0, 3.0, 4.0])
    """

    def __init__(self, capacity: int = 10_000, *, plans: bool = True) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, int | np.integer) or capacity < 1:
            raise ValueError(f"capacity must be a positive integer, got {capacity!r}")
        self.capacity = int(capacity)
        self.plans = bool(plans)
        self._buf = RingBuffer(self.capacity, {})
        # the scalar and text fields in one 2-D block per dtype, a record's row of each
        # written by one C call (append runs inside every step): 25 -> 22 us in the closed loop
        groups: dict[Any, list[str]] = {}
        for name in SCALAR_FIELDS:
            groups.setdefault(_DTYPES[_FIELD_TYPES[name]], []).append(name)
        groups[object] = list(_TEXT_FIELDS)
        self._blocks = tuple(
            (self._buf.add_block(tuple(names), dtype), operator.attrgetter(*names)) for dtype, names in groups.items()
        )
        self._arrays = (*VECTOR_FIELDS, *(PLAN_FIELDS if self.plans else ()))
        self._get_arrays = operator.attrgetter(*self._arrays)
        #: ``(column, row shape)`` of every vector and plan field, once all exist (None before)
        self._known: tuple[tuple[np.ndarray, tuple[int, ...]], ...] | None = None

    def append(self, rec: StepRecord) -> None:
        """Copy one record into the next row (the oldest is overwritten when full).

        Parameters
        ----------
        rec : StepRecord
            The record of the step just taken.
        """
        buf = self._buf
        i = buf._next
        for block, get in self._blocks:
            block[i] = get(rec)
        values = self._get_arrays(rec)
        known = self._known
        if known is not None:  # every vector and plan column exists: copy what has its shape
            for (col, shape), value in zip(known, values, strict=True):
                if type(value) is not np.ndarray or value.shape != shape:
                    break  # (the general path rewrites the whole row, or refuses it)
                col[i] = value
            else:
                buf.commit()
                return
        self._append_arrays(i, values)
        buf.commit()

    def _append_arrays(self, i: int, values: tuple) -> None:
        """Row ``i`` of the vector and plan columns from ``values`` (in :attr:`_arrays`
        order), allocating a column at the first record that carries it; the columns and
        their row shapes are cached once all exist (:meth:`append`'s fast path)."""
        buf = self._buf
        cols = buf._cols
        for name, value in zip(self._arrays, values, strict=True):
            col = cols.get(name)
            if value is None:
                if col is not None:
                    col[i] = np.nan
                continue
            if not isinstance(value, np.ndarray):
                value = np.asarray(value)
            if col is None:
                buf.add_column(name, value.shape)
                col = cols[name]
            elif col.shape[1:] != value.shape:
                raise ValueError(f"StepRecord.{name} has shape {value.shape}, earlier records {col.shape[1:]}")
            col[i] = value
        if all(name in cols for name in self._arrays):
            self._known = tuple((cols[name], cols[name].shape[1:]) for name in self._arrays)

    def amend_last(self, rec: StepRecord, names: tuple[str, ...]) -> None:
        """Copy the scalar fields ``names`` of ``rec`` into the newest row again (for fields
        completed after :meth:`append`, e.g. the step time including the append itself).

        Parameters
        ----------
        rec : StepRecord
            The record appended last.
        names : tuple of str
            Scalar fields of :data:`SCALAR_FIELDS`.
        """
        buf = self._buf
        i = (buf._next - 1) % buf.capacity
        for name in names:
            buf._cols[name][i] = getattr(rec, name)

    def reserve(self, shapes: Mapping[str, tuple[int, ...]]) -> None:
        """Allocate the vector and plan rows of these shapes now (e.g. at a controller's
        construction) instead of at the first record that carries them: the first step
        then neither allocates nor touches fresh memory.

        Parameters
        ----------
        shapes : mapping of str to tuple of int
            Field name -> row shape; fields this history does not keep are ignored.
        """
        for name, shape in shapes.items():
            if name in self._arrays and self._buf.row(name) is None:
                self._buf.add_column(name, tuple(shape))

    def __len__(self) -> int:
        return len(self._buf)

    def clear(self) -> None:
        """Forget all records (the storage is kept)."""
        self._buf.clear()

    @property
    def fields(self) -> tuple[str, ...]:
        """The step-record fields kept so far (vectors and plans once a record carried them)."""
        return self._buf.names

    def column(self, name: str) -> np.ndarray:
        """Values of one field, oldest first (a copy): shape ``(len(self), *field shape)``.

        A vector field no record has carried yet gives shape ``(len(self), 0)``.

        Parameters
        ----------
        name : str
            A field of :class:`StepRecord`.
        """
        if name in self._buf._cols:
            return self._buf.column(name)
        if name in self._arrays:
            return np.full((len(self), 0), np.nan)
        raise KeyError(f"unknown step-record field {name!r}; known: {(*self._buf.names, *self._arrays)}")

    def to_pandas(self):
        """The kept records as a ``pandas.DataFrame``, oldest first, one row per step.

        Columns (:func:`history_columns`): every scalar and text field of
        :class:`StepRecord` under its own name; ``tau``, ``error_state`` and
        ``nominal_state`` split into the components of :data:`VECTOR_FIELDS`
        (NaN where a record had none); with ``plans=True`` one object column per
        plan field, each cell an array of that step's plan.

        Returns
        -------
        pandas.DataFrame

        Raises
        ------
        ImportError
            If pandas is not installed.
        """
        pd = require_pandas()
        n = len(self)
        data: dict[str, Any] = {}
        for name in (*SCALAR_FIELDS, *_TEXT_FIELDS):
            col = self._buf.column(name)
            data[name] = col.astype(str) if name in _TEXT_FIELDS else col
        for name, parts in VECTOR_FIELDS.items():
            values = self.column(name)
            for j, part in enumerate(parts):
                data[part] = values[:, j] if values.shape[1:] == (len(parts),) else np.full(n, np.nan)
        for name in PLAN_FIELDS if self.plans else ():
            values = self.column(name)
            cells = np.empty(n, dtype=object)
            for k in range(n):
                cells[k] = values[k] if values.ndim > 1 and values.shape[1] else None
            data[name] = cells
        return pd.DataFrame(data, columns=history_columns(self.plans))


def history_columns(plans: bool = True) -> list[str]:
    """Column names of :meth:`History.to_pandas`, in order.

    Parameters
    ----------
    plans : bool, optional
        Include the plan columns (:data:`PLAN_FIELDS`).
    """
    cols = [*SCALAR_FIELDS, *_TEXT_FIELDS]
    for parts in VECTOR_FIELDS.values():
        cols.extend(parts)
    if plans:
        cols.extend(PLAN_FIELDS)
    return cols
