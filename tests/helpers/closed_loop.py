"""A controller stepped in closed loop with the simulated plant (shared by the budget tests)."""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np

from sqp_tube.model import error_state
from sqp_tube.plant import Plant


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
