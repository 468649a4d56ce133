"""A controller stepped in closed loop with the simulated plant (shared by the budget tests)."""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable

import numpy as np

from sqp_tube.model import error_state
from sqp_tube.plant import Plant


def watch_off_cpu(ctrl) -> list[float]:
    """Wrap ``ctrl.step`` so that each call appends to the returned list the time (s) its
    thread was not running during the call: wall time minus the thread's CPU time.

    A step budget bounds the controller's own work; on a shared machine the wall time of a
    step also holds the time the operating system gave the core to other programs, which no
    controller can keep within a budget (with a busy-loop beside a parallel test run, one
    20 ms-budget step took 21.3 ms of wall time). The tests check ``total_s − off-CPU``
    against the budget; ``bench/budget_faults.py`` and ``sqp-tube bench latency
    --step-budget`` measure the wall time itself, on an idle machine, with the others' CPU
    beside it."""
    off: list[float] = []
    step = ctrl.step

    def timed(t, x):
        w0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        try:
            return step(t, x)
        finally:
            off.append(max(0.0, ((time.perf_counter_ns() - w0) - (time.thread_time_ns() - c0)) * 1e-9))

    ctrl.step = timed
    return off


def within_budget(recs, off_cpu: list[float], budget: float, allowance: float = 0.2e-3) -> bool:
    """Every record's ``total_s``, less its step's off-CPU time (:func:`watch_off_cpu`), is at
    most ``budget + allowance``."""
    assert len(recs) == len(off_cpu)
    return all(r.total_s - off <= budget + allowance for r, off in zip(recs, off_cpu, strict=True))


def run_steps(ctrl, sc, steps: int, before_step: Callable[[int], None] | None = None, initialize: bool = False,
              quiet: bool = False) -> tuple[list, np.ndarray]:  # fmt: skip
    """``steps`` closed-loop steps of ``ctrl`` on scenario ``sc`` from its initial state
    (``initialize``: :meth:`TubeMPC.initialize` first; ``before_step(k)`` called before
    step ``k``; ``quiet``: the controller's warnings ignored). Every thrust is checked finite
    and inside the limits. Returns the step records and the error states."""
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    if initialize:
        ctrl.initialize(0.0, x)
    recs, errs = [], []
    with warnings.catch_warnings():
        if quiet:
            warnings.simplefilter("ignore")
        for k in range(steps):
            t = k * sc.dt
            if before_step is not None:
                before_step(k)
            tau = ctrl.step(t, x)
            recs.append(ctrl.last)
            assert np.all(np.isfinite(tau))
            assert np.all(tau >= ctrl.params.tau_min - 1e-9) and np.all(tau <= ctrl.params.tau_max + 1e-9)
            errs.append(error_state(x, sc.path.reference(t)))
            x = plant.step(x, tau, t, sc.dt)
    return recs, np.array(errs)
