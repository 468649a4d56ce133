"""Problem 1's QP solved as its LQ subproblem while no inequality is active
(``TubeMPCConfig.p1_interior_lq``, :class:`sqp_tube.ocp.interior.InteriorLQ`).

The solution it takes must be the QP's optimum: checked here by the QP's KKT conditions on
the data the back-end would have solved, against Clarabel on the same QP, and by the closed
loop against the runs whose every QP the back-end solves. The back-end must still get each
step's data when it does solve (the data are sent only then).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp

import solvers
from sqp_tube import TubeMPC
from sqp_tube.kernels import lq as _klq
from sqp_tube.ocp.interior import InteriorLQ
from sqp_tube.plant import Plant
from sqp_tube.scenarios import paper_w1, paper_w2

STEPS = 40


def _controller(scenario, backend="osqp", mode="linearized", hold="error_input", lq=True) -> TubeMPC:
    cfg = scenario.controller_config().replace(
        norm_mode=mode, prediction_hold=hold, qp_time_limit=None, p1_interior_lq=lq
    )
    return TubeMPC(scenario.path, config=cfg, backend=backend)


def _run(ctrl: TubeMPC, scenario, steps: int, on_step=None) -> np.ndarray:
    plant = Plant(ctrl.params, scenario.disturbance, scenario.plant_substeps)
    x = scenario.initial_state()
    taus = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(steps):
            t = k * scenario.dt
            if on_step is not None:
                on_step(k)
            tau = ctrl.step(t, x)
            taus.append(tau)
            x = plant.step(x, tau, t, scenario.dt)
    return np.array(taus)


class _Capture:
    """The QP data of every interior attempt of ``problem`` and what it returned."""

    def __init__(self, problem) -> None:
        self.problem, self.lq = problem, problem.interior
        self.calls: list[tuple[dict, object]] = []
        self.codes: list[int] = []
        inner = self.lq.solve

        def solve(q):
            ws = self.problem.ws
            data = {"P": ws.P_data.copy(), "q": q.copy(), "A": ws.A_data.copy(), "l": ws.l.copy(), "u": ws.u.copy()}
            info = inner(q)
            self.calls.append((data, info))
            self.codes.append(self.lq.last_code)
            return info

        self.lq.solve = solve


def _matrices(ws, data):
    P = sp.csc_matrix((data["P"], ws.P_pattern.indices, ws.P_pattern.indptr), shape=ws.P_pattern.shape)
    A = sp.csc_matrix((data["A"], ws.A_pattern.indices, ws.A_pattern.indptr), shape=ws.A_pattern.shape)
    return P, A


@pytest.mark.parametrize("scenario", [paper_w1, paper_w2], ids=["paper-w1", "paper-w2"])
def test_the_interior_solution_meets_the_qps_kkt_conditions_and_clarabels_solution(scenario):
    sc = scenario()
    ctrl = _controller(sc)
    cap = _Capture(ctrl.p1)
    _run(ctrl, sc, STEPS)
    solved = [(d, i) for d, i in cap.calls if i is not None]
    assert len(solved) >= STEPS // 2  # the nominal settles: most QPs have no active inequality
    ws = ctrl.p1.ws
    data, info = solved[-1]
    P_up, A = _matrices(ws, data)
    P = P_up + sp.triu(P_up, 1).T
    z, y = info.z, info.y
    assert info.status == "solved" and info.interior and info.iterations == 0
    # stationarity P z + q + Aᵀ y = 0, primal feasibility, complementarity, dual signs
    stat = P @ z + data["q"] + A.T @ y
    assert np.max(np.abs(stat)) < 1e-9 * max(1.0, np.max(np.abs(data["q"])))
    Az = A @ z
    assert np.all(Az >= data["l"] - 1e-9) and np.all(Az <= data["u"] + 1e-9)
    at_lower = np.abs(Az - data["l"]) <= 1e-9
    at_upper = np.abs(Az - data["u"]) <= 1e-9
    assert np.all((y >= 0) | at_lower) and np.all((y <= 0) | at_upper)
    assert np.any(y != 0)  # (the dynamics rows' multipliers)
    # the same QP solved by an interior point to tight tolerances
    ref = solvers.get("clarabel", eps_abs=1e-10, eps_rel=1e-10)
    ref.setup(P_up, data["q"], A, data["l"], data["u"])
    res = ref.solve()
    assert res.status is solvers.QPStatus.SOLVED
    assert np.max(np.abs(res.z - z)) < 1e-6
    obj = lambda w: 0.5 * w @ (P @ w) + data["q"] @ w  # noqa: E731
    assert obj(z) <= obj(res.z) + 1e-9


def test_the_approach_is_left_to_the_back_end_and_refused_for_an_active_row():
    sc = paper_w1()
    ctrl = _controller(sc)
    cap = _Capture(ctrl.p1)
    _run(ctrl, sc, STEPS)
    # the first warm step after the cold start: the plan brakes at the thrust limits
    assert cap.calls[0][1] is None and cap.codes[0] == _klq.LQ_ROWS_VIOLATED
    assert cap.codes.count(_klq.LQ_SOLVED) == sum(i is not None for _, i in cap.calls)
    records = ctrl.history.column("p1_interior")
    iters = ctrl.history.column("p1_iterations")
    assert not records[1] and iters[1] > 0  # solved by OSQP
    assert records.sum() >= STEPS // 2
    assert np.all(iters[records] == 0)
    assert np.all(ctrl.history.column("p1_qp_wall_s")[records] == 0.0)


def test_the_back_end_gets_the_data_of_the_step_it_solves():
    """After many steps without the back-end, a step it solves is solved on that step's data:
    its solution is the interior solution of the same data to OSQP's accuracy."""
    sc = paper_w1()
    ctrl = _controller(sc)
    p1 = ctrl.p1
    inner = p1._solve_interior
    seen = {}

    def solve_interior():
        info = inner()
        if len(seen) == 0 and ctrl.history is not None and len(ctrl.history) == STEPS - 1 and info is not None:
            seen["exact"] = info.z.copy()
            return None  # the back-end solves this one
        return info

    p1._solve_interior = solve_interior
    _run(ctrl, sc, STEPS)
    assert "exact" in seen
    assert not p1.timing.interior and p1.timing.iterations > 0
    assert ctrl.history.column("p1_interior")[: STEPS - 1].sum() >= STEPS // 2  # (no back-end for many steps)
    scale = max(1.0, float(np.max(np.abs(seen["exact"]))))
    assert np.max(np.abs(p1.z - seen["exact"])) < 1e-3 * scale


