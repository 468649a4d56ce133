"""What the comparison controllers share: the ``TubeMPC`` interface and step contract.

:class:`BaselineController` gives every comparison controller the interface of
:class:`sqp_tube.TubeMPC` — ``step(t, x) -> τ``, ``prepare(t)``,
``feedback(t, x)``, ``reset()``, ``last``, ``history``, ``config``, ``params``,
``path``, ``name``, ``backend_name`` — and the same contract:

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

import math
import time

import numpy as np

from sqp_tube.controller import check_sample_time
from sqp_tube.model import check_state
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.records import History, RingBuffer, StepRecord

__all__ = ["BaselineController", "RingLog", "backend_label"]


def backend_label(spec) -> str:
    """Name of a back-end spec (a registry name or an instance)."""
    return spec if isinstance(spec, str) else getattr(spec, "name", type(spec).__name__)


#: The comparison controllers' logs are the step history's ring buffer.
RingLog = RingBuffer


class BaselineController:
    """Base of the comparison controllers (see the module docstring)."""

    name = "baseline"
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
        self.history = History(config.history_size)

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the run: warm starts, internal states, history."""
        self.last = StepRecord()
        self.history.clear()
        self._t_last: float | None = None
        self._tau_safe = np.zeros(3)
        self._prepared_t: float | None = None
        self._started = False
        self._rec = StepRecord()
        self._reset_state()

    @property
    def expected_time(self) -> float | None:
        """The next sampling instant the controller expects (last t + δ)."""
        return None if self._t_last is None else self._t_last + self.config.dt

    def _check_time(self, t) -> float:
        return check_sample_time(t, self._t_last)

    # -- phases ------------------------------------------------------------------------
    def prepare(self, t: float | None = None) -> None:
        """Preparation phase for the sampling instant ``t`` (default: last t + δ).

        Before the first measurement there is nothing to prepare; the first
        :meth:`feedback` then prepares itself.

        Parameters
        ----------
        t : float, optional
            The sampling instant being prepared (s); default the last one plus δ.
        """
        t = self.expected_time if t is None else self._check_time(t)
        if t is None or not self._started:
            self._prepared_t = None
            return
        t0 = time.perf_counter_ns()
        self._prepare(t, self._rec)
        self._rec.preparation_s = (time.perf_counter_ns() - t0) * 1e-9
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
        rec = self._rec
        try:
            t = self._check_time(t)
            x = check_state(x, "x")
            if x.shape != (6,):
                raise ValueError(f"x must have shape (6,), got {x.shape}")
        except ValueError as exc:
            if self.config.on_bad_measurement == "hold":
                return self._hold(t, str(exc), t_start)
            raise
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

    def step(self, t: float, x) -> np.ndarray:
        """One sampling instant: :meth:`prepare` then :meth:`feedback`; returns the thrust.

        Parameters
        ----------
        t : float
            Sampling instant (s); times must increase.
        x : array_like, shape (6,)
            Measured vehicle state ``[x, y, ψ, u, v, r]``.
        """
        return self.feedback(t, x)

    # -- internals ---------------------------------------------------------------------
    def _finish(self, rec: StepRecord) -> None:
        self.last = rec
        self.history.append(rec)
        self._rec = StepRecord()

    def _hold(self, t, reason: str, t_start: int) -> np.ndarray:
        rec = self._rec
        rec.t = float(t) if isinstance(t, int | float) and math.isfinite(float(t)) else float("nan")
        rec.tau = self._tau_safe.copy()
        rec.bad_measurement = True
        rec.fallback = True
        rec.fallback_reason = f"bad measurement: {reason}"
        rec.total_s = (time.perf_counter_ns() - t_start) * 1e-9
        self._finish(rec)
        return self._tau_safe.copy()

    # -- to implement ------------------------------------------------------------------
    def _reset_state(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _start(self, t: float, x: np.ndarray) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _prepare(self, t: float, rec: StepRecord) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _feedback(self, t: float, x: np.ndarray, rec: StepRecord) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _after(self, t: float, x: np.ndarray, rec: StepRecord, tau: np.ndarray) -> None:  # pragma: no cover
        raise NotImplementedError
