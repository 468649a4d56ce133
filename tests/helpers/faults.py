"""Closed loops whose Problem 1 or 2 back-end fails at chosen steps (shared by the rescue tests)."""

from __future__ import annotations

import warnings

import numpy as np

import solvers
from solvers.faults import FaultInjectingBackend
from sqp_tube import TubeMPC, TubeMPCConfig
from sqp_tube.plant import Plant
from sqp_tube.scenarios import paper_w1


class FailAt(FaultInjectingBackend):
    """A back-end failing (``mode``, by default ``max_iter``) at the steps whose index is in
    ``at``."""

    def __init__(self, inner, at, mode: str = "max_iter"):
        super().__init__(inner, 1.0, modes=(mode,), seed=0)
        self.at, self.enabled = set(at), False


class CutShortAt(FailAt):
    """A back-end that, at the steps in ``at``, reports ``time_limit`` with its inner (converged)
    solution as the last iterate and ``residual`` as both of its residuals: a solve cut short
    whose iterate is (``residual`` small) or is not (large, NaN) close to the solution."""

    def __init__(self, inner, at, residual: float):
        super().__init__(inner, at, "time_limit")
        self.residual = float(residual)

    def solve(self):
        res = super().solve()
        if self.last_fault == "time_limit":
            res.primal_residual = res.dual_residual = self.residual
        return res


def faulty_run(cfg: TubeMPCConfig, at, problem: int = 1, steps: int = 12, initialize: bool = False,
               quiet: bool = True, mode: str = "max_iter", wrap=None):  # fmt: skip
    """paper-w1 for ``steps`` steps on OSQP, Problem ``problem``'s back-end failing (``mode``)
    at the steps in ``at`` (``initialize``: :meth:`TubeMPC.initialize` first; ``quiet``: the
    controller's warnings ignored; ``wrap(backend, at)``: the failing wrapper instead of
    :class:`FailAt`). Returns the controller, the step records and the thrusts. Faults in
    Problem 1 run it with ``p1_lq_solve=False``, in Problem 2 with ``p2_lq_solve=False``:
    every one of its QPs reaches the failing back-end (with the Riccati solve, those it
    solves would not)."""
    sc = paper_w1()
    if problem == 1:
        cfg = cfg.replace(p1_lq_solve=False)
    else:
        cfg = cfg.replace(p2_lq_solve=False)
    made = []

    def factory():  # called for Problem 1, then Problem 2
        b = solvers.get("osqp", **cfg.qp_settings())
        if len(made) == problem - 1:
            b = FailAt(b, at, mode) if wrap is None else wrap(b, at)
        made.append(b)
        return b

    ctrl = TubeMPC(sc.path, config=cfg, backend=factory)
    failing = made[problem - 1]
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    if initialize:
        ctrl.initialize(0.0, x)
    recs, taus = [], []
    with warnings.catch_warnings():
        if quiet:
            warnings.simplefilter("ignore")  # the fallbacks warn (ControllerDegraded)
        for k in range(steps):
            failing.enabled = k in failing.at
            taus.append(ctrl.step(k * sc.dt, x))
            recs.append(ctrl.last)
            x = plant.step(x, taus[-1], k * sc.dt, sc.dt)
    return ctrl, recs, np.array(taus)