CLOSED_LOOPS = [
    ("paper-w1", "osqp", "linearized", "error_input"),
    ("paper-w2", "osqp", "linearized", "thrust"),
    ("paper-w1", "clarabel", "soc", "thrust"),
    ("paper-w2", "clarabel", "soc", "error_input"),
]


@pytest.mark.parametrize("name,backend,mode,hold", CLOSED_LOOPS, ids=["-".join(c) for c in CLOSED_LOOPS])
def test_the_closed_loop_is_the_back_ends_to_its_accuracy(name, backend, mode, hold):
    """200 steps with and without the interior solve agree to well within what the back-ends'
    tolerances leave: thrusts within 1e-4 of the actuator range, tube sizes within 1e-6.
    (Measured: at most 6e-6 / 1.1e-5 of the range, OSQP / Clarabel, in the approach, where
    the back-ends' plans are 1e-5 from the exact ones; OSQP's ``qp_eps`` at 1e-4 instead of
    1e-5 moves the thrust by 5.5e-4 of the range, ``docs/results/hot-path-limits.md``.)"""
    sc = {"paper-w1": paper_w1, "paper-w2": paper_w2}[name]()
    n = int(round(sc.duration / sc.dt))
    runs = {}
    for lq in (False, True):
        ctrl = _controller(sc, backend, mode, hold, lq)
        runs[lq] = (_run(ctrl, sc, n), ctrl.history.column("tube_size"), ctrl.history.column("p1_interior"))
    span = ctrl.params.tau_max - ctrl.params.tau_min
    assert not runs[False][2].any()
    assert runs[True][2].sum() >= n // 2
    assert np.max(np.abs(runs[True][0] - runs[False][0]) / span) < 1e-4
    assert np.max(np.abs(runs[True][1] - runs[False][1])) < 1e-6


def test_a_layout_that_is_not_staged_is_refused():
    sc = paper_w1()
    ctrl = _controller(sc)
    p1 = ctrl.p1
    with pytest.raises(ValueError, match="states, inputs and fixed variables"):
        InteriorLQ(p1.ws, p1.Z, p1.V, p1.dyn.rows, p1.init_rows, p1.slacks[:-1], p1.slack_rows[:-1])
    with pytest.raises(ValueError, match="row .* of fixed variable"):
        InteriorLQ(p1.ws, p1.Z, p1.V, p1.dyn.rows, p1.init_rows, p1.slacks, p1.slack_rows[::-1])
    with pytest.raises(ValueError, match="dynamics row"):  # rows of another stage
        InteriorLQ(p1.ws, p1.Z, p1.V, p1.dyn.rows[::-1], p1.init_rows, p1.slacks, p1.slack_rows)


def test_a_negative_slack_cost_is_not_taken():
    sc = paper_w1()
    ctrl = _controller(sc)
    _run(ctrl, sc, STEPS)
    p1 = ctrl.p1
    q = p1.ws.q.copy()
    assert p1.interior.solve(q) is not None  # (the data of the last step: interior)
    q[p1.slacks[0]] = -1.0
    assert p1.interior.solve(q) is None and p1.interior.last_code == _klq.LQ_SLACK_COST
