"""Problem 1's plans solved ahead by ``initialize()`` and by the first step without a budget
(``TubeMPCConfig.initialize_lookahead``, :mod:`sqp_tube.lookahead`): the run is the one
without them, step for step; under a budget it is the unbudgeted run; a step off their
schedule drops them."""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest

from sqp_tube import TubeMPC
from sqp_tube.plant import Plant
from sqp_tube.scenarios import paper_w1, paper_w2
from sqp_tube.simulation import simulate

LOOKAHEAD = 10


def _run(
    backend: str, mode: str, lookahead: int, budget: float | None = None, duration: float = 3.0,
    initialize: bool = True, watch=None,
):
    """paper-w2 (whose Problem 1 re-iterates at t = δ after the first plan) after
    ``initialize()`` (or without it), the controller's warnings ignored (its first plan keeps a slack),
    without a wall-clock QP limit, as the golden runs: a QP of ``initialize()`` that reaches
    the 50 ms ``qp_time_limit`` on a busy machine (Problem 2's OSQP QP around the converged
    plan takes 925–1770 iterations) is solved another way, and the run is another one. A
    fresh-clone CI run had the two compared runs' first thrusts — ``initialize()``'s alone —
    102 N apart."""
    sc = paper_w2().replace(duration=duration)
    cfg = sc.controller_config().replace(
        norm_mode=mode, initialize_lookahead=lookahead, step_budget=budget, qp_time_limit=None
    )
    ctrl = TubeMPC(sc.path, config=cfg, backend=backend)
    if watch is not None:
        watch(ctrl)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ctrl, sc, simulate(ctrl, sc, initialize=initialize)


