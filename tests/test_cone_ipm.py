"""The compiled stage-structured interior point on the cold start's QPs (exact cones).

Checked on the QPs of the paper's first instants against the problem's own matrices (the
KKT conditions of the QP, in the back-ends' sign convention) and against Clarabel (the
objective), and inside the cold start's SQP (the same iterations and plan as on Clarabel).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.conic import assert_cones_kkt, workspace_A_G

from sqp_tube import TubeMPC
from sqp_tube.cold_start import COLD_BACKEND, COLD_OPTIONS, ColdStartSolver
from sqp_tube.kernels import cone_qp as _kcq
from sqp_tube.nominal import NominalProblem
from sqp_tube.ocp.cone_ipm import CONE_QP_TOL, ConeInteriorPoint
from sqp_tube.scenarios import get

SCENARIOS = ("paper-w1", "paper-w2")


def _first_qp(name: str, interior_point: bool = True):
    """The cold start's solver and its problem linearised at the first instant's guess."""
    sc = get(name)
    ctrl = TubeMPC(sc.path, config=sc.controller_config(), backend="osqp")
    ctrl._start_if_needed(0.0, sc.initial_state())
    ref = ctrl._horizon_reference(0.0)
    solver = ColdStartSolver(ctrl.p1, ref)
    if not interior_point:
        solver.prob.use_interior_point(False)
    solver.start(0.0, ref, ctrl.nominal_state.copy())
    solver.prob._linearize(solver.w)
    return solver


@pytest.mark.parametrize("name", SCENARIOS)
def test_the_solution_meets_the_qps_kkt_conditions(name):
    """Stationarity ``P z + q + Aᵀy − Gᵀy_cone = 0`` with the problem's own A and G (so the
    multipliers are mapped to its rows with the back-ends' signs, the initial-state rows'
    included), the rows within their bounds, the cones' primal and dual parts in the cone
    and complementary (to the tolerance's μ)."""
    solver = _first_qp(name)
    prob = solver.prob
    ipm = prob.lq
    assert isinstance(ipm, ConeInteriorPoint)
    info = ipm.solve(prob.ws.q)
    assert info is not None and info.usable and info.ipm and not info.lq
    assert ipm.last_status == _kcq.CONE_QP_SOLVED and 5 <= ipm.last_iterations <= 40
    ws = prob.ws
    A, G = workspace_A_G(ws)
    z, y, yc = info.z, info.y, info.y_cone
    stationarity = prob.cost_gradient(z) + A.T @ y - G.T @ yc
    assert np.max(np.abs(stationarity)) < 1e-6
    Az = A @ z
    assert np.max(ws.l - Az) < 1e-9 and np.max(Az - ws.u) < 1e-9
    # multipliers on the side of their active bound only, complementary
    assert np.all(y[np.isinf(ws.u)] <= 1e-9)
    gap = np.where(y > 0, ws.u - Az, np.where(y < 0, Az - ws.l, 0.0))
    assert np.max(np.abs(y * np.nan_to_num(gap))) < 1e-4
    assert_cones_kkt(ws, G, z, yc, 1e-4)


@pytest.mark.parametrize("name", SCENARIOS)
def test_the_objective_is_clarabels(name):
    """The same QP on Clarabel (the cold start's back-end, its settings): objectives within
    1e-5 relative (the interior point stops at μ ≤ 1e-6)."""
    solver = _first_qp(name)
    prob = solver.prob
    ours = prob.lq.solve(prob.ws.q)
    prob.ws.push()
    prob.ws.warm_start(solver.w, None)
    theirs = prob.ws.solve()
    assert theirs.usable
    f_ours, f_theirs = prob.cost(ours.z), prob.cost(theirs.z)
    assert abs(f_ours - f_theirs) <= 1e-5 * abs(f_theirs)


@pytest.mark.parametrize("name", SCENARIOS)
def test_the_cold_start_takes_clarabels_iterations_to_its_plan(name):
    """The cold start's SQP with the interior point: as many SQP iterations as on Clarabel
    alone (5 / 13 on paper-w1 / paper-w2), a usable plan, its cost within 1e-5 relative and
    its first input within 1e-2 (the SQP stops where the plan is usable, not converged),
    and fewer interior-point iterations a QP after the first (warm started)."""
    on_ipm, on_clarabel = _first_qp(name), _first_qp(name, interior_point=False)
    assert on_clarabel.prob.lq is not on_ipm.prob.lq and not isinstance(on_clarabel.prob.lq, ConeInteriorPoint)
    counts = []
    run = type(on_ipm.prob.lq)._interior_point

    def counted(self, time_limit):
        ok = run(self, time_limit)
        counts.append(self.last_iterations)
        return ok

    ConeInteriorPoint._interior_point = counted
    try:
        assert on_ipm.run()
    finally:
        ConeInteriorPoint._interior_point = run
    assert on_clarabel.run()
    assert on_ipm.iterations == on_clarabel.iterations
    f_ipm, f_clarabel = on_ipm.prob.cost(on_ipm.w), on_clarabel.prob.cost(on_clarabel.w)
    assert abs(f_ipm - f_clarabel) <= 1e-5 * abs(f_clarabel)
    V_ipm, V_clarabel = on_ipm.prob.unpack(on_ipm.w)[1], on_clarabel.prob.unpack(on_clarabel.w)[1]
    assert np.max(np.abs(V_ipm - V_clarabel)) < 1e-2
    assert len(counts) == on_ipm.iterations and np.mean(counts[1:]) < counts[0]


def test_a_time_limit_caps_the_iterations_and_the_back_end_takes_over():
    """With less time than one measured iteration the interior point does not start (None:
    the back-end solves), and a solve of the problem under a deadline still ends usable on
    Clarabel; ``begin_solve`` makes the next QP start from the identity again."""
    solver = _first_qp("paper-w2")
    prob, ipm = solver.prob, solver.prob.lq
    assert ipm.solve(prob.ws.q, time_limit=0.0) is None
    assert ipm.last_status == _kcq.CONE_QP_ITERATIONS and ipm.last_iterations == 0
    cold = ipm.solve(prob.ws.q)
    warm_from = ipm.last_iterations
    assert cold is not None and ipm._warm
    ipm.begin_solve()
    assert not ipm._warm
    again = ipm.solve(prob.ws.q)
    assert ipm.last_iterations == warm_from and np.array_equal(again.z, cold.z)  # (a function of its data)
    info = prob.solve_from(solver.w, None, iterations=1, deadline_ns=None)
    assert info.usable
    cap = ipm.max_iter
    ipm.max_iter = 1  # (its iterations used up: the back-end solves the QP)
    try:
        prob.lq.begin_solve()
        info = prob.solve_from(solver.w, None, iterations=1)
    finally:
        ipm.max_iter = cap
    assert info.usable and not (info.lq or info.ipm) and ipm.last_status == _kcq.CONE_QP_ITERATIONS


def test_the_interior_point_needs_exact_cones():
    sc = get("paper-w1")
    cfg = sc.controller_config().replace(norm_mode="linearized", qp_options=dict(COLD_OPTIONS))
    prob = NominalProblem(TubeMPC(sc.path, config=sc.controller_config(), backend="osqp").params, cfg, COLD_BACKEND)
    with pytest.raises(ValueError, match="norm_mode='soc'"):
        ConeInteriorPoint(prob)
    assert prob.use_interior_point(False) is None and prob.lq is not None  # (its active-set solve stays)


def test_a_first_state_other_than_the_iterates_goes_to_the_back_end():
    """The kernel's first stage is the iterate's (``x_0 = 0``): a linearisation point whose
    ``Z_0`` is not the problem's initial state is left to the back-end."""
    solver = _first_qp("paper-w1")
    prob = solver.prob
    w = solver.w.copy()
    w[prob.Z[0]] += 0.01
    prob._linearize(w)
    assert prob.lq.first is not None
    prob.lq.first = None  # (the active-set solve aside: the interior point's check alone)
    assert prob.lq.solve(prob.ws.q) is None and prob.lq.last_status == _kcq.CONE_QP_FAILED
    assert CONE_QP_TOL > 0 and math.isfinite(prob.lq._iteration_s.value())


def test_a_real_time_iteration_on_the_interior_point_records_its_qp():
    """One real-time iteration from a linearised point (the fast path of ``solve_from``) with
    the interior point: its iterations and time are the QP's in the timing, and under a
    deadline already past it does not start (the back-end's path reports no time left)."""
    import time

    solver = _first_qp("paper-w2")
    prob = solver.prob
    info = prob.solve_from(solver.w, None, linearized=True, iterations=1)
    assert info.usable and info.ipm and prob.timing.usable
    assert prob.timing.iterations == prob.lq.last_iterations > 0 and prob.timing.qp_wall_s > 0.0
    prob._linearize(solver.w)
    info = prob.solve_from(solver.w, None, linearized=True, iterations=1, deadline_ns=time.perf_counter_ns())
    assert not info.usable and info.status == "time_limit" and prob.timing.cut_short


def test_the_iteration_cap_follows_the_cpu_time_of_the_last_solves():
    """The cap of a budgeted solve is the time left over the largest CPU time per iteration of
    the last RECENT_SOLVES solves: a solve whose wall time a preemption stretched does not
    count (its CPU time does), and a slow solve ages out after RECENT_SOLVES others."""
    import time

    from sqp_tube.ocp.cone_ipm import RECENT_SOLVES

    solver = _first_qp("paper-w1")
    prob, ipm = solver.prob, solver.prob.lq
    ipm.first = None
    q = prob.ws.q
    t0 = time.perf_counter_ns()
    assert ipm.solve(q) is not None
    wall_per_iteration = (time.perf_counter_ns() - t0) * 1e-9 / ipm.last_iterations
    assert 0.0 < ipm._iteration_s.value() <= 2.0 * wall_per_iteration + 1e-6
    ipm._iteration_s.add(1.0)  # (a slow solve: 1 s an iteration)
    ipm.begin_solve()
    assert ipm.solve(q, time_limit=0.5) is None and ipm.last_iterations == 0  # (declined)
    for _ in range(RECENT_SOLVES):
        ipm.begin_solve()
        assert ipm.solve(q) is not None
    ipm.begin_solve()
    assert ipm.solve(q, time_limit=0.5) is not None  # (aged out)


def test_a_cold_start_across_steps_warm_starts_its_first_qp_from_the_last_steps():
    """Under a budget the cold start's SQP runs one call per step; each call's first QP starts
    from the last call's last QP (``carry_warm``), set for that call only, and skips the
    active-set attempt, which failed on the last call's QPs (their cones active). Without a
    budget (one call) nothing carries over."""
    from sqp_tube.cold_start import ColdStartSolver

    solver = _first_qp("paper-w2")
    ipm = solver.prob.lq
    seen, attempts = [], []
    run = ConeInteriorPoint._interior_point
    first_attempt = ipm.first.attempt

    def traced(self, time_limit):
        seen.append((self.carry_warm, self._warm, len(attempts)))
        return run(self, time_limit)

    def counted(q, *args):
        attempts.append(len(seen))
        return first_attempt(q, *args)

    ConeInteriorPoint._interior_point = traced
    ipm.first.attempt = counted
    try:
        solver.per_step = 1
        solver._budgeted = True
        far = 10**18  # (a deadline that does not bind)
        ColdStartSolver.advance(solver, far)
        first_call = len(seen)
        ColdStartSolver.advance(solver, far)
    finally:
        ConeInteriorPoint._interior_point = run
        ipm.first.attempt = first_attempt
    assert seen[0] == (False, False, 1)  # (the first call's first QP: from the identity, after the attempt)
    assert seen[first_call][:2] == (True, True)  # (the next call's first QP: warm …)
    assert seen[first_call][2] == seen[first_call - 1][2]  # (… with no active-set attempt before it)
    assert not ipm.carry_warm
