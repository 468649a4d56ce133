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

from sqp_tube.control_base import ControllerBase
from sqp_tube.records import StepRecord

__all__ = ["BaselineController", "RingLog", "backend_label"]


def backend_label(spec) -> str:
    """Name of a back-end spec (a registry name or an instance)."""
    return spec if isinstance(spec, str) else getattr(spec, "name", type(spec).__name__)


class RingLog:
    """Preallocated ring buffer of named float columns (fixed width each).

    >>> log = RingLog(2, {"t": 1, "d": 3})
    >>> for k in range(3):
    ...     log.append(t=k, d=[k, k, k])
    >>> log.column("t").tolist()
    [1.0, 2.0]
    """

    def __init__(self, capacity: int, widths: dict[str, int]) -> None:
        self.capacity = int(capacity)
        self._cols = {name: np.zeros((self.capacity, w)) for name, w in widths.items()}
        self._next = 0
        self._count = 0

    def append(self, **values) -> None:
        i = self._next
        for name, col in self._cols.items():
            col[i] = values[name]
        self._next = (i + 1) % self.capacity
        self._count = min(self._count + 1, self.capacity)

    def __len__(self) -> int:
        return self._count

    def clear(self) -> None:
        self._next = self._count = 0

    def column(self, name: str) -> np.ndarray:
        """Values of one column, oldest first (a copy); width-1 columns are 1-D."""
        src = self._cols[name]
        data = src[: self._count] if self._count < self.capacity else np.roll(src, -self._next, axis=0)
        data = np.array(data)
        return data[:, 0] if data.shape[1] == 1 else data


class BaselineController(ControllerBase):
    """Base of the comparison controllers (see the module docstring)."""

    name = "baseline"

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the run: warm starts, internal states, history."""
        self._started = False
        super().reset()

    # -- phases ------------------------------------------------------------------------
    def prepare(self, t: float | None = None) -> None:
        """Preparation phase for the sampling instant ``t`` (default: last t + δ).

        Before the first measurement there is nothing to prepare; the first
        :meth:`feedback` then prepares itself. With ``on_bad_measurement="hold"`` a
        bad ``t`` does not raise here: :meth:`feedback` then holds the thrust and
        flags the step (as :meth:`sqp_tube.TubeMPC.prepare`).
        """
        self._prepared_t = None
        try:
            t = self.expected_time if t is None else self._check_time(t)
        except ValueError:
            if not self._holds_bad_steps():
                raise
            return
        if t is None or not self._started:
            return
        t0 = time.perf_counter_ns()
        self._prepare(t, self._rec)
        self._rec.preparation_s = (time.perf_counter_ns() - t0) * 1e-9
        self._prepared_t = t

    def feedback(self, t: float, x) -> np.ndarray:
        """Feedback phase: measured vehicle state ``x`` at time ``t`` → thrust (3,)."""
        t_start = time.perf_counter_ns()
        rec = self._rec
        try:
            t, x = self._check_step(t, x)
        except ValueError as exc:
            return self._bad_step(t, exc, t_start)
        rec.reprepared = self._prepared_t is not None and abs(self._prepared_t - t) > 1e-9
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
        self._t_last = t
        self._tau_safe = tau_sat
        self._prepared_t = None
        rec.total_s = (time.perf_counter_ns() - t_start) * 1e-9 + (0.0 if prepared_here else rec.preparation_s)
        self._finish(rec)
        return tau_sat

    # -- to implement ------------------------------------------------------------------
    def _start(self, t: float, x: np.ndarray) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _prepare(self, t: float, rec: StepRecord) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _feedback(self, t: float, x: np.ndarray, rec: StepRecord) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _after(self, t: float, x: np.ndarray, rec: StepRecord, tau: np.ndarray) -> None:  # pragma: no cover
        raise NotImplementedError