@pytest.mark.parametrize(("backend", "mode"), [("osqp", "linearized"), ("clarabel", "soc")])
def test_the_plans_solved_ahead_are_the_steps_own(backend, mode):
    """The same thrust at every step (1e-9 N) and the same Problem 1 outcome as without the
    look-ahead; the steps of its instants carry ``p1_ahead`` and no QP time of Problem 1,
    and the re-iteration at t = δ is among them. A second run of the same controller
    (``simulate`` resets it) repeats the first, to OSQP's rounding after a reset — which,
    with Problem 2's Riccati solve, can tip one of its QPs right after the cold start from
    the Riccati solve to OSQP (their solutions 1e-5 apart): thrusts within 1e-3 of the
    actuator range (measured 8.5e-4 on paper-w2)."""
    _, _, own = _run(backend, mode, 0)
    ctrl, sc, ahead = _run(backend, mode, LOOKAHEAD)
    np.testing.assert_allclose(ahead.thrust, own.thrust, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ahead.nominal_states, own.nominal_states, rtol=0, atol=1e-12)
    flags = np.asarray(ahead.columns["p1_ahead"], dtype=bool)
    assert list(flags[: LOOKAHEAD + 2]) == [False] + [True] * LOOKAHEAD + [False]
    assert not np.any(flags[LOOKAHEAD + 1 :]) and not np.any(np.asarray(own.columns["p1_ahead"], dtype=bool))
    assert ahead.metrics()["p1_ahead"] == LOOKAHEAD and own.metrics()["p1_ahead"] == 0
    for name in ("p1_status", "p1_iterations", "p1_sqp_iterations", "p1_rescued", "p1_fallback"):
        assert list(ahead.columns[name]) == list(own.columns[name]), name
    assert own.columns["p1_sqp_iterations"][1] > 1  # (Problem 1 re-iterates at t = δ)
    window = slice(1, LOOKAHEAD + 1)
    assert np.all(np.asarray(ahead.columns["p1_qp_wall_s"])[window] == 0.0)
    solved_own = ~np.asarray(own.columns["p1_lq"], dtype=bool)[window]  # (else without a back-end)
    assert solved_own[0] and np.all(np.asarray(own.columns["p1_qp_wall_s"])[window][solved_own] > 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = simulate(ctrl, sc, initialize=True)
    span = ctrl.params.tau_max - ctrl.params.tau_min
    np.testing.assert_allclose(again.thrust / span, ahead.thrust / span, rtol=0, atol=1e-3)
    assert list(again.columns["p1_ahead"]) == list(ahead.columns["p1_ahead"])


def test_under_a_budget_after_initialize_the_run_is_the_unbudgeted_one():
    """A budget that cuts no QP short (20 ms) after ``initialize()``: with the plans solved
    ahead (the default), the run is the unbudgeted one thrust for thrust, and the steps
    solve no Problem 1 of their own in the look-ahead's window. (Without the look-ahead a
    budget that holds Problem 1's re-iteration at t = δ gives the unbudgeted run too:
    ``tests/test_step_budget.py::test_a_budget_that_does_not_bind_runs_as_no_budget``.)"""
    _, _, free = _run("osqp", "linearized", 20)
    _, _, budgeted = _run("osqp", "linearized", 20, budget=0.02)
    np.testing.assert_allclose(budgeted.thrust, free.thrust, rtol=0, atol=1e-6)
    assert not np.any(np.asarray(budgeted.columns["fallback"], dtype=bool))
    assert np.all(np.asarray(budgeted.columns["p1_ahead"], dtype=bool)[1:21])


def test_a_step_off_the_lookahead_schedule_drops_it():
    """A held step (a bad measurement at t = δ, ``on_bad_measurement="hold"``) leaves the
    nominal state where it was: the next step's instant is not the next plan's, the plans
    left are dropped and Problem 1 solves again from the last plan taken up — a plan
    inside its sets, the thrust finite and inside the limits."""
    sc = paper_w1()
    cfg = sc.controller_config().replace(norm_mode="linearized", on_bad_measurement="hold",
                                         initialize_lookahead=LOOKAHEAD)  # fmt: skip
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    ctrl.initialize(0.0, x)
    assert len(ctrl._ahead) == LOOKAHEAD
    recs, taus = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the held step warns (ControllerDegraded)
        for k in range(6):
            t = k * sc.dt
            tau = ctrl.step(t, np.full(6, np.nan) if k == 2 else x)
            recs.append(ctrl.last)
            taus.append(tau)
            x = plant.step(x, tau, t, sc.dt)
    assert recs[1].p1_ahead and recs[2].bad_measurement
    assert not any(r.p1_ahead for r in recs[3:]) and len(ctrl._ahead) == 0
    assert all(r.p1_status == "solved" and not r.p1_fallback for r in recs[3:])
    assert ctrl.p1.set_excess(ctrl.p1.z) <= ctrl.config.nominal_reiterate_tol
    taus = np.array(taus)
    assert np.all(np.isfinite(taus))
    assert np.all(taus <= ctrl.params.tau_max) and np.all(taus >= ctrl.params.tau_min)


@pytest.mark.parametrize(("backend", "mode"), [("osqp", "linearized"), ("clarabel", "soc")])
def test_the_first_step_without_initialize_solves_ahead(backend, mode):
    """Without ``initialize()`` and without a budget, the first step's cold start looks
    ahead as ``initialize()`` does: the run is the one without the look-ahead (thrusts
    within 1e-9 N, the same nominal states and Problem 1 outcomes), the steps of the next
    instants take their plans up — among them the re-iteration at t = δ — and the time
    is the first step's. Under a budget that holds the cold start and the look-ahead
    (1 s), the first step does the same, and the run is the unbudgeted one."""
    spent: list[float] = []

    def watch(ctrl):  # times the look-ahead in the run itself (not against another run's time)
        run_ahead = ctrl._run_ahead

        def timed(*args):
            t0 = time.perf_counter()
            run_ahead(*args)
            spent.append(time.perf_counter() - t0)

        ctrl._run_ahead = timed

    _, _, own = _run(backend, mode, 0, initialize=False)
    _, _, ahead = _run(backend, mode, LOOKAHEAD, initialize=False, watch=watch)
    np.testing.assert_allclose(ahead.thrust, own.thrust, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ahead.nominal_states, own.nominal_states, rtol=0, atol=1e-12)
    flags = np.asarray(ahead.columns["p1_ahead"], dtype=bool)
    assert list(flags[: LOOKAHEAD + 2]) == [False] + [True] * LOOKAHEAD + [False]
    assert not np.any(np.asarray(own.columns["p1_ahead"], dtype=bool))
    for name in ("p1_status", "p1_iterations", "p1_sqp_iterations", "p1_rescued", "p1_fallback"):
        assert list(ahead.columns[name]) == list(own.columns[name]), name
    assert own.columns["p1_sqp_iterations"][1] > 1  # (Problem 1 re-iterates at t = δ)
    window = slice(1, LOOKAHEAD + 1)
    assert np.all(np.asarray(ahead.columns["p1_qp_wall_s"])[window] == 0.0)
    first = np.asarray(ahead.columns["p1_feedback_s"])[0]
    assert len(spent) == 1 and first >= spent[0] > 0.0  # (the look-ahead's time is the first step's)
    _, _, budgeted = _run(backend, mode, LOOKAHEAD, budget=1.0, initialize=False)
    assert list(np.asarray(budgeted.columns["p1_ahead"], dtype=bool)) == list(flags)
    np.testing.assert_allclose(budgeted.thrust, own.thrust, rtol=0, atol=1e-9)


@pytest.mark.parametrize("bad", [-1, 2.5, True, "20"])
def test_the_lookahead_is_validated(bad):
    with pytest.raises(ValueError, match="initialize_lookahead"):
        paper_w1().controller_config().replace(initialize_lookahead=bad)
