"""Reliability, QP faults (issue 7, item 2): with every fault mode injected at random
into both problems, the paper's closed loops survive, the thrust stays finite and within
limits, each failure resets the warm start, and tracking recovers once the faults stop.

The figures (fault and fallback counts, errors during and after, RMS) come from
``bench/reliability.py --section faults``; these runs are the same, with fewer seeds.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

import solvers
from solvers.faults import FAULT_MODES, FaultInjectingBackend
from sqp_tube import ancillary_start, scenarios
from sqp_tube.controller import TubeMPC
from sqp_tube.plant import Plant

FAULTS_UNTIL = 10.0  # s: faults for t < 10 s, then off


class RecordingFaults(FaultInjectingBackend):
    """Every fault mode at ``rate``; logs each solve's outcome and each warm start's duals."""

    def __init__(self, inner, rate, seed):
        super().__init__(inner, rate, modes=FAULT_MODES, seed=seed)
        self.log: list[tuple[str, object]] = []

    def warm_start(self, z=None, y=None):
        self.log.append(("warm", None if y is None else np.array(y)))
        super().warm_start(z, y)

    def solve(self):
        try:
            res = super().solve()
        except Exception:
            self.log.append(("solve", False))
            raise
        self.log.append(("solve", bool(res.status.usable and np.all(np.isfinite(res.z)))))
        return res


def closed_loop(scenario, ctrl, backends=()):
    """20 s of the scenario; faults enabled for t < FAULTS_UNTIL. Returns error states,
    thrust and the step records' fallback flags."""
    dt = scenario.dt
    plant = Plant(ctrl.params, scenario.disturbance, scenario.plant_substeps)
    x = scenario.initial_state()
    n = scenario.n_steps
    err, taus, p1_fb, p2_fb = np.empty((n, 6)), np.empty((n, 3)), np.zeros(n, bool), np.zeros(n, bool)
    stale_y = []
    for k in range(n):
        t = k * dt
        for b in backends:
            b.enabled = t < FAULTS_UNTIL
        taus[k] = ctrl.step(t, x)
        rec = ctrl.last
        err[k], p1_fb[k], p2_fb[k] = rec.error_state, rec.p1_fallback, rec.p2_fallback
        if rec.p2_fallback:
            stale_y.append(ctrl.p2.y is None or bool(np.any(ctrl.p2.y)))
        if rec.p1_fallback:
            stale_y.append(ctrl.p1.y is None or bool(np.any(ctrl.p1.y)))
        x = plant.step(x, taus[k], t, dt)
    return err, taus, p1_fb, p2_fb, stale_y


@functools.cache
def fault_free(name):
    sc = scenarios.get(name)
    err, taus, *_ = closed_loop(sc, TubeMPC(sc.path, config=config(sc)))
    return err


def config(scenario):
    """The scenario's settings without the QP time limit: the only fallbacks are then the
    injected ones (a real time limit depends on the machine's load); without the rescue of
    Problem 1 by the cold start's solver, so that every injected fault reaches the fallback
    these tests are about (the rescue under faults: ``tests/test_p1_rescue.py``); and
    without Problem 1's own solves (``p1_lq_solve``: the Riccati solve and, with exact
    cones, the interior point, which take its QPs in and after the approach), so that its
    QPs reach the faulty back-end; the controllers then go without Problem 2's interior
    point too (:func:`own_solves_off`)."""
    return scenario.controller_config().replace(qp_time_limit=None, p1_rescue=False, p1_lq_solve=False)


def own_solves_off(ctrl: TubeMPC) -> TubeMPC:
    """``ctrl`` with Problem 2's compiled interior point detached (exact cones: it solves
    every QP of Problem 2 before the back-end), so that its QPs reach the faulty back-end."""
    ctrl.p2.use_interior_point(False)
    return ctrl


def position_error(err):
    return np.hypot(err[:, 0], err[:, 1])


