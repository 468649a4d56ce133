"""Problem 1's reach (:mod:`sqp_tube.tube.reach`): the tube design judges N1 as well as N2.

From the paper's initial error the nominal problem reaches its terminal set ``‖Z‖ ≤ σ``
within N1 δ only from N1 = 7 (ω̄1, α = 0.95) and N1 = 8 (ω̄2, α = 0.8). Below that its
QPs are solvable only with the terminal slack active; OSQP does not converge on them
(the fallbacks of ``N1 = N2 ≤ 6`` in ``docs/results/tube-horizons.md``), Clarabel solves
them with the slack equal to the plan's excess. The design refuses those horizons.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sqp_tube import TubeMPC, scenarios
from sqp_tube.params import AUVParams
from sqp_tube.tube import TubeConstantsWarning, design, nominal_reach, resolve_config
from sqp_tube.tube.horizons import Tightening, accepted_horizon
from sqp_tube.tube.reach import REACH_TOL
from sqp_tube.tube_cli import design_table

PARAMS = AUVParams()
W1, W2 = scenarios.get("paper-w1"), scenarios.get("paper-w2")
_REACH: dict[str, object] = {}


def reach_of(sc):
    if sc.name not in _REACH:
        _REACH[sc.name] = nominal_reach(PARAMS, sc.path, sc.controller_config(), sc.initial_error)
    return _REACH[sc.name]


@pytest.mark.parametrize(("sc", "shortest", "excess_before"), [(W1, 7, 0.1393), (W2, 8, 0.0838)])
def test_paper_initial_error_reaches_the_terminal_set_from_n1_7_and_8(sc, shortest, excess_before) -> None:
    r = reach_of(sc)
    assert r.horizon == shortest and len(r.excess) == shortest
    assert r.excess[-1] <= REACH_TOL
    assert r.excess[-2] == pytest.approx(excess_before, abs=2e-3)  # one step short
    assert all(np.diff(r.excess) < 0)  # each step closer: 0.8 (N1 = 1) down to the set
    assert r.excess[0] == pytest.approx(np.linalg.norm(sc.initial_error) - sc.controller_config().sigma, abs=0.01)
    assert r.reaches(shortest) and r.reaches(shortest + 5) and not r.reaches(shortest - 1)


def test_tube_mpc_refuses_an_n1_that_cannot_reach_naming_the_shortest() -> None:
    cfg = W1.controller_config().replace(n1=3, n2=3)
    TubeMPC(W1.path, config=cfg)  # without the initial error: not judged (unchanged)
    with pytest.raises(ValueError) as info:
        TubeMPC(W1.path, config=cfg, initial_error=W1.initial_error)
    msg = str(info.value)
    assert "cannot reach its terminal set" in msg
    assert "sigma = 0.33" in msg and "within n1 = 3" in msg and "alpha = 0.95" in msg
    assert f"leaves the set by {reach_of(W1).excess[2]:.4g}" in msg
    assert "the shortest horizon that reaches it is n1 = 7" in msg
    ctrl = TubeMPC(W1.path, config=cfg.replace(n1=7), initial_error=W1.initial_error)  # the named N1 works
    assert (ctrl.config.n1, ctrl.config.n2) == (7, 3)


def test_the_paper_n1_is_one_short_under_omega2() -> None:
    """The paper's N1 = 7 under ω̄2 (α = 0.8): the plan of the first step leaves the
    terminal set by 0.084 (Clarabel's first step carries that slack); N1 = 8 reaches."""
    with pytest.raises(ValueError, match=r"by 0\.08\d+; the shortest horizon that reaches it is n1 = 8"):
        resolve_config(W2.controller_config(), PARAMS, W2.path, initial_error=W2.initial_error)
    resolve_config(W2.controller_config().replace(n1=8), PARAMS, W2.path, initial_error=W2.initial_error)


def test_accepted_horizon_judges_n1_by_the_reach() -> None:
    computed = Tightening("c", {"L_x": "auto", "L_omega": "auto"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TubeConstantsWarning)
        cfg = computed.config(W1.controller_config())
        plain = accepted_horizon(cfg, PARAMS, W1.path)  # the tightening alone: N1 = N2 = 3
        equal = accepted_horizon(cfg, PARAMS, W1.path, reach=reach_of(W1))
        split = accepted_horizon(cfg, PARAMS, W1.path, min_n1=reach_of(W1).horizon, reach=reach_of(W1))
    assert (plain.horizon, plain.config.n1) == (3, 3)
    assert equal.horizon == 0 and equal.config is None
    assert "within n1 = 3" in equal.reason and "shortest horizon that reaches it is n1 = 7" in equal.reason
    assert (split.horizon, split.config.n1) == (3, 7) and "μ_4" in split.reason
    paper2 = accepted_horizon(W2.controller_config(), PARAMS, W2.path, reach=reach_of(W2))
    assert paper2.horizon == 0 and "within n1 = 7" in paper2.reason
    paper2 = accepted_horizon(W2.controller_config(), PARAMS, W2.path, min_n1=8, reach=reach_of(W2))
    assert (paper2.horizon, paper2.config.n1) == (7, 8)


def test_design_reports_the_working_horizons() -> None:
    d = design(PARAMS, W2.path, W2.controller_config(), t_range=(0.0, W2.duration), with_contraction=False,
               initial_error=W2.initial_error)
    assert d.reach.horizon == 8
    working = d.working_horizons()
    assert working["lipschitz (declared)"] == (7, 8)
    assert working["lipschitz (computed)"] == (2, 8)
    assert working["lipschitz (computed, thrust hold)"] == (0, 0)  # no N2 at all
    data = d.to_dict()
    assert data["nominal_reach"]["shortest_n1"] == 8
    assert data["working_horizons"]["lipschitz (declared)"] == {"n2": 7, "n1": 8}
    text = design_table(d, 7)
    assert "shortest N1 whose plan reaches ‖Z‖ ≤ σ = 0.33: 8" in text
    assert "| lipschitz (declared) |" in text and "| 7 / 8 |" in text
    assert design(PARAMS, W2.path, W2.controller_config(), with_contraction=False).reach is None


def test_osqp_fails_problem_1_where_the_terminal_set_is_out_of_reach() -> None:
    """The root cause of the OSQP fallbacks at N1 = N2 ≤ 6: the first QP of Problem 1 from the
    paper's initial error has a solution only with the terminal slack active. Clarabel solves
    it, the slack equal to the plan's excess the design reports; OSQP (ADMM) ends at its
    iteration cap or declares it infeasible. At N1 = N1_reach OSQP solves the same step."""
    x0 = W1.initial_state()
    slack = {}
    for backend in ("clarabel", "osqp"):
        # the controller's own back-end on the first problem: the schedule, without the rescue
        # (the cold start's solver, on Clarabel, would solve it whatever the back-end); no QP
        # time limit, so that OSQP's own termination decides and not the machine's speed (with
        # the default 50 ms a slow phase of a CI machine ends the same QP at 'time_limit')
        cfg = W1.controller_config().replace(n1=3, n2=3, p1_rescue=False, cold_start="schedule", qp_time_limit=None)
        ctrl = TubeMPC(W1.path, config=cfg, backend=backend)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the OSQP fallback warns (ControllerDegraded)
            ctrl.step(0.0, x0)
        rec = ctrl.last
        if backend == "clarabel":
            assert not rec.p1_fallback and rec.p1_status == "solved"
            slack[backend] = float(ctrl.p1.slack_values(ctrl.p1.z, ctrl.p1.s_term)[0])
        else:
            assert rec.p1_fallback and rec.p1_status in ("max_iter", "primal_infeasible")
    assert slack["clarabel"] == pytest.approx(reach_of(W1).excess[2], abs=1e-3)
    ctrl = TubeMPC(W1.path, config=W1.controller_config().replace(n1=7, n2=3, cold_start="schedule"), backend="osqp")
    ctrl.step(0.0, x0)
    assert not ctrl.last.p1_fallback and ctrl.last.p1_status == "solved"
