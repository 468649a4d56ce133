"""The rescue of a failed Problem 1 solve by the cold start's own solver
(``TubeMPCConfig.p1_rescue``, design §10: before the fallback, without a step budget).

Under ω2 the QP of Problem 1 at the step after a converged first plan (``initialize()``)
needs 21 875 ADMM iterations; at OSQP's ``max_iter`` the step used to fall back and the
nominal followed the shifted first plan for good (closed-loop cost +40 % against the
converged NLP, ``docs/results/cold-start.md``). These tests pin what the rescue does
instead: the instant's Problem 1 solved by :class:`~sqp_tube.cold_start.ColdStartSolver`,
its plan taken up and the step flagged, and nothing of it under a budget.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from helpers.faults import faulty_run as _faulty_run

from sqp_tube import TubeMPC, TubeMPCConfig
from sqp_tube.cold_start import VIOL_TOL, ColdStartSolver
from sqp_tube.health import ControllerDegraded
from sqp_tube.plant import Plant
from sqp_tube.report import metrics_table
from sqp_tube.scenarios import paper_w1, paper_w2
from sqp_tube.simulation import simulate

W2 = paper_w2()


def w2_config(**changes) -> TubeMPCConfig:
    """paper-w2 on the linearised norms, without a wall-clock QP limit (so that the run
    does not depend on the machine's load), with ``cold_start="schedule"``: the default
    ``"converge"`` lets the cold start's solver do the re-iteration after the converged
    first plan, so that OSQP's QP never fails there; and with ``initialize_lookahead=0``:
    the steps solve their own Problem 1 (with plans solved ahead, the rescue of step 1 is
    ``initialize()``'s, ``tests/test_lookahead.py``); and with ``p1_lq_solve=False``: every
    QP of Problem 1 goes to OSQP (the Riccati and active-set solve takes the QP of step 1,
    exactly, where OSQP fails: :func:`test_the_rescued_closed_loop_is_the_converged_one`)."""
    changes.setdefault("cold_start", "schedule")
    changes.setdefault("initialize_lookahead", 0)
    changes.setdefault("p1_lq_solve", False)
    return W2.controller_config().replace(norm_mode="linearized", qp_time_limit=None, **changes)


def test_the_problem_after_a_converged_first_plan_is_rescued_under_w2() -> None:
    ctrl = TubeMPC(W2.path, config=w2_config(), backend="osqp")
    plant = Plant(ctrl.params, W2.disturbance, W2.plant_substeps)
    x = W2.initial_state()
    ctrl.initialize(0.0, x)
    x = plant.step(x, ctrl.step(0.0, x), 0.0, W2.dt)
    assert not ctrl.last.p1_rescued
    z_nom1 = ctrl.nominal_state.copy()
    tau = ctrl.step(W2.dt, x)
    rec = ctrl.last
    # OSQP's QP failed; the step is not a fallback but flagged as rescued
    assert rec.p1_rescued and rec.p1_status == "max_iter"
    assert not rec.p1_fallback and not rec.fallback and rec.fallback_reason == ""
    assert np.all(np.isfinite(tau))
    assert np.all(tau <= ctrl.params.tau_max) and np.all(tau >= ctrl.params.tau_min)
    # the plan taken up is the cold start's solver's on this instant, and feasible
    p1 = ctrl.p1
    assert p1.constraint_violation(p1.z) <= VIOL_TOL
    again = ColdStartSolver(p1, ctrl._ref)
    again.start(W2.dt, ctrl._ref, z_nom1)
    while not again.done and not again.failed:
        again.advance()
    np.testing.assert_allclose(p1.z, again.w, atol=1e-8)
    # the record counts the failed QP's and the rescue's iterations, and its time
    assert rec.p1_iterations > ctrl.config.qp_max_iter
    assert rec.p1_sqp_iterations >= 2


def test_the_rescued_closed_loop_is_the_converged_one() -> None:
    """With the rescue, OSQP after ``initialize()`` runs the closed loop of Clarabel with
    exact cones after ``initialize()`` (within 1 % in cost: −0.3 % from the converged NLP's,
    ``docs/results/cold-start.md``); without it, the fallback at step 1 costs > 25 %. With
    ``p1_lq_solve`` Problem 1's QP of step 1 is solved without OSQP, by the Riccati recursion
    and its active set: no rescue, no fallback, a closed loop no worse than the cones'."""
    runs = {}
    for label, backend, cfg in (
        ("lq", "osqp", w2_config(p1_lq_solve=True)),
        ("rescue", "osqp", w2_config()),
        ("fallback", "osqp", w2_config(p1_rescue=False)),
        ("cones", "clarabel", W2.controller_config().replace(norm_mode="soc", qp_time_limit=None)),
    ):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the fallback run warns (ControllerDegraded)
            runs[label] = simulate(TubeMPC(W2.path, config=cfg, backend=backend), W2, initialize=True)
    m = {k: r.metrics() for k, r in runs.items()}
    rescued = np.asarray(runs["rescue"].columns["p1_rescued"], dtype=bool)
    assert m["rescue"]["p1_rescues"] == int(rescued.sum()) >= 1
    assert m["rescue"]["fallbacks"] == 0 and m["fallback"]["fallbacks"] >= 1
    assert m["fallback"]["p1_rescues"] == m["cones"]["p1_rescues"] == m["lq"]["p1_rescues"] == 0
    assert m["lq"]["fallbacks"] == 0 and bool(runs["lq"].columns["p1_lq"][1])
    cost = {k: v["closed_loop_cost"] for k, v in m.items()}
    assert cost["rescue"] == pytest.approx(cost["cones"], rel=0.01)
    # not the fallback's +25 % and more: measured 5.619 against the cones' 5.801 (−3.1 %; exact
    # QPs on these cut + box norms, Clarabel's for both problems: 5.679; one real-time
    # iteration lags the converged NLP in the approach, docs/results/cold-start.md)
    assert cost["lq"] <= 1.01 * cost["cones"]
    assert cost["fallback"] > 1.25 * cost["cones"]
    table = metrics_table([runs["rescue"]])
    row = next(line for line in table.splitlines() if "Problem 1 rescued by the cold-start solver" in line)
    assert row.rstrip(" |").endswith(str(m["rescue"]["p1_rescues"]))


def faulty_run(cfg: TubeMPCConfig, at, steps: int = 12, initialize: bool = True, quiet: bool = True):
    """paper-w1 on OSQP, Problem 1 failing at the steps in ``at`` (:func:`helpers.faults.faulty_run`)."""
    return _faulty_run(cfg, at, problem=1, steps=steps, initialize=initialize, quiet=quiet)


def test_an_injected_problem_1_failure_is_rescued_or_falls_back() -> None:
    base = paper_w1().controller_config().replace(
        norm_mode="linearized", qp_time_limit=None, cold_start="schedule", initialize_lookahead=0
    )  # (the steps solve their own Problem 1 after initialize())
    at = (3, 7, 8)
    for rescue in (True, False):
        ctrl, recs, taus = faulty_run(base.replace(p1_rescue=rescue), at)
        assert np.all(np.isfinite(taus))
        assert np.all(taus <= ctrl.params.tau_max) and np.all(taus >= ctrl.params.tau_min)
        for k, rec in enumerate(recs):
            failed = k in at
            assert rec.p1_status == ("max_iter" if failed else "solved"), k
            assert rec.p1_rescued == (failed and rescue), k
            assert rec.p1_fallback == (failed and not rescue), k
            if rec.p1_fallback:
                assert rec.fallback_reason.startswith("P1 max_iter")


def test_no_rescue_under_a_step_budget() -> None:
    """Under a budget there is no time for the rescue's milliseconds: the shifted plan."""
    cfg = paper_w1().controller_config().replace(norm_mode="linearized", step_budget=0.05, initialize_lookahead=0)
    ctrl, recs, taus = faulty_run(cfg, (4,), steps=6)
    rec = recs[4]
    assert rec.p1_fallback and not rec.p1_rescued and rec.p1_status == "max_iter"
    assert not any(r.p1_rescued for r in recs)
    assert np.all(np.isfinite(taus))


def test_a_rescue_that_finds_no_usable_plan_falls_back(monkeypatch) -> None:
    def fails(self, deadline_ns=None, reserve_s=0.0):
        self.failed = True
        return False

    monkeypatch.setattr(ColdStartSolver, "advance", fails)
    cfg = paper_w1().controller_config().replace(norm_mode="linearized", qp_time_limit=None, cold_start="schedule")
    ctrl, recs, taus = faulty_run(cfg, (2,), steps=4, initialize=False)
    rec = recs[2]
    assert rec.p1_fallback and not rec.p1_rescued
    assert rec.p1_status == "max_iter" and rec.fallback_reason.startswith("P1 max_iter")
    assert np.all(np.isfinite(taus))
    assert not recs[3].p1_fallback  # the next step solves again


@pytest.mark.parametrize("bad", ["yes", 1, None])
def test_p1_rescue_must_be_a_bool(bad) -> None:
    with pytest.raises(ValueError, match="p1_rescue"):
        TubeMPCConfig(p1_rescue=bad)


def test_a_controller_that_keeps_rescuing_says_so() -> None:
    """Problem 1's QP failing ``degraded_after`` steps in a row: every step rescued, and one
    ControllerDegraded warning that names the rescue; a single rescue does not warn."""
    cfg = paper_w1().controller_config().replace(
        norm_mode="linearized", qp_time_limit=None, cold_start="schedule", initialize_lookahead=0
    )
    with pytest.warns(Warning) as caught:
        ctrl, recs, taus = faulty_run(cfg, range(2, 12), steps=12, quiet=False)
    assert all(r.p1_rescued for r in recs[2:]) and not any(r.fallback for r in recs)
    texts = [str(w.message) for w in caught if "p1_rescue" in str(w.message)]
    assert len(texts) == 1 and f"failed {cfg.degraded_after} steps in a row" in texts[0]
    assert issubclass(next(w.category for w in caught if "p1_rescue" in str(w.message)), ControllerDegraded)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one rescue: no warning
        faulty_run(cfg, (3,), steps=6, quiet=False)


def test_a_rescued_plan_that_leaves_its_sets_is_not_taken_up() -> None:
    """At N1 = N2 = 5 the terminal set is out of reach from the paper's first state (the
    design's reach check): the cold start's solver ends with the terminal slack active.
    Such a plan is not taken up (Problem 2 on OSQP fails on every step after it): the
    steps fall back exactly as without the rescue."""
    sc = paper_w1().replace(duration=2.0)
    runs, ctrls = {}, {}
    for rescue in (True, False):
        cfg = sc.controller_config().replace(
            n1=5, n2=5, norm_mode="linearized", qp_time_limit=None, p1_rescue=rescue, cold_start="schedule"
        )
        ctrls[rescue] = TubeMPC(sc.path, config=cfg, backend="osqp")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Problem 1's fallbacks warn
            runs[rescue] = simulate(ctrls[rescue], sc)
    solver = ctrls[True]._cold_solver  # built by the first rescue attempt
    assert solver is not None and solver.prob.set_excess(solver.w) > solver.set_tol
    on, off = (runs[k].columns for k in (True, False))
    assert not np.any(on["p1_rescued"]) and np.sum(on["p1_fallback"]) >= 1
    np.testing.assert_array_equal(on["p1_fallback"], off["p1_fallback"])
    np.testing.assert_allclose(runs[True].thrust, runs[False].thrust, rtol=0, atol=1e-9)
