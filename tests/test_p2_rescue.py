"""The rescue of a failed Problem 2 solve with exact cones (``TubeMPCConfig.p2_rescue``).

Around a nominal plan that keeps a terminal slack (N1 below the terminal set's reach)
OSQP's Problem 2 reports primal infeasibility, falsely: Clarabel solves those QPs. Without
a budget such a solve is solved again by the cold start's Problem 2 with exact cones
(:class:`~sqp_tube.cold_start.AncillaryColdStart`) and its solution taken up, flagged.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from helpers.faults import faulty_run as _faulty_run

from sqp_tube import TubeMPC, TubeMPCConfig
from sqp_tube.cold_start import VIOL_TOL
from sqp_tube.health import ControllerDegraded
from sqp_tube.report import metrics_table
from sqp_tube.scenarios import paper_w1
from sqp_tube.simulation import simulate

W1 = paper_w1()


def faulty_run(cfg: TubeMPCConfig, at, steps: int = 10, initialize: bool = False, quiet: bool = True):
    """paper-w1 on OSQP, Problem 2 failing at the steps in ``at`` (:func:`helpers.faults.faulty_run`)."""
    return _faulty_run(cfg, at, problem=2, steps=steps, initialize=initialize, quiet=quiet)


def _config(**changes) -> TubeMPCConfig:
    return W1.controller_config().replace(norm_mode="linearized", qp_time_limit=None, **changes)


def test_an_injected_problem_2_failure_is_rescued_or_falls_back() -> None:
    at = (3, 6)
    for rescue in (True, False):
        ctrl, recs, taus = faulty_run(_config(p2_rescue=rescue), at)
        assert np.all(np.isfinite(taus))
        assert np.all(taus <= ctrl.params.tau_max) and np.all(taus >= ctrl.params.tau_min)
        for k, rec in enumerate(recs):
            failed = k in at
            assert rec.p2_status == ("max_iter" if failed else "solved"), k
            assert rec.p2_rescued == (failed and rescue), k
            assert rec.p2_fallback == (failed and not rescue), k
    # the rescued step's plan is the solution of that instant's Problem 2 with exact cones
    ctrl, recs, _ = faulty_run(_config(), (3,), steps=4)
    p2 = ctrl.p2
    assert p2.constraint_violation(p2.z) <= VIOL_TOL
    assert recs[3].p2_iterations > 0 and not recs[3].fallback and recs[3].fallback_reason == ""


def test_no_rescue_under_a_step_budget_or_with_cones() -> None:
    cfg = _config(step_budget=0.05)
    ctrl, recs, taus = faulty_run(cfg, (4,), steps=6)
    assert recs[4].p2_fallback and not recs[4].p2_rescued
    assert not any(r.p2_rescued for r in recs) and np.all(np.isfinite(taus))
    # a controller whose Problem 2 has exact cones already has nothing better to try
    cones = TubeMPC(W1.path, config=W1.controller_config().replace(qp_time_limit=None), backend="clarabel")
    assert cones._rescue_p2() is False


def test_a_controller_that_keeps_rescuing_problem_2_says_so() -> None:
    cfg = _config()
    with pytest.warns(Warning) as caught:
        ctrl, recs, _ = faulty_run(cfg, range(2, 10), steps=10, quiet=False)
    assert all(r.p2_rescued for r in recs[2:]) and not any(r.fallback for r in recs)
    texts = [str(w.message) for w in caught if "p2_rescue" in str(w.message)]
    assert len(texts) == 1 and f"failed {cfg.degraded_after} steps in a row" in texts[0]
    assert issubclass(next(w.category for w in caught if "p2_rescue" in str(w.message)), ControllerDegraded)


def test_below_the_terminal_sets_reach_problem_2_is_rescued_instead_of_falling_back() -> None:
    """N1 = N2 = 6 on paper-w1 (the reach is 7): the converged plan keeps a terminal slack,
    around which OSQP's Problem 2 fails; with the rescue the run has no fallback."""
    sc = W1.replace(duration=3.0)
    runs = {}
    for rescue in (True, False):
        cfg = sc.controller_config().replace(n1=6, n2=6, qp_time_limit=None, p2_rescue=rescue)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            runs[rescue] = simulate(TubeMPC(sc.path, config=cfg, backend="osqp"), sc)
    on, off = runs[True].metrics(), runs[False].metrics()
    assert on["p2_rescues"] >= 1 and on["fallbacks"] == 0
    assert off["p2_rescues"] == 0 and off["fallbacks"] >= 1
    row = next(line for line in metrics_table([runs[True]]).splitlines() if "Problem 2 rescued" in line)
    assert row.rstrip(" |").endswith(str(on["p2_rescues"]))


@pytest.mark.parametrize("bad", ["yes", 1, None])
def test_p2_rescue_must_be_a_bool(bad) -> None:
    with pytest.raises(ValueError, match="p2_rescue"):
        TubeMPCConfig(p2_rescue=bad)
