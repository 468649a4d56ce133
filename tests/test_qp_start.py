"""Where Problem 2's QP of an instant starts (``TubeMPCConfig.p2_qp_start``).

``"solver"``: from the back-end's own last iterate (OSQP keeps x, z and y through data
updates) while that iterate is the solution the controller took; otherwise, and with
``"shifted"``, warm-started from the shifted solution. The QP is the same either way, so
the two starts must agree on the closed loop up to the solver's tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers.closed_loop import run_steps
from helpers.qp import make

import solvers
from solvers.base import QPStatus
from solvers.faults import FaultInjectingBackend
from solvers.problems import mpc_qp
from sqp_tube import TubeMPC
from sqp_tube.scenarios import paper_w1, paper_w2
from sqp_tube.simulation import simulate


def test_osqp_continues_from_its_own_solution_and_the_epoch_follows_its_iterate():
    case = mpc_qp(0, horizon=5, n_soft=2)
    b = make("osqp")
    e0 = b.iterate_epoch
    b.setup(*case.data())
    assert b.continues_from_last
    assert b.iterate_epoch != e0
    first = b.solve()
    assert first.status is QPStatus.SOLVED
    e1 = b.iterate_epoch
    b.update(q=case.q, l=case.l, u=case.u)  # data updates keep the iterate
    assert b.iterate_epoch == e1
    again = b.solve()  # from its own solution: done at the first termination check
    assert again.status is QPStatus.SOLVED
    assert again.iterations < first.iterations
    assert again.iterations <= b.settings.options.get("check_termination", 5)
    np.testing.assert_allclose(again.z, first.z, atol=1e-4)
    for change in (lambda: b.warm_start(np.zeros(b.n), np.zeros(b.m)), b.reset, b.solve):
        before = b.iterate_epoch
        change()
        assert b.iterate_epoch != before


def test_only_back_ends_that_keep_their_iterate_continue_from_it():
    case = mpc_qp(0, horizon=3, n_soft=2)
    off = make("osqp", options={"warm_starting": False})
    clarabel = make("clarabel")
    faulty = FaultInjectingBackend(make("osqp"), 0.0)
    for b in (off, clarabel, faulty):
        b.setup(*case.data())
    assert not off.continues_from_last
    assert not clarabel.continues_from_last
    assert faulty.continues_from_last  # the wrapped solver's
    before = faulty.iterate_epoch
    faulty.solve()
    assert faulty.iterate_epoch == faulty.inner.iterate_epoch != before


class WarmStartSpy(FaultInjectingBackend):
    """Records, for every solve, whether a warm start came before it since the last solve."""

    def __init__(self, inner):
        super().__init__(inner, 0.0, modes=("infeasible",))
        self.warm_before: list[bool] = []
        self._warmed = False

    def warm_start(self, z=None, y=None):
        self._warmed = True
        super().warm_start(z, y)

    def solve(self):
        self.warm_before.append(self._warmed)
        self._warmed = False
        return super().solve()


def _cfg(sc, start: str):
    # no wall-clock limit: the runs must not depend on the machine's load
    # (every Problem 2 QP to the back-end: where its QP starts is the back-end's question)
    return sc.controller_config().replace(
        norm_mode="linearized", qp_time_limit=None, p2_qp_start=start, p2_lq_solve=False
    )


@pytest.mark.parametrize("rescue", [True, False], ids=["rescued", "fallback"])
def test_problem2_starts_from_the_solver_only_after_a_solve_the_controller_took(rescue):
    """A failed QP at one step, rescued by exact cones (another solver's plan) or fallen back
    (the shifted plan): the step after it is warm-started, every other one continues."""
    sc = paper_w1()
    p1, p2 = solvers.get("osqp"), WarmStartSpy(solvers.get("osqp"))
    ctrl = TubeMPC(sc.path, config=_cfg(sc, "solver").replace(p2_rescue=rescue), backend=(p1, p2))
    fault_at, steps = 12, 25
    warm: list[list[bool]] = []

    def before(k):
        if k > 0:
            warm.append(list(p2.warm_before))
        p2.warm_before.clear()
        p2.rate = 1.0 if k == fault_at else 0.0  # an infeasible report: the step falls back

    recs, _ = run_steps(ctrl, sc, steps, before_step=before, initialize=True, quiet=True)
    warm.append(list(p2.warm_before))
    failed = [k for k, r in enumerate(recs) if (r.p2_rescued if rescue else r.p2_fallback)]
    assert failed == [fault_at]
    assert all(len(w) == 1 for w in warm)  # one QP a step
    # every step's QP continues from the solver's solution of the step before ...
    assert [k for k, w in enumerate(warm) if w[0] and k > 0] == [fault_at + 1]
    # ... except after the fallback, whose plan is not the solver's: the shifted one then


@pytest.mark.parametrize("scenario", [paper_w1, paper_w2], ids=["paper-w1", "paper-w2"])
def test_the_solver_start_solves_the_same_closed_loop_in_fewer_admm_iterations(scenario):
    sc = scenario()
    runs = {}
    for start in ("solver", "shifted"):
        ctrl = TubeMPC(sc.path, config=_cfg(sc, start), backend="osqp")
        runs[start] = simulate(ctrl, sc)
    new, old = runs["solver"], runs["shifted"]
    for res in (new, old):
        assert res.metrics()["fallbacks"] == 0
    # the same QPs, solved to OSQP's tolerance (1e-5): the closed loops agree
    span = new.tau_max - new.tau_min
    assert np.max(np.abs(new.thrust - old.thrust) / span) < 5e-3
    assert new.metrics()["closed_loop_cost"] == pytest.approx(old.metrics()["closed_loop_cost"], rel=5e-4)
    np.testing.assert_allclose(new.tube_sizes, old.tube_sizes, atol=1e-3)
    # and Problem 2 needs fewer ADMM iterations from the solver's own iterate
    it_new, it_old = new.columns["p2_iterations"][1:], old.columns["p2_iterations"][1:]
    assert np.median(it_new) < np.median(it_old)


def test_a_back_end_that_does_not_continue_is_warm_started_as_before():
    """Clarabel (interior point) keeps no iterate: the two starts are one, to the last bit."""
    sc = paper_w1()
    thrust = []
    for start in ("solver", "shifted"):
        ctrl = TubeMPC(sc.path, config=_cfg(sc, start), backend="clarabel")
        recs, _ = run_steps(ctrl, sc, 30)
        thrust.append(np.array([r.tau for r in recs]))
    np.testing.assert_array_equal(thrust[0], thrust[1])


def test_p2_qp_start_is_validated():
    with pytest.raises(ValueError, match="p2_qp_start"):
        paper_w1().controller_config().replace(p2_qp_start="previous")
