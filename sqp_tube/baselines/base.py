"""What the comparison controllers share: the ``TubeMPC`` interface and step contract.

:class:`BaselineController` gives every comparison controller the interface of
:class:`sqp_tube.TubeMPC` — ``step(t, x) -> τ``, ``prepare(t)``,
``feedback(t, x)``, ``reset()``, ``last``, ``history``, ``config``, ``params``,
``path``, ``name``, ``backend_name`` — and the same contract, from the same
implementation (:class:`sqp_tube.control_base.ControllerBase`):

* times must increase; a bad measurement raises ``ValueError`` or, with
  ``on_bad_measurement="hold"``, holds the last safe thrust (flagged);
* the thrust that leaves the controller is finite and inside ``[F_min, F_max]``
  (clipped here, ``StepRecord.saturated`` set when the clip moved it);
* timings (``preparation_s``, ``feedback_s``, ``total_s``) are measured with
  ``perf_counter_ns`` as :class:`TubeMPC` measures them: ``feedback_s`` is
  measurement → saturated thrust, bookkeeping afterwards is excluded.

A subclass implements ``_start`` (first measurement), ``_prepare`` (before the
measurement), ``_feedback`` (measurement → unsaturated thrust, filling the
record) and ``_after`` (bookkeeping), plus ``_reset_state``.
"""

from __future__ import annotations

import time

import numpy as np

from sqp_tube.budget import NO_BUDGET, StepBudget
from sqp_tube.control_base import ControllerBase
from sqp_tube.records import RingBuffer, StepRecord

__all__ = ["BaselineController", "RingLog", "backend_label"]


def backend_label(spec) -> str:
    """Name of a back-end spec (a registry name or an instance)."""
    return spec if isinstance(spec, str) else getattr(spec, "name", type(spec).__name__)


#: The comparison controllers' logs are the step history's ring buffer.
RingLog = RingBuffer


