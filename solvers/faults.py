"""Fault injection around any back-end, to test the controller's fallback path."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from solvers.base import QPBackend, QPResult, QPStatus, SOCBlocks

__all__ = ["FAULT_MODES", "FaultInjectingBackend", "InjectedFault"]

#: Every mode and what a faulty solve returns:
#: ``exception``  -> ``solve`` raises :class:`InjectedFault` (a RuntimeError);
#: ``infeasible`` -> PRIMAL_INFEASIBLE with NaN z;
#: ``nan``        -> NUMERICAL_ERROR with NaN z;
#: ``nan_solved`` -> NaN z labelled SOLVED (a lying solver: tests callers'
#:                   own finiteness checks);
#: ``time_limit`` / ``max_iter`` -> that status with the inner solve's z as
#:                   the "last iterate" (finite), its residuals unknown (NaN: not known
#:                   to be close to a solution);
#: ``spend_time_limit`` -> busy for the whole time limit of the solve (the one set by
#:                   :meth:`~solvers.base.QPBackend.set_time_limit`, else the settings'),
#:                   then TIME_LIMIT with the inner solve's z and unknown residuals: a
#:                   solver that runs out of time without a usable iterate, as the step
#:                   budget must survive.
FAULT_MODES = ("exception", "infeasible", "nan", "nan_solved", "time_limit", "max_iter", "spend_time_limit")


class InjectedFault(RuntimeError):
    """Raised by :meth:`FaultInjectingBackend.solve` in mode ``"exception"``."""


class FaultInjectingBackend(QPBackend):
    """Wrap ``inner`` and corrupt a random share ``rate`` of its solves.

    Parameters
    ----------
    inner : QPBackend
        The back-end doing the work; setup/update/warm_start delegate to it.
    rate : float
        Probability in [0, 1] that a solve is faulty.
    modes : sequence of str
        Fault modes drawn uniformly (subset of :data:`FAULT_MODES`); the default
        leaves out ``"nan_solved"``, which must be asked for explicitly.
    seed : int
        Seed of the fault schedule.  Two random numbers are drawn on every
        solve, faulty or not and whether ``enabled`` or not, so the schedule
        is a function of the solve index alone.

    Attributes
    ----------
    enabled : bool
        Switch injection off (or on again) mid-run.
    faults : int
        Number of faults injected so far.
    counts : dict of str to int
        Faults per mode.
    last_fault : str or None
        Mode of the last solve's fault, None if that solve was clean.
    """

    def __init__(
        self,
        inner: QPBackend,
        rate: float,
        modes: Sequence[str] = ("exception", "infeasible", "nan", "time_limit", "max_iter"),
        seed: int = 0,
    ) -> None:
        if not isinstance(inner, QPBackend):
            raise TypeError(f"inner must be a QPBackend, got {type(inner).__name__}")
        if not (0.0 <= float(rate) <= 1.0):
            raise ValueError(f"rate must be in [0, 1], got {rate!r}")
        modes = tuple(modes)
        unknown = [m for m in modes if m not in FAULT_MODES]
        if not modes or unknown:
            raise ValueError(f"modes must be a non-empty subset of {FAULT_MODES}, got {modes}")
        self.settings = inner.settings
        self.inner = inner
        self.rate = float(rate)
        self.modes = modes
        self.enabled = True
        self.faults = 0
        self.counts = dict.fromkeys(modes, 0)
        self.last_fault: str | None = None
        self._rng = np.random.default_rng(seed)
        self.name = f"faults({inner.name})"  # type: ignore[misc]
        self.supports_cones = inner.supports_cones  # type: ignore[misc]
        self.stateful = inner.stateful  # type: ignore[misc]
        self.supports_time_limit = inner.supports_time_limit  # type: ignore[misc]
        #: the time limit of the next solve (s): the inner settings', or the last set
        self.time_limit: float | None = inner.settings.time_limit

    @property
    def iterate_epoch(self) -> int:
        """The inner back-end's :attr:`QPBackend.iterate_epoch` (its iterate is the one
        that matters; a fault raised before the inner solve leaves it as it was)."""
        return self.inner.iterate_epoch

    @property
    def continues_from_last(self) -> bool:  # type: ignore[override]
        """The inner back-end's :attr:`QPBackend.continues_from_last` (known once it is set up)."""
        return self.inner.continues_from_last

    @property
    def update_wall_s(self) -> float:
        """The inner back-end's :attr:`QPBackend.update_wall_s` (updates are delegated)."""
        return self.inner.update_wall_s

    @property
    def n(self) -> int:
        """Number of variables of the inner back-end."""
        return self.inner.n

    @property
    def m(self) -> int:
        """Number of rows of the inner back-end."""
        return self.inner.m

    def setup(
        self,
        P: sp.csc_matrix | sp.csc_array,
        q: np.ndarray,
        A: sp.csc_matrix | sp.csc_array,
        l: np.ndarray,
        u: np.ndarray,
        cones: SOCBlocks | None = None,
    ) -> None:
        """Delegate to ``inner.setup``."""
        self.inner.setup(P, q, A, l, u, cones)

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
        """Delegate to ``inner.update``."""
        self.inner.update(
            q=q, l=l, u=u, P_data=P_data, A_data=A_data, cone_data=cone_data,
            cone_offset=cone_offset,
        )

    def warm_start(self, z: np.ndarray | None = None, y: np.ndarray | None = None) -> None:
        """Delegate to ``inner.warm_start``."""
        self.inner.warm_start(z, y)

    def reset(self) -> None:
        """Delegate to ``inner.reset`` (the fault schedule goes on)."""
        self.inner.reset()

    def set_time_limit(self, seconds: float | None) -> None:
        """Delegate to ``inner.set_time_limit``; remembered for ``spend_time_limit``."""
        self.inner.set_time_limit(seconds)
        self.time_limit = self.inner.settings.time_limit if seconds is None else float(seconds)

    def solve(self) -> QPResult:
        """Solve with ``inner``; on a faulty draw, corrupt the outcome per the mode."""
        draw = self._rng.random()
        pick = int(self._rng.integers(len(self.modes)))
        self.last_fault = None
        if not (self.enabled and draw < self.rate):
            return self.inner.solve()
        mode = self.modes[pick]
        self.faults += 1
        self.counts[mode] += 1
        self.last_fault = mode
        if mode == "exception":
            raise InjectedFault("injected QP solver fault")
        t0 = time.perf_counter_ns()
        res = self.inner.solve()
        if mode == "spend_time_limit":
            limit = self.time_limit if self.time_limit is not None else 0.05
            while time.perf_counter_ns() - t0 < limit * 1e9:
                pass
            res.status = QPStatus.TIME_LIMIT
            res.primal_residual = res.dual_residual = np.nan
            res.wall_time_s = (time.perf_counter_ns() - t0) * 1e-9
            return res
        nan_z = np.full(res.z.shape, np.nan)
        if mode == "infeasible":
            res.z, res.status, res.objective = nan_z, QPStatus.PRIMAL_INFEASIBLE, np.nan
        elif mode == "nan":
            res.z, res.status, res.objective = nan_z, QPStatus.NUMERICAL_ERROR, np.nan
        elif mode == "nan_solved":
            res.z, res.status, res.objective = nan_z, QPStatus.SOLVED, np.nan
        elif mode == "time_limit":
            res.status = QPStatus.TIME_LIMIT
        else:
            res.status = QPStatus.MAX_ITER
        res.primal_residual = res.dual_residual = np.nan  # (no fault's iterate is known to be usable)
        res.finite = False  # (the inner back-end's check was of the arrays before the fault)
        return res

    # the abstract hooks are never reached: every public method delegates
    def _setup(self, P, q, A, cones):  # pragma: no cover
        raise NotImplementedError

    def _update(self, q, bounds, P_data, A_data, cone_data, cone_offset):  # pragma: no cover
        raise NotImplementedError

    def _warm_start(self, z, y):  # pragma: no cover
        raise NotImplementedError

    def _solve(self):  # pragma: no cover
        raise NotImplementedError
