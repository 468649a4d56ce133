"""The default cold start without a budget (``TubeMPCConfig.cold_start="converge"``).

The first step solves Problem 1 with the cold start's own solver (exact cones on Clarabel)
until its plan is usable, as ``initialize()`` does, whatever the controller's back-end.
The schedule it replaced (``cold_start="schedule"``: ``cold_start_iterations`` SQP
iterations on the controller's back-end) left OSQP's first plan outside its terminal set,
and the linearised closed loop kept that plan: cost 18.9 % (paper-w1) / 16.4 % (paper-w2)
below the converged NLP's (``docs/results/cold-start.md``).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sqp_tube import TubeMPC, TubeMPCConfig
from sqp_tube.cold_start import VIOL_TOL
from sqp_tube.scenarios import paper_w1, paper_w2
from sqp_tube.simulation import simulate

W1 = paper_w1()


def _config(scenario, **changes) -> TubeMPCConfig:
    # no wall-clock QP limit: the runs must not depend on the machine's load
    return scenario.controller_config().replace(norm_mode="linearized", qp_time_limit=None, **changes)


def test_the_default_is_converge_and_the_solver_is_built_at_construction() -> None:
    assert TubeMPCConfig().cold_start == "converge"
    ctrl = TubeMPC(W1.path, config=_config(W1), backend="osqp")
    assert ctrl._cold_solver is not None  # (its setup and kernels are not the first step's)
    assert ctrl._cold_solver.prob.ws.backend in ctrl._backends
    assert TubeMPC(W1.path, config=_config(W1, cold_start="schedule"), backend="osqp")._cold_solver is None


def test_first_step_takes_up_the_plan_initialize_finds() -> None:
    x0 = W1.initial_state()
    # (no look-ahead: it leaves Problem 1's QP data, whose bounds constraint_violation reads,
    # at the last instant solved ahead; the plan it restores is the one checked here)
    stepped = TubeMPC(W1.path, config=_config(W1, initialize_lookahead=0), backend="osqp")
    tau = stepped.step(0.0, x0)
    rec, p1 = stepped.last, stepped.p1
    assert not rec.fallback and not rec.p1_fallback
    assert np.all(np.isfinite(tau)) and np.all(tau <= stepped.params.tau_max) and np.all(tau >= stepped.params.tau_min)
    # inside its sets (paper-w1's first state reaches the terminal set at N1 = 7) and feasible
    assert p1.set_excess(p1.z) <= stepped.config.nominal_reiterate_tol
    assert p1.constraint_violation(p1.z) <= VIOL_TOL
    initialized = TubeMPC(W1.path, config=_config(W1, initialize_lookahead=0), backend="osqp")
    initialized.initialize(0.0, x0)
    np.testing.assert_array_equal(p1.z, initialized.p1.z)  # the same solver on the same problem
    # the schedule's plan leaves its sets (what the default replaced; measured 0.097)
    schedule = TubeMPC(W1.path, config=_config(W1, cold_start="schedule"), backend="osqp")
    schedule.step(0.0, x0)
    assert schedule.p1.set_excess(schedule.p1.z) > 10 * schedule.config.nominal_reiterate_tol


def test_the_schedule_follows_when_the_solver_finds_no_plan() -> None:
    x0 = W1.initial_state()
    ctrl = TubeMPC(W1.path, config=_config(W1), backend="osqp")
    ctrl._cold_solver.run = lambda *args: False  # the cold start's solver finds no usable plan
    ctrl.step(0.0, x0)
    schedule = TubeMPC(W1.path, config=_config(W1, cold_start="schedule"), backend="osqp")
    schedule.step(0.0, x0)
    assert not ctrl.last.p1_fallback
    assert ctrl.last.p1_sqp_iterations == schedule.last.p1_sqp_iterations
    np.testing.assert_allclose(ctrl.p1.z, schedule.p1.z, rtol=0, atol=1e-9)


@pytest.mark.parametrize("scenario", [paper_w1(), paper_w2()], ids=["paper-w1", "paper-w2"])
def test_linearised_closed_loop_matches_exact_cones(scenario) -> None:
    """OSQP with the cut + box runs the closed loop of Clarabel with exact cones (within
    1 % in cost; Clarabel's with cones is within 0.3 % of the converged NLP's,
    ``docs/results/cold-start.md``); with the schedule it did not (> 10 % below)."""
    cost = {}
    for label, backend, cfg in (
        ("converge", "osqp", _config(scenario)),
        ("schedule", "osqp", _config(scenario, cold_start="schedule")),
        ("cones", "clarabel", scenario.controller_config().replace(norm_mode="soc", qp_time_limit=None)),
    ):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = simulate(TubeMPC(scenario.path, config=cfg, backend=backend), scenario).metrics()
        assert m["fallbacks"] == 0 and m["thrust_within_limits"]
        cost[label] = m["closed_loop_cost"]
    assert cost["converge"] == pytest.approx(cost["cones"], rel=0.01)
    assert cost["schedule"] < 0.9 * cost["cones"]


def test_first_problem_2_is_solved_with_exact_cones() -> None:
    """Under the thrust hold on paper-w1, OSQP's own Problem 2 from the converged first plan
    fails (at ``qp_max_iter`` with adaptive ρ, a false primal infeasibility with the fixed ρ
    of ``P2_OSQP_OPTIONS``; Clarabel solves that QP) and the step fell back; the cold start's
    Problem 2 with exact cones solves it and Problem 2 takes that solution up."""
    x0 = W1.initial_state()
    cfg = _config(W1, prediction_hold="thrust")
    ctrl = TubeMPC(W1.path, config=cfg, backend="osqp")
    tau = ctrl.step(0.0, x0)
    rec, p2 = ctrl.last, ctrl.p2
    assert not rec.fallback and rec.p2_status == "solved"
    assert np.all(tau <= ctrl.params.tau_max) and np.all(tau >= ctrl.params.tau_min)
    assert p2.constraint_violation(p2.z) <= VIOL_TOL
    prob = ctrl._cold2_solver.prob  # the same instant solved again: the plan taken up is its solution
    w, y = prob.prepare(p2.ref, p2.z_bar, p2.v_bar, p2.s0, True)
    prob.insert_measurement(w, p2.x0)
    assert prob.solve_from(w, y, linearized=True, iterations=cfg.cold_start_converge_iterations).usable
    np.testing.assert_allclose(p2.z, prob.z, rtol=0, atol=1e-9)
    # without it, OSQP's own cold start of Problem 2 falls back
    own = TubeMPC(W1.path, config=cfg, backend="osqp")
    own._cold2_solver.solve_into = lambda p2, **limits: False
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (ControllerDegraded)
        own.step(0.0, x0)
    assert own.last.p2_fallback and own.last.p2_status in ("max_iter", "primal_infeasible")


def test_initialize_falls_back_on_problem_2_with_exact_cones() -> None:
    """``initialize()`` solves Problem 2 on the controller's back-end (the first step goes
    on from its solution and multipliers), with exact cones only if that fails."""
    x0 = W1.initial_state()
    # (Problem 2's QPs to the back-end: the Riccati solve takes initialize()'s QP too)
    cfg = _config(W1, cold_start="schedule", p2_lq_solve=False)
    ctrl = TubeMPC(W1.path, config=cfg, backend="osqp")
    assert ctrl._cold2_solver is None  # (built by initialize() on first use)
    ctrl.initialize(0.0, x0)
    assert ctrl._cold2_solver is not None and ctrl.p2.timing.usable
    assert ctrl.p2.timing.iterations > 100  # ADMM iterations: OSQP's own solve
    assert ctrl._cold2_solver.prob.ws.backend in ctrl._backends
    ctrl.step(0.0, x0)
    assert not ctrl.last.fallback
    failing = TubeMPC(W1.path, config=cfg, backend="osqp")
    calls = []
    failing.p2.solve_from = lambda *a, **k: calls.append(1) or failing.p2._out_of_time()
    failing.initialize(0.0, x0)
    assert calls and failing.p2.timing.usable and failing.p2.timing.status == "solved"
    clarabel = TubeMPC(W1.path, config=cfg.replace(norm_mode="soc"), backend="clarabel")
    clarabel.initialize(0.0, x0)
    assert clarabel._cold2_solver is None  # its own Problem 2 has the cones


def test_a_reiteration_without_a_budget_is_the_cold_start_solvers() -> None:
    """Under ω2 the converged first plan keeps the terminal slack the NLP keeps (0.0838): the
    next step re-iterates (``nominal_reiterate_tol``), and the cold start's solver does it
    (OSQP's first QP there needs 6 600–21 900 ADMM iterations, a rescue at ``qp_max_iter``)."""
    from sqp_tube.cold_start import ColdStartSolver
    from sqp_tube.plant import Plant

    sc = paper_w2()
    ctrl = TubeMPC(sc.path, config=_config(sc), backend="osqp")
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    x = plant.step(x, ctrl.step(0.0, x), 0.0, sc.dt)
    p1 = ctrl.p1
    assert p1.reiterates()  # the first plan left its sets
    z_nom1 = ctrl.nominal_state.copy()
    ctrl.step(sc.dt, x)
    rec = ctrl.last
    assert not rec.fallback and not rec.p1_rescued and rec.p1_status == "solved"
    assert p1.set_excess(p1.z) <= ctrl.config.nominal_reiterate_tol  # taken up: inside its sets
    again = ColdStartSolver(p1, ctrl._ref)
    again.start(sc.dt, ctrl._ref, z_nom1)
    assert again.run()
    np.testing.assert_allclose(p1.z, again.w, rtol=0, atol=1e-8)
    assert rec.p1_sqp_iterations == again.iterations
    # under a budget, or with the schedule, the controller's back-end re-iterates
    own = TubeMPC(sc.path, config=_config(sc, cold_start="schedule"), backend="osqp")
    own.initialize(0.0, sc.initial_state())
    own.step(0.0, sc.initial_state())
    assert own.p1.reiterates()


def test_problem_2_restores_its_osqp_step_size_before_each_linearisation() -> None:
    """Problem 2's OSQP ρ adapts within a solve and is set back to its setting
    (``P2_OSQP_OPTIONS``) before the next linearisation's matrix update
    (``OSQPBackend.rho_restore``): where a run's adaptive ρ stopped used to set every later
    QP's iterations, and a fixed ρ could not rescue a hard QP."""
    from sqp_tube.ancillary import P2_OSQP_OPTIONS

    sc = paper_w2().replace(duration=3.0)
    # (Problem 2's QPs to OSQP: with the Riccati solve they reach it only at the cold start)
    ctrl = TubeMPC(sc.path, config=_config(sc, p2_lq_solve=False), backend="osqp")
    b1, b2 = ctrl.p1.ws.backend, ctrl.p2.ws.backend
    rho0 = b2._ext.get_settings().rho
    assert rho0 == P2_OSQP_OPTIONS["rho"]
    assert b2.rho_restore and not b1.rho_restore
    assert b2._ext.get_settings().adaptive_rho and b1._ext.get_settings().adaptive_rho
    # (and one equilibration pass where Problem 1 has OSQP's MPC default, 3)
    assert b2._ext.get_settings().scaling == P2_OSQP_OPTIONS["scaling"] == 1
    assert b1._ext.get_settings().scaling == 3
    ext = b2._ext
    at_update, adapted = [], []

    class Spy:  # the extension, its matrix updates and solves watched
        def __getattr__(self, name):
            attr = getattr(ext, name)
            if name == "update_data_mat":
                def update(*args, **kwargs):
                    at_update.append(ext.get_settings().rho)
                    return attr(*args, **kwargs)
                return update
            if name == "solve":
                def solve(*args, **kwargs):
                    out = attr(*args, **kwargs)
                    if ext.info.rho_updates:
                        adapted.append(ext.get_settings().rho)
                    return out
                return solve
            return attr

    b2._ext = Spy()
    simulate(ctrl, sc)
    assert adapted and any(abs(r - rho0) > 1e-3 for r in adapted)  # ρ did move within solves
    assert at_update and all(r == rho0 for r in at_update)  # and each linearisation began at ρ0
    # the configuration's qp_options override it
    again = TubeMPC(sc.path, config=_config(sc, qp_options={"adaptive_rho": False}), backend="osqp")
    assert not again.p2.ws.backend._ext.get_settings().adaptive_rho
