"""A first plan that keeps a slack is taken up with a PlanOutsideSets warning, once."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

from sqp_tube import PlanOutsideSets, TubeMPC
from sqp_tube.scenarios import paper_w1, paper_w2


def _warnings(sc, steps, initialize=False, **changes):
    ctrl = TubeMPC(sc.path, config=sc.controller_config().replace(**changes), backend="osqp")
    x = sc.initial_state()
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        if initialize:
            ctrl.initialize(0.0, x)
        for k in range(steps):
            ctrl.step(k * sc.dt, x)
    return ctrl, [w for w in seen if issubclass(w.category, PlanOutsideSets)]


@pytest.mark.parametrize("initialize", [False, True])
def test_paper_w2_first_plan_keeps_its_terminal_slack(initialize):
    """Under ω2 the terminal set is out of reach in N1 = 7 stages from the first state
    (N1 = 8 reaches it): the plan keeps a slack, the controller says so once, with the
    excess it measured and the horizon."""
    ctrl, seen = _warnings(paper_w2(), 5, initialize=initialize)
    assert len(seen) == 1
    message = str(seen[0].message)
    excess = float(re.search(r"leaves its sets by ([0-9.e+-]+):", message).group(1))
    assert excess == pytest.approx(0.0838, abs=5e-4)  # (the converged NLP's terminal slack)
    assert excess > ctrl._cold_solver.set_tol and "N1 = 7" in message
    assert seen[0].filename == __file__  # (points at the caller's line)


def test_no_warning_where_the_sets_are_reached():
    """paper-w1's first plan is inside its sets; so is paper-w2's with N1 = 8."""
    _, seen = _warnings(paper_w1(), 5)
    assert seen == []
    ctrl, seen = _warnings(paper_w2(), 1, n1=8)
    assert seen == []
    assert ctrl.p1.set_excess(ctrl.p1.z) <= ctrl._cold_solver.set_tol
    assert np.isfinite(ctrl.last.tau).all()
