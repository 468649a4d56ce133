"""Problem 1 iterates again after a plan that left its sets (``nominal_reiterate_tol``)."""

from __future__ import annotations

import pytest

from sqp_tube import scenarios
from sqp_tube.controller import TubeMPC
from sqp_tube.plant import Plant


def _first_steps(reiterate, n=4):
    sc = scenarios.get("paper-w2")
    # the rule on the controller's own back-end (with "converge" the cold start's solver
    # re-iterates: tests/test_cold_start_default.py)
    cfg = sc.controller_config().replace(nominal_reiterate_tol=reiterate, qp_time_limit=None, cold_start="schedule")
    ctrl = TubeMPC(sc.path, config=cfg, backend="clarabel")
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    out = []
    for k in range(n):
        tau = ctrl.step(k * sc.dt, x)
        p1 = ctrl.p1
        out.append(
            (
                ctrl.last.p1_sqp_iterations,
                p1.set_excess(p1.z),
                p1.constraint_violation(p1.z),
                p1.cost(p1.z),
            )
        )
        x = plant.step(x, tau, k * sc.dt, sc.dt)
    return ctrl, out


def test_sqp_iterations_follow_exactly_the_plans_outside_their_sets():
    tol = 1e-3
    ctrl, steps = _first_steps(tol, n=12)
    iters = [it for it, *_ in steps]
    excess = [ex for _, ex, _, _ in steps]
    # under ω2 the terminal set is out of reach at t = 0: the cold plan leaves it
    assert excess[0] > 10 * tol
    for k in range(1, len(steps)):  # the rule, step by step
        assert (iters[k] > 1) == (excess[k - 1] > tol), (k, iters[k], excess[k - 1])
    assert excess[1] <= tol  # the iterated plan is inside the sets
    assert sum(it == 1 for it in iters[1:]) >= len(iters) // 2  # RTI on most steps
    _, plain = _first_steps(None)
    it1_rti, _, viol1_rti, _ = plain[1]
    assert it1_rti == 1
    # one QP from the shifted cold plan lands far from the NLP's solution
    viol1 = steps[1][2]
    assert viol1 < 1e-6 < viol1_rti


@pytest.mark.parametrize("bad", [-1.0, float("nan")])
def test_bad_threshold_is_rejected_by_name(bad):
    sc = scenarios.get("paper-w2")
    with pytest.raises(ValueError, match="nominal_reiterate_tol"):
        sc.controller_config().replace(nominal_reiterate_tol=bad)
