"""The step contract every controller obeys, implemented once.

:class:`ControllerBase` is the common base of :class:`sqp_tube.TubeMPC` and of the
comparison controllers (:class:`sqp_tube.baselines.base.BaselineController`). It
owns everything a step does that does not depend on the control law:

* the constructor's argument checks (a :class:`~sqp_tube.paths.Path`, an
  :class:`~sqp_tube.params.AUVParams`, the controller's config type);
* the per-step validation: the sampling time (:func:`check_sample_time`: a finite
  real number, later than the last step's) and the measurement
  (:func:`check_measurement`: real numbers only, finite, shape (6,));
* what a bad step does: ``ValueError`` or, with ``on_bad_measurement="hold"``, the
  last safe thrust held and the step flagged (:meth:`ControllerBase._hold`);
* the sampling grid: a step time off ``t_last + δ`` is a ValueError naming ``t`` and
  the expected time, or accepted and flagged (``on_time_gap="reanchor"``, and always in
  hold mode: :meth:`ControllerBase._check_time`);
* a hold that lasts longer than ``hold_limit_s`` gives way to zero thrust, with a
  :class:`~sqp_tube.health.ControllerDegraded` warning (:meth:`ControllerBase._hold`); a
  failing path is held as such (``"bad path: …"``), not as a bad measurement;
* the step record and history, the run's :attr:`ControllerBase.health` (fallback counts
  and the warnings of design §10), ``reset`` of the step state,
  :attr:`ControllerBase.expected_time` and ``step = feedback``.

The thrust leaves before the step's record is complete. What only the record needs (its
copies of the plans, its summaries, the history's row) is done after the return, when the
record is first read (:attr:`ControllerBase.last`, :attr:`ControllerBase.history`) or at the
start of the controller's next call, whichever comes first
(:meth:`ControllerBase._complete_pending`): the feedback phase of a loop that runs
``prepare()`` between the thrust and the next measurement, as real-time iterations do, no
longer waits for it. Its time is the record's (``total_s``); the call it ran in counts it in
its own ``thrust_s``, not in its ``total_s``.

A subclass implements ``prepare``, ``feedback`` (calling :meth:`_check_step`
first and :meth:`_bad_step` on a ``ValueError``) and ``_reset_state``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from sqp_tube.budget import StepBudget
from sqp_tube.health import Health
from sqp_tube.model import check_state
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.records import History, StepRecord

#: Record fields that :meth:`ControllerBase._finish` completes after the history copied the record.
_AMENDED = ("total_s", "thrust_s", "budget_left_s")
#: The field a record's completion after the thrust adds its time to (:meth:`ControllerBase._complete_pending`).
_COMPLETED = ("total_s",)

__all__ = ["ControllerBase", "PathError", "check_measurement", "check_sample_time", "GRID_TOL"]

_REAL_TYPES = (int, float, np.integer, np.floating)

#: Tolerance of the sampling grid, as a fraction of δ: a step at ``t`` with
#: ``|t − (t_last + δ)| > GRID_TOL δ`` is off the grid.
GRID_TOL = 1e-6


class PathError(ValueError):
    """The path's reference cannot be used at a step (not finite, or not defined there):
    the path failed, not the measurement."""


def check_sample_time(t, t_last: float | None) -> float:
    """``t`` as a float, checked: a finite real number, later than ``t_last`` (the last
    step's time, or None before the first); a ValueError naming ``t`` otherwise.

    Parameters
    ----------
    t : float
        The sampling instant (s).
    t_last : float or None
        The last step's time.

    >>> check_sample_time(0.1, 0.0)
    0.1
    >>> check_sample_time(0.0, 0.1)
    Traceback (most recent call last):
    ...
    ValueError: t must increase from step to step: got t=0.0 after t=0.1
    """
    if isinstance(t, bool) or not isinstance(t, _REAL_TYPES):
        raise ValueError(f"t must be a real number (s), got {t!r}")
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"t must be finite, got {t}")
    if t_last is not None and t <= t_last:
        raise ValueError(f"t must increase from step to step: got t={t} after t={t_last}")
    return t


def check_measurement(x) -> np.ndarray:
    """The measured vehicle state ``x`` as a float array of shape (6,), checked: real
    numbers only (numpy would silently drop an imaginary part, parse strings and take
    booleans), finite; a ValueError naming ``x`` otherwise.

    >>> check_measurement([0, 0, 0, 1, 0, 0]).dtype
    dtype('float64')
    >>> check_measurement([True] * 6)
    Traceback (most recent call last):
    ...
    ValueError: x must hold real numbers, got dtype bool
    """
    if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (6,) and math.isfinite(x.dot(x)):
        return x  # (the vehicle loop's usual measurement: nothing to convert)
    dtype = np.asarray(x).dtype
    if dtype.kind in "bcSUV":
        raise ValueError(f"x must hold real numbers, got dtype {dtype}")
    x = check_state(x, "x")
    if x.shape != (6,):
        raise ValueError(f"x must have shape (6,), got {x.shape}")
    return x


class ControllerBase:
    """What every controller shares (see the module docstring).

    Attributes
    ----------
    path, params, config
        The constructor's arguments (``config`` defaults to ``config_type()``).
    last : StepRecord
        Record of the latest step (completed on first access: module docstring).
    history : History
        Ring buffer of the scalar fields of the last ``config.history_size`` records (the
        latest one completed on access, as ``last``).
    health : Health
        Fallback counters of the run (``fallbacks``, ``consecutive``, ``last_reason``);
        it issues the :class:`~sqp_tube.health.ControllerDegraded` warnings.
    """

    name = "controller"
    #: The config class a subclass takes (checked by the constructor).
    config_type: type = object

    def __init__(self, path: Path, params: AUVParams | None, config) -> None:
        if not isinstance(path, Path):
            raise TypeError(f"path must be a sqp_tube.paths.Path, got {type(path).__name__}")
        params = AUVParams() if params is None else params
        config = self.config_type() if config is None else config
        if not isinstance(params, AUVParams):
            raise TypeError(f"params must be AUVParams, got {type(params).__name__}")
        if not isinstance(config, self.config_type):
            raise TypeError(f"config must be {self.config_type.__name__}, got {type(config).__name__}")
        self.path, self.params, self.config = path, params, config
        self._tau_min, self._tau_max = params.tau_min, params.tau_max
        self._history = History(config.history_size)
        #: The latest step's record while its completion is pending (:meth:`_complete_pending`).
        self._pending: StepRecord | None = None
        #: The time (s) the current call spent completing an earlier record (not its own).
        self._completed_s = 0.0
        self.health = Health(self.name, config.degraded_after)
        self._budget: StepBudget | None = None  # config.step_budget's, set by _use_budget
        self._deadline_ns: int | None = None  # the current budgeted call's deadline
        #: The QP back-ends of the controller's problems, set by the subclass once it has
        #: built them (reset by :meth:`reset`, their data updates timed per step).
        self._backends: tuple = ()

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the run: the step state, the history, the controller's own state and what its
        QP solvers carried over from solve to solve (:meth:`solvers.QPBackend.reset`): a run
        after ``reset()`` repeats a freshly built controller's."""
        self._pending = None  # (the run is forgotten: its last record with it)
        self._completed_s = 0.0
        self._last = StepRecord()
        self._history.clear()
        self._t_last: float | None = None
        self._tau_safe = np.zeros(3)
        self._prepared_t: float | None = None
        self._rec = StepRecord()
        self._held_steps = 0
        self.health.flush()  # the last run's held-back warnings, then its counters go
        self.health.reset()
        for backend in self._qp_backends():  # what the solvers carried over (OSQP's ρ)
            backend.reset()
        self._reset_state()
        self._update_mark = self._update_wall()

    def _qp_backends(self) -> tuple:
        """The QP back-ends the controller's steps update (:attr:`_backends`)."""
        return self._backends

    def _update_wall(self) -> float:
        """The back-ends' :attr:`~solvers.QPBackend.update_wall_s`, summed."""
        return sum([getattr(b, "update_wall_s", 0.0) for b in self._qp_backends()])  # (a list: no generator frame)

    def _reset_state(self) -> None:  # pragma: no cover - abstract
        """Forget the controller's own state (warm starts, observers, plans)."""
        raise NotImplementedError

    @property
    def last(self) -> StepRecord:
        """Record of the latest step (:class:`~sqp_tube.records.StepRecord`), completed if it
        was not yet (module docstring)."""
        return self.latest_record()

    def latest_record(self, complete: bool = True) -> StepRecord:
        """The latest step's record: as :attr:`last`, or with ``complete=False`` as it is, its
        completion left to the controller's next call or first read (the record object is the
        same: read it after that). For a loop that reads its records one step late, so that
        each call completes the record before it, as in a loop that reads none (the benchmarks'
        closed loops: :func:`sqp_tube.simulation.simulate`).

        Parameters
        ----------
        complete : bool, optional
            Complete a pending record first (default), as :attr:`last` does.
        """
        if complete:
            self._complete_pending()
        return self._last if self._pending is None else self._pending

    @property
    def history(self) -> History:
        """The records of the last ``config.history_size`` steps, the latest one completed if
        it was not yet (module docstring)."""
        self._complete_pending()
        return self._history

    @property
    def expected_time(self) -> float | None:
        """The next sampling instant the controller expects (last t + δ)."""
        return None if self._t_last is None else self._t_last + self.config.dt

    def step(self, t: float, x) -> np.ndarray:
        """One sampling instant: ``prepare`` then ``feedback``; returns the thrust.

        Parameters
        ----------
        t : float
            Sampling instant (s); times must increase.
        x : array_like, shape (6,)
            Measured vehicle state ``[x, y, ψ, u, v, r]``.
        """
        return self.feedback(t, x)

    def feedback(self, t: float, x) -> np.ndarray:  # pragma: no cover - abstract
        """Feedback phase: measured state ``x`` at time ``t`` → thrust ``[F_u, F_v, F_r]``.

        Parameters
        ----------
        t : float
            Sampling instant (s).
        x : array_like, shape (6,)
            Measured vehicle state ``[x, y, ψ, u, v, r]``.
        """
        raise NotImplementedError

    # -- validation --------------------------------------------------------------------
    def _check_time(self, t) -> float:
        """``t`` checked against the last step's time (:func:`check_sample_time`) and the
        sampling grid: off ``t_last + δ`` by more than :data:`GRID_TOL` δ it is a ValueError
        naming ``t`` and the expected time, or (``on_time_gap="reanchor"``, or hold mode)
        accepted with ``off_grid`` set in the step record."""
        t = check_sample_time(t, self._t_last)
        expected = self.expected_time
        off = expected is not None and abs(t - expected) > GRID_TOL * self.config.dt
        if off and self.config.on_time_gap == "raise" and not self._holds_bad_steps():
            raise ValueError(
                f"t = {t:.9g} s is off the sampling grid: expected t = {expected:.9g} s "
                f"(last step {self._t_last:.9g} s + δ = {self.config.dt:g} s); "
                "set on_time_gap='reanchor' to accept such steps"
            )
        self._rec.off_grid = off  # the feedback's own time decides, not a prepare()'s
        return t

    def _check_step(self, t, x) -> tuple[float, np.ndarray]:
        """The step's ``(t, x)``, checked (:func:`check_sample_time`, :func:`check_measurement`)."""
        return self._check_time(t), check_measurement(x)

    def _holds_bad_steps(self) -> bool:
        return self.config.on_bad_measurement == "hold"

    # -- records -----------------------------------------------------------------------
    def _end_record(self, rec: StepRecord) -> None:
        """The step state that ``rec`` ends, before the thrust is returned: a fresh record for
        the next step, the held-step count, the health counters (their warnings with the step
        that caused them)."""
        self._rec = StepRecord()
        if not (rec.bad_measurement or rec.fallback_reason.startswith("bad path")):
            self._held_steps = 0
        self.health.record(rec.t, rec.fallback, rec.fallback_reason)

    def _keep_record(self, rec: StepRecord) -> None:
        """``rec`` as :attr:`last` and in the history."""
        self._last = rec
        self._history.append(rec)

    def _complete_record(self, rec: StepRecord) -> None:
        """The fields of ``rec`` that the controller fills after the thrust was returned
        (none here; :meth:`_complete_pending` calls it before the record is kept)."""

    def _complete_pending(self) -> float:
        """Complete the latest step's record if it is pending (module docstring): its fields
        (:meth:`_complete_record`), the back-ends' update time since the step before, the
        record kept. Its time is added to the record's ``total_s``. Returns that time (s; 0 if
        nothing was pending)."""
        rec = self._pending
        if rec is None:
            return 0.0
        self._pending = None
        t0 = time.perf_counter_ns()
        self._complete_record(rec)
        wall = self._update_wall()  # (the back-ends' data updates since the last step)
        rec.qp_update_s, self._update_mark = wall - self._update_mark, wall
        self._keep_record(rec)
        spent = (time.perf_counter_ns() - t0) * 1e-9
        rec.total_s += spent
        self._history.amend_last(rec, _COMPLETED)
        return spent

    def _complete_in_call(self) -> None:
        """At the start of a call: the latest step's record completed if it is pending, its
        time noted as this call's (:attr:`_completed_s`, part of this call's ``thrust_s``, not
        of its ``total_s``; a call that raised leaves no such time to the next one)."""
        self._completed_s = self._complete_pending()

    def _call_times(self, rec: StepRecord, t_start: int, end: int) -> None:
        """``rec.thrust_s``, the call's latency from its entry ``t_start`` to ``end``
        (``perf_counter_ns``), and ``rec.total_s``, that time without the completion of an
        earlier record at the call's start (:meth:`_complete_in_call`), which is that record's."""
        rec.thrust_s = (end - t_start) * 1e-9
        rec.total_s = rec.thrust_s - self._completed_s
        self._completed_s = 0.0

    def _finish(self, rec: StepRecord) -> int:
        """Keep the record of a held step now (``last``, the history, the health counters).

        This bookkeeping runs before the thrust is returned, so it is part of the step:
        its time is added to ``rec.total_s`` and ``rec.thrust_s`` (and taken from
        ``rec.budget_left_s``) and the history's copy amended. Returns the ``perf_counter_ns``
        time at its end.
        """
        t0 = time.perf_counter_ns()
        self._end_record(rec)
        self._keep_record(rec)
        end = time.perf_counter_ns()
        own = (end - t0) * 1e-9
        rec.total_s += own
        rec.thrust_s += own
        rec.budget_left_s -= own  # NaN without a budget stays NaN
        self._history.amend_last(rec, _AMENDED)
        return end

    def _refuse_short_budget(
        self, seconds: float, ws, before, floor_s: float, what: str, rest: str, how: str,
        timed: tuple[float, ...] = (), solves: int = 2,
    ) -> None:  # fmt: skip
        """Refuse (ValueError naming ``step_budget``) a budget of ``seconds`` that is shorter
        than the QP of workspace ``ws`` (``what``) on its construction data plus ``floor_s``:
        its least CPU time over ``timed`` (solves the caller timed already) and ``solves``
        more here, each after ``before()``, counting only usable ones. CPU time, not wall
        time: other programs' load and preemption at construction do not count, the work
        does. ``rest``: what else a step needs; ``how``: how to measure a step."""
        qp_cpu = list(timed)
        for _ in range(solves):
            before()
            cpu = time.thread_time_ns()
            if ws.solve().usable:
                qp_cpu.append((time.thread_time_ns() - cpu) * 1e-9)
        if qp_cpu and seconds < min(qp_cpu) + floor_s:
            raise ValueError(
                f"{type(self.config).__name__}.step_budget={seconds:g} s cannot be kept: {what} alone takes "
                f"{1e3 * min(qp_cpu):.3g} ms of CPU here (its construction data, back-end {ws.backend.name!r}), "
                f"and a step also needs {rest}; measure what a step takes {how} and give a budget above it"
            )

    def _use_budget(self, budget: StepBudget | None) -> None:
        """The controller's step budget (``None``: none). Under a budget, the health warnings
        of a step are issued at the start of the next budgeted call, inside its budget."""
        self._budget = budget
        if budget is not None:
            self.health.defer = True
            budget.on_enter = self.health.flush

    def _complete_step(
        self, t: float, rec: StepRecord, tau_sat: np.ndarray, t_start: int, t_thrust: int, prepared_here: bool,
        cut_short: bool,
    ) -> np.ndarray:  # fmt: skip
        """The end of every controller's step once its thrust ``tau_sat`` is known: the step
        state, ``rec``'s times and budget fields, the record pending (kept by
        :meth:`_complete_pending` after the return), and the budget's measured tail
        (``t_thrust`` on: what follows the thrust in this call). ``cut_short``: a solve of this
        step was ended by the budget. Returns ``tau_sat``."""
        self._t_last = t
        self._tau_safe = tau_sat
        self._prepared_t = None
        self._end_record(rec)
        self._pending = rec
        end = time.perf_counter_ns()
        self._call_times(rec, t_start, end)
        if not prepared_here:  # (its preparation ran in an earlier prepare() call)
            rec.total_s += rec.preparation_s
        budget = self._budget
        if budget is not None:
            rec.budget_s = budget.budget
            rec.budget_left_s = (self._deadline_ns - end) * 1e-9
            rec.cut_short = bool(rec.cut_short or cut_short)
            budget.tail.add((end - t_thrust) * 1e-9)
        spent = self._after_step(t)
        if spent:  # (the step's time, outside the budget's measured tail)
            rec.thrust_s += spent
            rec.total_s += spent
            rec.budget_left_s -= spent  # NaN without a budget stays NaN
        return tau_sat

    def _after_step(self, t: float) -> float:
        """Work a controller may do at the end of the step at ``t``, after the budget's tail
        was measured (none here); returns its time (s, 0 if none), which is added to the
        record's ``thrust_s`` and ``total_s`` and taken from its ``budget_left_s``."""
        return 0.0

    def _bad_step(self, t, exc: ValueError, t_start: int) -> np.ndarray:
        """A step whose input was bad: the held thrust with ``on_bad_measurement="hold"``,
        else ``exc`` re-raised."""
        if self._holds_bad_steps():
            return self._hold(t, str(exc), t_start, path=isinstance(exc, PathError))
        raise exc

    def _hold(self, t, reason: str, t_start: int, path: bool = False) -> np.ndarray:
        """Hold the last safe thrust and record the step as a bad measurement (or, for
        ``path=True``, a bad path). Past ``hold_limit_s`` of consecutive held steps (× δ)
        the thrust is zero instead, with one ControllerDegraded warning."""
        rec = self._rec
        real = isinstance(t, _REAL_TYPES) and not isinstance(t, bool)
        rec.t = float(t) if real and math.isfinite(float(t)) else float("nan")
        self._held_steps += 1
        held_s = self._held_steps * self.config.dt
        limit = self.config.hold_limit_s
        tau = self._tau_safe
        note = ""
        if held_s > limit:
            if (self._held_steps - 1) * self.config.dt <= limit:  # the step that crosses the limit
                self.health.hold_expired(rec.t, held_s, limit)
            tau = np.clip(np.zeros(3), self._tau_min, self._tau_max)
            note = f" (held > hold_limit_s = {limit:g} s: zero thrust)"
        rec.tau = tau.copy()
        rec.bad_measurement = not path
        rec.fallback = True
        rec.fallback_reason = f"{'bad path' if path else 'bad measurement'}: {reason}{note}"
        self._call_times(rec, t_start, time.perf_counter_ns())
        self._finish(rec)  # (kept now: a held step has nothing to complete after its thrust)
        return tau.copy()