class BaselineController(ControllerBase):
    """Base of the comparison controllers (see the module docstring)."""

    name = "baseline"

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the run: warm starts, internal states, history."""
        self._started = False
        super().reset()

    def _init_problems(self, *problems) -> None:
        """The controller's problems, once built: their back-ends (reset by ``reset()``,
        their updates timed per step) and the step budget of ``config.step_budget`` (None
        without one), refused at construction for a back-end that cannot stop a solve at a
        time limit, and — as :class:`sqp_tube.TubeMPC` refuses it — when it is shorter than
        the step's last QP (``problems[-1]``, the one the thrust comes from;
        :meth:`~sqp_tube.control_base.ControllerBase._refuse_short_budget`); the back-ends
        are reset afterwards (``reset()`` follows)."""
        self._backends = tuple(prob.ws.backend for prob in problems)
        seconds = self.config.step_budget
        if seconds is None:
            return
        for prob in problems:
            backend = prob.ws.backend
            if not backend.supports_time_limit:
                raise ValueError(
                    f"{type(self.config).__name__}.step_budget={seconds}: the back-end {backend.name!r} cannot "
                    "stop a solve at a time limit; a budget needs 'osqp' or 'clarabel'"
                )
        from sqp_tube import controller  # (its floor, read at call time)

        last = problems[-1].ws
        self._refuse_short_budget(
            seconds, last, last.backend.reset, controller.TAIL_FLOOR_S, "the step's last QP",
            "the rest of its work", "(StepRecord.total_s, e.g. 'sqp-tube simulate --controller NAME')",
        )  # fmt: skip
        last.backend.reset()
        self._use_budget(StepBudget(seconds, p2_initial=0.3 * seconds))

    def _solve_limits(self, last: bool) -> dict:
        """Keywords of a budgeted solve: the deadline and what must still follow it (the
        record for the last solve of the step; the rest of the step for an earlier one)."""
        budget = self._budget
        if budget is None or self._deadline_ns is None:
            return {}
        reserve = budget.reserve_for_tail() if last else budget.reserve_for_p2()
        return {"deadline_ns": self._deadline_ns, "reserve_s": reserve}

    # -- phases ------------------------------------------------------------------------
    def prepare(self, t: float | None = None) -> None:
        """Preparation phase for the sampling instant ``t`` (default: last t + δ).

        Before the first measurement there is nothing to prepare; the first
        :meth:`feedback` then prepares itself. With ``on_bad_measurement="hold"`` a
        bad ``t`` does not raise here: :meth:`feedback` then holds the thrust and
        flags the step (as :meth:`sqp_tube.TubeMPC.prepare`).

        Parameters
        ----------
        t : float, optional
            The sampling instant being prepared (s); default the last one plus δ.
        """
        self._prepared_t = None
        start = time.perf_counter_ns()
        self._complete_pending()  # (the last step's record: its time is that record's)
        try:
            t = self.expected_time if t is None else self._check_time(t)
        except ValueError:
            if not self._holds_bad_steps():
                raise
            return
        if t is None or not self._started:
            return
        t0 = time.perf_counter_ns()
        budget = self._budget
        if budget is not None:
            self._deadline_ns = budget.deadline(t0)
        with budget or NO_BUDGET:
            self._prepare(t, self._rec)
        end = time.perf_counter_ns()
        self._rec.preparation_s = (end - t0) * 1e-9
        self._rec.prepare_call_s = (end - start) * 1e-9
        self._prepared_t = t

    def feedback(self, t: float, x) -> np.ndarray:
        """Feedback phase: measured vehicle state ``x`` at time ``t`` → thrust (3,).

        Parameters
        ----------
        t : float
            Sampling instant (s); times must increase.
        x : array_like, shape (6,)
            Measured vehicle state ``[x, y, ψ, u, v, r]``.
        """
        t_start = time.perf_counter_ns()
        budget = self._budget
        with budget or NO_BUDGET:
            return self._feedback_call(t, x, t_start)

    def _feedback_call(self, t, x, t_start: int) -> np.ndarray:
        self._complete_in_call()
        rec = self._rec
        budget = self._budget
        try:
            t, x = self._check_step(t, x)
        except ValueError as exc:
            return self._bad_step(t, exc, t_start)
        rec.reprepared = self._prepared_t is not None and abs(self._prepared_t - t) > 1e-9
        if budget is not None:
            self._deadline_ns = budget.deadline(t_start)
        prepared_here = False
        if not self._started or self._prepared_t is None or abs(self._prepared_t - t) > 1e-9:
            if not self._started:
                self._start(t, x)
                self._started = True
            t0 = time.perf_counter_ns()
            self._prepare(t, rec)
            rec.preparation_s = (time.perf_counter_ns() - t0) * 1e-9
            prepared_here = True
        t0 = time.perf_counter_ns()
        tau = np.asarray(self._feedback(t, x, rec), dtype=float)
        tau_sat = np.clip(tau, self._tau_min, self._tau_max)
        if not np.all(np.isfinite(tau_sat)):
            tau_sat = np.clip(np.nan_to_num(self._tau_safe), self._tau_min, self._tau_max)
            rec.fallback = True
            rec.fallback_reason = (rec.fallback_reason + " non-finite thrust").strip()
        t1 = time.perf_counter_ns()
        rec.feedback_s = (t1 - t0) * 1e-9
        rec.saturated = bool(np.any(np.abs(tau_sat - tau) > 1e-6 * (1.0 + np.abs(tau))))
        rec.t, rec.tau = t, tau_sat.copy()
        rec.fallback = bool(rec.fallback or rec.p1_fallback or rec.p2_fallback)
        rec.bad_measurement = False
        self._after(t, x, rec, tau_sat)
        return self._complete_step(t, rec, tau_sat, t_start, t1, prepared_here, "budget" in rec.fallback_reason)

    # -- to implement ------------------------------------------------------------------
    def _start(self, t: float, x: np.ndarray) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _prepare(self, t: float, rec: StepRecord) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _feedback(self, t: float, x: np.ndarray, rec: StepRecord) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _after(self, t: float, x: np.ndarray, rec: StepRecord, tau: np.ndarray) -> None:  # pragma: no cover
        raise NotImplementedError