@pytest.mark.parametrize("rate", [0.1, 0.5])
@pytest.mark.parametrize("name", ["paper-w1", "paper-w2"])
def test_random_faults_in_both_problems(name, rate):
    sc = scenarios.get(name)
    cfg = config(sc)
    made: list[RecordingFaults] = []

    def factory():
        b = RecordingFaults(solvers.get("clarabel", **cfg.qp_settings()), rate, seed=7 + len(made))
        made.append(b)
        return b

    ctrl = own_solves_off(TubeMPC(sc.path, config=cfg, backend=factory))
    err, taus, p1_fb, p2_fb, stale_y = closed_loop(sc, ctrl, made)  # no exception escapes

    # the thrust: finite and inside the actuator limits at every step
    assert np.all(np.isfinite(taus))
    assert np.all(taus <= ctrl.params.tau_max) and np.all(taus >= ctrl.params.tau_min)
    # faults hit both problems; every failure is a flagged fallback step
    p1, p2 = made
    assert p1.faults > 0 and p2.faults > 0
    if rate == 0.5:
        assert all(sum(b.counts[m] for b in made) > 0 for m in FAULT_MODES)
    assert p1_fb.sum() >= 1 and p2_fb.sum() >= 1
    t = np.arange(sc.n_steps) * sc.dt
    assert not p1_fb[t >= FAULTS_UNTIL].any() and not p2_fb[t >= FAULTS_UNTIL].any()
    print(
        f"\n{name} rate {rate:.0%}: faults P1 {p1.faults} P2 {p2.faults} "
        f"({ {m: p1.counts[m] + p2.counts[m] for m in FAULT_MODES} }); "
        f"fallback steps P1 {int(p1_fb.sum())} P2 {int(p2_fb.sum())}"
    )
    # after a failed solve, the next warm start carries no duals (an explicit zero reset:
    # OSQP would keep its own on y=None)
    for b in made:
        for (kind, ok), (nxt, y) in zip(b.log, b.log[1:], strict=False):
            if kind == "solve" and not ok:
                assert nxt == "warm" and y is not None and not np.any(y)
    assert not any(stale_y)
    # tracking recovers once the faults stop: after 15 s as close as without faults
    ref = fault_free(name)
    e, e0 = position_error(err), position_error(ref)
    late = t >= 15.0
    assert np.max(e[late]) <= np.max(e0[late]) + 0.02, (np.max(e[late]), np.max(e0[late]))
    assert np.max(np.abs(err[late, 2])) <= np.max(np.abs(ref[late, 2])) + 0.02
    # and stays bounded while they last (measured 0.22 m at 10 %, 0.49 m at 50 %)
    assert np.max(e[(t >= 2.0) & (t < FAULTS_UNTIL)]) < 1.0


def test_failed_cold_start_of_problem2_goes_warm(monkeypatch):
    """A failure of the first (cold, iterated) solve of Problem 2 is not retried cold:
    under random faults a cold retry needs cold_start_iterations clean solves in a row,
    so Problem 2 would fail nearly every step (with 50 % faults: 200 of 200 steps). (The
    Riccati solve that comes first without the back-end, :mod:`sqp_tube.ancillary_start`,
    is capped out here, so that the first solve is the faulty back-end's.)"""
    monkeypatch.setattr(ancillary_start, "P2_LQ_FIRST_ITERATIONS", 1)
    sc = scenarios.paper_w1().replace(duration=1.0)
    cfg = config(sc)
    made = []

    def factory():
        b = FaultInjectingBackend(solvers.get("clarabel", **cfg.qp_settings()), 1.0, modes=("nan",))
        b.enabled = len(made) == 1  # Problem 2
        made.append(b)
        return b

    ctrl = own_solves_off(TubeMPC(sc.path, config=cfg, backend=factory))
    x = sc.initial_state()
    ctrl.step(0.0, x)
    assert ctrl.last.p2_fallback and not ctrl.last.p1_fallback
    made[1].enabled = False
    ctrl.step(0.1, x)
    assert not ctrl.last.p2_fallback
    assert ctrl.last.p2_sqp_iterations == 1  # an RTI step from the shifted guess
