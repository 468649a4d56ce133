"""A Problem 2 QP cut short by the step budget: its last iterate is taken up when the
solver's own residuals put it close to the solution (``TubeMPCConfig.cut_short_tol``), and
the step falls back otherwise; the back-ends report those residuals where they can."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.qp import make

from solvers.base import QPStatus
from solvers.faults import FaultInjectingBackend
from solvers.problems import mpc_qp
from sqp_tube import TubeMPCConfig
from tests.helpers.faults import CutShortAt, faulty_run

BUDGET = 0.02  # generous: the faults decide, not the machine's load
AT = {3, 4}


def _dual_residual(case, res) -> float:
    P = case.P + case.P.T - np.diag(case.P.diagonal())  # (P is stored as its upper triangle)
    return float(np.max(np.abs(P @ res.z + case.q + case.A.T @ res.y)))


def test_osqp_reports_the_residuals_of_its_iterate():
    """Solved: the dual residual is that of the returned (z, y), the primal one within the
    tolerance. Cut short after its first iterations: finite residuals, larger."""
    case = mpc_qp(0, horizon=5, n_soft=2)
    backend = make("osqp")
    backend.setup(*case.data())
    res = backend.solve()
    assert res.status is QPStatus.SOLVED
    assert res.dual_residual == pytest.approx(_dual_residual(case, res), rel=1e-6, abs=1e-12)
    assert 0.0 <= res.primal_residual <= 1e-3
    short = make("osqp", time_limit=1e-7, options={"warm_starting": False, "check_termination": 1})
    short.setup(*case.data())
    cut = short.solve()
    assert cut.status is QPStatus.TIME_LIMIT
    assert np.isfinite(cut.primal_residual) and np.isfinite(cut.dual_residual)
    assert max(cut.primal_residual, cut.dual_residual) > max(res.primal_residual, res.dual_residual)


def test_backends_without_residuals_and_injected_faults_report_none():
    case = mpc_qp(0, horizon=3, n_soft=2)
    clarabel = make("clarabel")
    clarabel.setup(*case.data())
    res = clarabel.solve()
    assert np.isnan(res.primal_residual) and np.isnan(res.dual_residual)
    for mode in ("time_limit", "spend_time_limit", "max_iter"):
        faulty = FaultInjectingBackend(make("osqp", time_limit=1e-3), 1.0, modes=(mode,))
        faulty.setup(*case.data())
        res = faulty.solve()
        assert res.status in (QPStatus.TIME_LIMIT, QPStatus.MAX_ITER)
        assert np.isnan(res.primal_residual) and np.isnan(res.dual_residual)


def _cfg(**kw) -> TubeMPCConfig:
    from sqp_tube.scenarios import paper_w1

    return paper_w1().controller_config().replace(norm_mode="linearized", **kw)


def test_a_cut_short_iterate_close_to_the_solution_is_taken_up():
    """At the faulty steps Problem 2 reports time_limit with the converged solution as its
    last iterate and residuals of 1e-3: taken up (no fallback, the step flagged cut short),
    and the run is the fault-free run's, thrust for thrust."""
    _, clean, tau_clean = faulty_run(_cfg(step_budget=BUDGET), set(), problem=2, initialize=True)
    ctrl, recs, taus = faulty_run(
        _cfg(step_budget=BUDGET), AT, problem=2, initialize=True, wrap=lambda b, at: CutShortAt(b, at, 1e-3)
    )
    assert ctrl.p2.ws.cut_short_tol == ctrl.config.cut_short_tol == 1e-2
    for k in sorted(AT):
        r = recs[k]
        assert r.p2_status == "time_limit" and r.cut_short and not r.p2_fallback and not r.fallback
    np.testing.assert_allclose(taus, tau_clean, rtol=0, atol=1e-9)


@pytest.mark.parametrize("residual", [1.0, float("nan")])
def test_a_cut_short_iterate_far_from_the_solution_falls_back(residual):
    """Residuals above cut_short_tol (or unknown): the step falls back (shifted plan)."""
    ctrl, recs, taus = faulty_run(
        _cfg(step_budget=BUDGET), AT, problem=2, initialize=True, wrap=lambda b, at: CutShortAt(b, at, residual)
    )
    for k in sorted(AT):
        assert recs[k].p2_fallback and "P2 budget" in recs[k].fallback_reason
    assert np.all(np.isfinite(taus))


def test_cut_short_tol_zero_and_no_budget_never_take_a_cut_short_iterate():
    """``cut_short_tol=0`` turns the rule off; without a budget it does not apply (a time
    limit there is a failed solve: the rescue's, then the fallback's)."""
    _, recs, _ = faulty_run(
        _cfg(step_budget=BUDGET, cut_short_tol=0.0), AT, problem=2, initialize=True,
        wrap=lambda b, at: CutShortAt(b, at, 1e-3),
    )  # fmt: skip
    assert all(recs[k].p2_fallback for k in AT)
    ctrl, recs, _ = faulty_run(_cfg(), AT, problem=2, initialize=True, wrap=lambda b, at: CutShortAt(b, at, 1e-3))
    assert ctrl.p2.ws.cut_short_tol == 0.0
    assert all(recs[k].p2_rescued or recs[k].p2_fallback for k in AT)


def test_a_solve_outside_the_budget_never_takes_a_cut_short_iterate():
    """``initialize()`` of a budgeted controller runs outside the budget: its Problem 2 QP
    reporting ``time_limit`` (the ``qp_time_limit`` of a slow phase of the machine) with
    small residuals is a failed solve there, as without a budget — Problem 2 is then solved
    with exact cones — so that the budgeted run after ``initialize()`` starts as the
    unbudgeted one. (Before, the budgeted controller took that iterate up: Problem 2's
    plans after ``initialize()`` differed by 5e-4.)"""
    import solvers
    from sqp_tube import TubeMPC
    from sqp_tube.scenarios import paper_w1

    sc = paper_w1()
    firsts = {}
    for budget in (None, BUDGET):
        cfg = _cfg(step_budget=budget, p2_lq_solve=False)  # (the QP must reach the faulty back-end)
        made = []

        def factory(cfg=cfg, made=made):
            b = solvers.get("osqp", **cfg.qp_settings())
            if len(made) == 1:  # Problem 2's
                b = CutShortAt(b, set(), 1e-3)
            made.append(b)
            return b

        ctrl = TubeMPC(sc.path, config=cfg, backend=factory)
        made[1].enabled = True  # every Problem 2 QP of initialize() is cut short, close to its solution
        ctrl.initialize(0.0, sc.initial_state())
        made[1].enabled = False
        assert made[1].last_fault == "time_limit"
        firsts[budget] = (ctrl.p2.z.copy(), ctrl.step(0.0, sc.initial_state()))
    np.testing.assert_allclose(firsts[BUDGET][0], firsts[None][0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(firsts[BUDGET][1], firsts[None][1], rtol=0, atol=1e-9)
