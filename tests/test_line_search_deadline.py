"""The SQP line search ended by the step budget: it never returns a step it has not
evaluated (``ShootingProblem._line_search``).

On paper-w2 the cold start's first full step violates the thrust rows by about 40 (0.7 at
its start): where a 2 ms budget's deadline fell before the first trial, that untried full
step used to become the cold start's iterate, and the closed-loop cost doubled."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sqp_tube import TubeMPC
from sqp_tube.scenarios import paper_w2


@pytest.fixture(scope="module")
def first_sqp_step():
    """The budgeted cold start's problem on paper-w2 at its first iterate ``w`` (the
    local-law roll-out), its first QP's step ``dw`` and multipliers, ``w``'s violation."""
    sc = paper_w2()
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=0.02)
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    ctrl._start_if_needed(0.0, sc.initial_state())
    ref = ctrl._horizon_reference(0.0)
    solver = ctrl._cold_solver_for(ref)
    solver.start(0.0, ref, ctrl.nominal_state)
    prob, w = solver.prob, solver.w.copy()
    info = prob.solve_from(w, None, iterations=1)
    assert info.usable
    return prob, w, info.z - w, info.y, info.y_cone, prob.constraint_violation(w)


def _search(prob, w, dw, y, y_cone, viol0, deadline_after: int | None):
    """The line search with the deadline passing after ``deadline_after`` trials (None: no
    deadline); returns its step and the number of trials it evaluated."""
    trials, violation = [0], prob.constraint_violation
    deadline = None if deadline_after is None else time.perf_counter_ns() + int(0.2e9)

    def counted(trial):
        trials[0] += 1
        if deadline_after is not None and trials[0] >= deadline_after:
            time.sleep(max((deadline - time.perf_counter_ns()) * 1e-9, 0.0) + 1e-3)  # (past it)
        return violation(trial)

    prob.constraint_violation = counted
    prob.timing.cut_short = False
    prob._merit_nu = 1.0
    prob._deadline_ns = time.perf_counter_ns() - 1 if deadline_after == 0 else deadline
    try:
        return prob._line_search(w, dw, y, y_cone, viol0), trials[0]
    finally:
        del prob.constraint_violation
        prob._deadline_ns = None


def test_without_a_deadline_the_full_step_is_rejected(first_sqp_step):
    prob, w, dw, y, y_cone, viol0 = first_sqp_step
    step, trials = _search(prob, w, dw, y, y_cone, viol0, None)
    assert step == 0.5 and trials == 2 and not prob.timing.cut_short
    assert prob.constraint_violation(w + dw) > 10 * viol0  # (the full step's thrust rows)
    assert prob.accepted_violation == pytest.approx(prob.constraint_violation(w + 0.5 * dw))


@pytest.mark.parametrize("after", [0, 1], ids=["before-the-first-trial", "after-the-full-step"])
def test_a_search_the_deadline_ends_keeps_the_iterate(first_sqp_step, after):
    """Ended before any trial, or after the full step (whose merit is above ``w``'s), the
    search returns 0 — ``w`` is kept, with its own violation — and says it was cut short."""
    prob, w, dw, y, y_cone, viol0 = first_sqp_step
    step, trials = _search(prob, w, dw, y, y_cone, viol0, after)
    assert step == 0.0 and trials == after and prob.timing.cut_short
    assert prob.accepted_violation == viol0


def test_a_cut_short_first_sqp_iteration_leaves_the_start(first_sqp_step):
    """The same through the SQP loop: a deadline that falls inside the first line search
    leaves the iterate where it started (the QP's step not taken), the solve usable and cut
    short."""
    prob, w, dw, y, y_cone, viol0 = first_sqp_step
    violation, calls = prob.constraint_violation, [0]

    deadline = time.perf_counter_ns() + int(0.2e9)

    def late(trial):  # (the deadline passes during the first trial's evaluation)
        calls[0] += 1
        time.sleep(max((deadline - time.perf_counter_ns()) * 1e-9, 0.0) + 1e-3)
        return violation(trial)

    prob.constraint_violation = late
    try:
        info = prob.solve_from(w.copy(), None, iterations=5, deadline_ns=deadline)
    finally:
        del prob.constraint_violation
    assert calls[0] >= 1 and info.usable and prob.timing.cut_short
    assert np.array_equal(prob.z, w)
