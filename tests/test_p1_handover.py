"""Under a step budget, Problem 1 handed over to the cold start's problem (exact cones,
interior point) after a plan taken up from it (``sqp_tube.cold_start.HANDOVER_STEPS``):
which steps, what they solve, that a later out-of-time QP does not hand over, and that a
controller on exact cones never does it. The budget is generous (no test depends on the
machine's speed); the closed-loop effect is measured by ``bench/cold_start.py``."""

from __future__ import annotations

import warnings

import numpy as np

from sqp_tube import TubeMPC
from sqp_tube.cold_start import COLD_BACKEND, COLD_OPTIONS, HANDOVER_STEPS, ColdStartSteps
from sqp_tube.nominal import NominalProblem
from sqp_tube.plant import Plant
from sqp_tube.scenarios import paper_w1, paper_w2
from sqp_tube.simulation import simulate
from sqp_tube.steptime import HorizonReference
from tests.helpers.faults import faulty_run

BUDGET = 0.02


def _closed_loop(ctrl, sc, steps, initialize=True):
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    if initialize:
        ctrl.initialize(0.0, x)
    recs = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(steps):
            tau = ctrl.step(k * sc.dt, x)
            assert np.all(np.isfinite(tau))
            assert np.all(tau >= ctrl.params.tau_min - 1e-9) and np.all(tau <= ctrl.params.tau_max + 1e-9)
            recs.append(ctrl.last)
            x = plant.step(x, tau, k * sc.dt, sc.dt)
    return recs


def test_initialize_under_a_budget_hands_problem1_over(monkeypatch):
    """After ``initialize()`` the next HANDOVER_STEPS steps' Problem 1 is one real-time
    iteration of the exact-cone problem from Problem 1's shifted plan — the same solution
    as an independent solve of that QP — and then Problem 1 is its own back-end's again."""
    sc = paper_w2()
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET)
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    seen = []
    handed = ColdStartSteps._p1_handed_over

    def spy(self, t, ref, w1, deadline_ns, reserve_s):
        before = (t, ref.table.copy(), w1.copy(), self.nominal_state.copy())
        done = handed(self, t, ref, w1, deadline_ns, reserve_s)
        if done:
            seen.append(before + (self.p1.z.copy(),))
        return done

    monkeypatch.setattr(ColdStartSteps, "_p1_handed_over", spy)
    recs = _closed_loop(ctrl, sc, HANDOVER_STEPS + 4)
    flags = [r.p1_handed_over for r in recs]
    assert flags == [False] + [True] * HANDOVER_STEPS + [False] * 3
    for r in recs[1 : HANDOVER_STEPS + 1]:
        assert r.p1_status == "solved" and not r.p1_fallback
    # the hand-over's plan is the exact-cone RTI iteration, solved independently here
    own = NominalProblem(ctrl.params, cfg.replace(norm_mode="soc", qp_options=dict(COLD_OPTIONS)), COLD_BACKEND)
    assert len(seen) == HANDOVER_STEPS
    for t, table, w1, z0, z_taken in seen:
        ref = HorizonReference(t, table)
        own.setup(ref)
        own.set_instant(ref, z0)
        info = own.solve_from(w1, None)
        assert info.usable
        assert np.max(np.abs(own.z - z_taken)) < 1e-6


def test_the_handovers_are_counted():
    """``simulate`` carries the flag as a column, the metrics count it."""
    sc = paper_w2().replace(duration=0.8)
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = simulate(TubeMPC(sc.path, config=cfg, backend="osqp"), sc, initialize=True)
    assert list(np.asarray(res.columns["p1_handed_over"], dtype=bool)[: HANDOVER_STEPS + 2]) == (
        [False] + [True] * HANDOVER_STEPS + [False]
    )
    assert res.metrics()["p1_handovers"] == HANDOVER_STEPS


def test_a_problem1_solve_out_of_time_later_falls_back_without_a_handover():
    """The steps right after ``initialize()`` hand over; a Problem 1 QP that reports
    ``time_limit`` later under a budget falls back (the shifted plan) and the next steps
    are the own back-end's again — a hand-over there took Problem 2's time under faults.
    Without a budget the same fault is rescued instead."""
    cfg = paper_w1().controller_config().replace(norm_mode="linearized", step_budget=BUDGET)
    _, recs, taus = faulty_run(cfg, at={6}, steps=12, initialize=True, mode="time_limit")
    assert np.all(np.isfinite(taus))
    flags = [r.p1_handed_over for r in recs]
    assert flags == [False] + [True] * HANDOVER_STEPS + [False] * (12 - 1 - HANDOVER_STEPS)
    assert recs[6].p1_fallback and recs[6].p1_status == "time_limit"
    assert not any(r.p1_fallback for r in recs[7:])

    unbudgeted = cfg.replace(step_budget=None)
    _, recs, _ = faulty_run(unbudgeted, at={6}, steps=8, initialize=True, mode="time_limit")
    assert not any(r.p1_handed_over for r in recs)
    assert recs[6].p1_rescued and not recs[6].p1_fallback


def test_exact_cones_never_hand_over():
    """A controller whose Problem 1 has exact cones solves the cold start's problem already."""
    sc = paper_w1()
    cfg = sc.controller_config().replace(norm_mode="soc", step_budget=BUDGET)
    ctrl = TubeMPC(sc.path, config=cfg, backend="clarabel")
    recs = _closed_loop(ctrl, sc, 6)
    assert not any(r.p1_handed_over for r in recs)


def test_no_handover_without_room_for_it():
    """A hand-over runs only if HANDOVER_MARGIN times its measured time is left before
    Problem 2's reserve: with an estimate longer than any budget, Problem 1 stays on its
    own back-end (and the run is the one without hand-overs)."""
    sc = paper_w2()
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET)
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    ctrl._cold_solver.rti_s = 10 * BUDGET
    recs = _closed_loop(ctrl, sc, 6)
    assert not any(r.p1_handed_over for r in recs)
    assert all(r.p1_iterations > 0 for r in recs[1:])  # (the own back-end solved Problem 1)
