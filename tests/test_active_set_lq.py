"""Problem 1's QP solved by a Riccati recursion with a small active set, without the back-end
(``TubeMPCConfig.p1_lq_solve``, :class:`sqp_tube.ocp.active_lq.ActiveSetLQ`).

The solution it takes must be the QP's optimum: checked here by the QP's KKT conditions on
the data the back-end would have solved, against Clarabel on the same QP, and by the closed
loop against the runs whose every QP the back-end solves. The back-end must still get each
step's data when it does solve (the data are sent only then).
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from helpers.closed_loop import run_steps
from helpers.riccati import tight_solution, workspace_matrices

from sqp_tube import TubeMPC
from sqp_tube.kernels import lq as _klq
from sqp_tube.ocp.active_lq import ActiveSetLQ
from sqp_tube.scenarios import paper_w1, paper_w2

STEPS = 40


def _controller(scenario, backend="osqp", mode="linearized", hold="error_input", lq=True) -> TubeMPC:
    cfg = scenario.controller_config().replace(
        norm_mode=mode, prediction_hold=hold, qp_time_limit=None, p1_lq_solve=lq
    )
    return TubeMPC(scenario.path, config=cfg, backend=backend)


def _run(ctrl: TubeMPC, scenario, steps: int, on_step=None) -> np.ndarray:
    """The thrusts of ``steps`` closed-loop steps (:func:`helpers.closed_loop.run_steps`)."""
    recs, _ = run_steps(ctrl, scenario, steps, before_step=on_step, quiet=True)
    return np.array([r.tau for r in recs])


class _Capture:
    """The QP data of every attempt of ``problem``'s LQ solver and what it returned."""

    def __init__(self, problem) -> None:
        self.problem, self.lq = problem, problem.lq
        self.calls: list[tuple[dict, object]] = []
        self.codes: list[int] = []
        self.active: list[int] = []
        inner = self.lq.attempt

        def attempt(q, *time_limit):
            ws = self.problem.ws
            data = {"P": ws.P_data.copy(), "q": q.copy(), "A": ws.A_data.copy(), "l": ws.l.copy(), "u": ws.u.copy()}
            ok = inner(q, *time_limit)
            self.calls.append((data, self.lq.solution() if ok else None))
            self.codes.append(self.lq.last_code)
            self.active.append(self.lq.last_active)
            return ok

        self.lq.attempt = attempt  # (every solve goes through it: ActiveSetLQ.solve too)


def _check_kkt(ws, data, info, tol=1e-9):
    """The QP's KKT conditions at ``info``'s solution and multipliers, on ``data``."""
    P_up, A = workspace_matrices(ws, data)
    P = P_up + sp.triu(P_up, 1).T
    z, y = info.z, info.y
    stat = P @ z + data["q"] + A.T @ y
    assert np.max(np.abs(stat)) < tol * max(1.0, np.max(np.abs(data["q"])), np.max(np.abs(y)))
    Az = A @ z
    assert np.all(Az >= data["l"] - tol) and np.all(Az <= data["u"] + tol)
    at_lower = np.abs(Az - data["l"]) <= tol
    at_upper = np.abs(Az - data["u"]) <= tol
    # y > 0 only at an upper bound, y < 0 only at a lower one (OSQP's convention)
    assert np.all((y <= 0) | at_upper) and np.all((y >= 0) | at_lower)
    return P_up, A


@pytest.mark.parametrize("scenario", [paper_w1, paper_w2], ids=["paper-w1", "paper-w2"])
def test_every_solution_taken_meets_the_qps_kkt_conditions_and_clarabels_solution(scenario):
    sc = scenario()
    ctrl = _controller(sc)
    cap = _Capture(ctrl.p1)
    _run(ctrl, sc, STEPS)
    solved = [(d, i, a) for (d, i), a in zip(cap.calls, cap.active, strict=True) if i is not None]
    assert len(solved) >= STEPS // 2  # the nominal settles: most QPs are solved here
    assert any(a > 0 for _, _, a in solved)  # (the approach: with active rows)
    ws = ctrl.p1.ws
    for data, info, _ in solved:
        assert info.status == "solved" and info.lq and info.iterations == 0
        _check_kkt(ws, data, info)
    # the first with active rows and the last, against an interior point at tight tolerances
    for data, info, _ in (next(c for c in solved if c[2] > 0), solved[-1]):
        res = tight_solution(ws, data)
        P_up, _ = workspace_matrices(ws, data)
        assert np.max(np.abs(res.z - info.z)) < 1e-6
        P = P_up + sp.triu(P_up, 1).T
        obj_lq, obj_ref = (0.5 * w @ (P @ w) + data["q"] @ w for w in (info.z, res.z))
        assert obj_lq <= obj_ref + 1e-9


def test_the_approach_is_solved_with_its_active_rows_and_only_the_interior_without_changes():
    sc = paper_w1()
    ctrl = _controller(sc)
    cap = _Capture(ctrl.p1)
    _run(ctrl, sc, STEPS)
    # the first warm step after the cold start brakes at the thrust limits: active rows
    assert cap.calls[0][1] is not None and cap.codes[0] == _klq.LQ_SOLVED and cap.active[0] > 0
    rows = ctrl.p1.thrust.rows.ravel()
    y = cap.calls[0][1].y
    assert np.count_nonzero(y[rows]) > 0  # (multipliers on thrust rows)
    records = ctrl.history.column("p1_lq")
    iters = ctrl.history.column("p1_iterations")
    rti = ctrl.history.column("p1_sqp_iterations") == 1  # (a re-iteration goes to the cold start's solver)
    assert records[1:][rti[1:]].all() and np.all(iters[records] == 0)
    assert np.all(ctrl.history.column("p1_qp_wall_s")[records] == 0.0)
    # with no change of the active set allowed, that QP is the back-end's
    ctrl2 = _controller(sc)
    ctrl2.p1.lq.max_changes = 0
    cap2 = _Capture(ctrl2.p1)
    _run(ctrl2, sc, STEPS)
    assert cap2.calls[0][1] is None and cap2.codes[0] == _klq.LQ_NOT_SETTLED
    assert not ctrl2.history.column("p1_lq")[1] and ctrl2.history.column("p1_iterations")[1] > 0
    assert ctrl2.history.column("p1_lq").sum() >= STEPS // 2
    assert all(a == 0 for (_, i), a in zip(cap2.calls, cap2.active, strict=True) if i is not None)


def test_the_back_end_gets_the_data_of_the_step_it_solves():
    """After many steps without the back-end, a step it solves is solved on that step's data:
    its solution is the LQ solver's on the same data to OSQP's accuracy."""
    sc = paper_w1()
    ctrl = _controller(sc)
    p1 = ctrl.p1
    inner = p1.lq.attempt
    seen = {}

    def attempt(q, *time_limit):
        ok = inner(q, *time_limit)
        if len(seen) == 0 and len(ctrl.history) == STEPS - 1 and ok:
            seen["exact"] = p1.lq.solution().z
            return False  # the back-end solves this one
        return ok

    p1.lq.attempt = attempt
    _run(ctrl, sc, STEPS)
    assert "exact" in seen
    assert not p1.timing.lq and p1.timing.iterations > 0
    assert ctrl.history.column("p1_lq")[: STEPS - 1].sum() >= STEPS // 2  # (no back-end for many steps)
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
    """200 steps with and without the LQ solver agree to well within what the back-ends'
    tolerances leave: thrusts within 1e-4 of the actuator range, tube sizes within 1e-6.
    (Measured: at most 6e-6 / 1.1e-5 of the range, OSQP / Clarabel, in the approach, where
    the back-ends' plans are 1e-5 from the exact ones; OSQP's ``qp_eps`` at 1e-4 instead of
    1e-5 moves the thrust by 5.5e-4 of the range, ``docs/results/hot-path-limits.md``.)"""
    sc = {"paper-w1": paper_w1, "paper-w2": paper_w2}[name]()
    n = int(round(sc.duration / sc.dt))
    runs = {}
    for lq in (False, True):
        ctrl = _controller(sc, backend, mode, hold, lq)
        ctrl.p1.use_interior_point(False)  # (with exact cones: the LQ solver alone, not the interior point)
        runs[lq] = (_run(ctrl, sc, n), ctrl.history.column("tube_size"), ctrl.history.column("p1_lq"))
    span = ctrl.params.tau_max - ctrl.params.tau_min
    assert not runs[False][2].any()
    assert runs[True][2].sum() >= n // 2
    assert np.max(np.abs(runs[True][0] - runs[False][0]) / span) < 1e-4
    assert np.max(np.abs(runs[True][1] - runs[False][1])) < 1e-6


@pytest.mark.parametrize("name", ["paper-w1", "paper-w2"])
def test_with_exact_cones_problem_1s_interior_point_keeps_the_closed_loop(name):
    """With exact cones (``p1_lq_solve``) the QPs the LQ solver does not solve (an active
    cone, in the approach) go to the compiled interior point before Clarabel: 200 steps
    with it and without it (Clarabel there) agree to within its tolerance's effect — thrusts
    within 1e-3 of the actuator range (measured: 2.2e-4 / 2.0e-4, in the approach), tube
    sizes within 1e-6 (1.5e-8 / 4.0e-9) — no fallback, and it solved QPs that Clarabel
    solves without it."""
    sc = {"paper-w1": paper_w1, "paper-w2": paper_w2}[name]()
    n = int(round(sc.duration / sc.dt))
    runs, solved = {}, []
    for ipm in (False, True):
        ctrl = _controller(sc, "clarabel", "soc")
        if not ipm:
            ctrl.p1.use_interior_point(False)
        else:
            point = ctrl.p1.interior_point
            attempt = point._interior_point

            def spy(time_limit, attempt=attempt):
                ok = attempt(time_limit)
                solved.append(ok)
                return ok

            point._interior_point = spy
        runs[ipm] = (_run(ctrl, sc, n), ctrl.history.column("tube_size"), ctrl.history.column("fallback"))
    span = ctrl.params.tau_max - ctrl.params.tau_min
    assert sum(solved) > 0
    assert not runs[True][2].any() and not runs[False][2].any()
    assert np.max(np.abs(runs[True][0] - runs[False][0]) / span) < 1e-3
    assert np.max(np.abs(runs[True][1] - runs[False][1])) < 1e-6


def test_a_layout_that_is_not_staged_is_refused():
    sc = paper_w1()
    ctrl = _controller(sc)
    p1 = ctrl.p1
    with pytest.raises(ValueError, match="states, inputs and fixed variables"):
        ActiveSetLQ(p1.ws, p1.Z, p1.V, p1.dyn.rows, p1.init_rows, p1.slacks[:-1], p1.slack_rows[:-1])
    with pytest.raises(ValueError, match="row .* of fixed variable"):
        ActiveSetLQ(p1.ws, p1.Z, p1.V, p1.dyn.rows, p1.init_rows, p1.slacks, p1.slack_rows[::-1])
    with pytest.raises(ValueError, match="dynamics row"):  # rows of another stage
        ActiveSetLQ(p1.ws, p1.Z, p1.V, p1.dyn.rows[::-1], p1.init_rows, p1.slacks, p1.slack_rows)


def test_a_negative_slack_cost_is_not_taken():
    sc = paper_w1()
    ctrl = _controller(sc)
    _run(ctrl, sc, STEPS)
    p1 = ctrl.p1
    q = p1.ws.q.copy()
    assert p1.lq.solve(q) is not None  # (the data of the last step)
    q[p1.slacks[0]] = -1.0
    assert p1.lq.solve(q) is None and p1.lq.last_code == _klq.LQ_SLACK


def test_the_cone_check_is_the_problems_own_norm_excess():
    """With exact cones a solution is taken only if it meets every cone: the compiled check
    on the QP's cone data (``G w + g``) against the problem's nonlinear norm excess
    (``‖Z_k‖_Q̄ − ς − s_k``, ``‖Z_N‖_Q̄ − σ − s_N``), on plans around the closed loop's: the
    same largest excess to rounding, hence the same verdict wherever it is not within
    rounding of zero."""
    sc = paper_w1()
    ctrl = _controller(sc, backend="clarabel", mode="soc")
    _run(ctrl, sc, 10)
    p1, lq = ctrl.p1, ctrl.p1.interior_point.first  # (the active-set solve, before the interior point)
    rng = np.random.default_rng(7)
    base = p1.z.copy()
    verdicts = set()
    for scale in (0.0, 0.1, 1.0, 3.0):
        for _ in range(25):
            lq._w[:] = base + scale * rng.standard_normal(base.size)
            nonlinear = np.concatenate([
                p1.state_set.violation(lq._w[p1.Z[1:]], lq._w[p1.s_state[1:]][:, None], p1._zero_center[1:],
                                       p1._beta_state),
                p1.terminal.violation(lq._w[p1.Z[p1.N:]], lq._w[p1.s_term][:, None], p1._zero_center[:1],
                                      p1._beta_term),
            ])  # fmt: skip
            indptr, indices, starts, work = lq._cones
            excess = _klq.soc_excess(indptr, indices, p1.ws.G_data, p1.ws.g, starts, lq._w, work)
            assert excess == pytest.approx(nonlinear.max(), abs=1e-12)
            assert lq._cones_met() == (nonlinear.max() <= 0.0)
            verdicts.add(lq._cones_met())
    assert verdicts == {True, False}
    lq._w[0] = np.nan
    assert not lq._cones_met()


def test_under_a_budget_the_back_ends_limit_is_the_time_left_after_the_attempt_and_the_push():
    """Where the active set does not end at the optimum, the back-end's time limit is what the
    budget leaves once the attempt and the data push (put off until then) are done."""
    sc = paper_w1()
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=0.02, initialize_lookahead=0)
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    p1 = ctrl.p1
    p1.lq.max_changes = 0  # (the approach's QPs, with active rows, go to the back-end)
    seen, calls = {}, []
    solve_from, set_limit = p1.solve_from, p1.ws.set_time_limit

    def spy_solve_from(w, y, **kw):
        seen["deadline"], seen["reserve"] = kw.get("deadline_ns"), kw.get("reserve_s", 0.0)
        return solve_from(w, y, **kw)

    def spy_limit(seconds):
        if seen.get("deadline") is not None:
            calls.append((seconds, (seen["deadline"] - time.perf_counter_ns()) * 1e-9 - seen["reserve"]))
        return set_limit(seconds)

    p1.solve_from, p1.ws.set_time_limit = spy_solve_from, spy_limit
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl.initialize(0.0, sc.initial_state())
    _run(ctrl, sc, 12)
    assert calls  # (the back-end solved Problem 1 on the approach's steps)
    # (20 µs: the calls between the limit's computation and this spy, 8 µs at most measured;
    # a limit computed before the attempt and the push exceeded the time left by 36-89 µs)
    assert all(limit <= left + 20e-6 for limit, left in calls)
    assert ctrl.history.column("p1_lq")[1:].sum() >= 1  # (and the steps after it were solved here)


def test_problem2s_layout_solves_to_its_kkt_conditions():
    """The solver on Problem 2's QPs (not used by the controller: measured only, see
    ``docs/results/hot-path-limits.md``): its augmented stages ``[X_k, S_k]``, ``[U_k, γ_k]``
    have dynamics rows with zero coefficients between the two parts, and its soft terminal
    equality rows join the active set with multipliers of either sign."""
    sc = paper_w1()
    ctrl = _controller(sc)
    p2 = ctrl.p2
    p2.lq = ActiveSetLQ(
        p2.ws, np.concatenate([p2.X, p2.S[:, None]], axis=1), np.concatenate([p2.U, p2.gamma[:, None]], axis=1),
        np.concatenate([p2.dyn.rows, p2.sdyn_rows[:, None]], axis=1), p2.init_rows, p2.slacks, p2.slack_rows,
    )  # fmt: skip
    cap = _Capture(p2)
    _run(ctrl, sc, STEPS)
    solved = [(d, i) for d, i in cap.calls if i is not None]
    assert len(solved) >= STEPS // 2  # (the others: dependent active rows, left to OSQP)
    terminal = p2.term_rows
    for data, info in solved:
        _check_kkt(p2.ws, data, info, tol=1e-8)
        assert np.all(data["l"][terminal] == data["u"][terminal])  # (equality rows)
    assert any(np.any(info.y[terminal] > 0) and np.any(info.y[terminal] < 0) for _, info in solved)


def test_the_back_ends_overshoot_estimate_is_not_decayed_by_the_solves_without_it():
    """Under a budget, a QP's limit keeps one iteration's time in hand (the back-end stops
    after the iteration in progress): the estimate is the back-end's, and the steps solved
    without it leave it as it was."""
    sc = paper_w1()
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=0.02, initialize_lookahead=0)
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl.initialize(0.0, sc.initial_state())
    ctrl.p1.lq.max_changes = 0  # (the approach's QPs to the back-end: an estimate to keep)
    ctrl._cold_solver.rti_s = 10 * cfg.step_budget  # (no hand-over to exact cones: the own back-end)
    seen = []

    def on_step(k):
        if k == 4:
            ctrl.p1.lq.max_changes = 40
        if k >= 4:
            seen.append(ctrl.p1._qp_overshoot_s)

    _run(ctrl, sc, 14, on_step=on_step)
    seen.append(ctrl.p1._qp_overshoot_s)
    assert not ctrl.history.column("p1_lq")[1:4].any() and ctrl.history.column("p1_lq")[4:].all()
    assert seen[0] > 0.0 and all(v == seen[0] for v in seen)


def _tile(views, buffers) -> dict[int, int]:
    """Elements of each buffer the views cover, checking that they do not overlap."""
    covered = {}
    for buf in buffers:
        base = buf.__array_interface__["data"][0]
        spans = []
        for v in views:
            if v.size and np.shares_memory(v, buf):
                start = (v.__array_interface__["data"][0] - base) // buf.itemsize
                spans.append((start, start + v.size))
        spans.sort()
        assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:], strict=False))  # no overlap
        covered[id(buf)] = sum(b - a for a, b in spans)
    return covered


@pytest.mark.parametrize("sizes", [(7, 6, 3, 120, 5, 24), (30, 6, 3, 400, 31, 24), (1, 2, 1, 9, 1, 1)])
def test_lq_work_buffers_are_exactly_the_views_the_kernels_see(sizes):
    """lq_work sizes its buffers by hand; lq_views carves them: they must agree, array by array."""
    fwork, iwork = _klq.lq_work(*sizes)
    views = _klq.lq_views(fwork, iwork)
    assert len(views) == 35
    covered = _tile(views, (fwork, iwork))
    assert covered[id(fwork)] == fwork.size
    assert covered[id(iwork)] == iwork.size - 6  # (iwork[:6]: the sizes)


@pytest.mark.parametrize("name", ["paper-w1", "paper-w2"])
def test_the_packed_index_maps_are_the_maps_array_by_array(name):
    """lq_maps packs the solve's 21 index maps into one buffer; lq_map_views must give each
    back, entry for entry and of its own shape, and the buffer holds nothing else."""
    sc = {"paper-w1": paper_w1, "paper-w2": paper_w2}[name]()
    ctrl = TubeMPC(sc.path, config=sc.controller_config().replace(norm_mode="linearized"), backend="osqp")
    for lq in (ctrl.p1.lq, ctrl.p2.lq):
        maps = lq._maps
        views = _klq.lq_map_views(lq._imap)
        assert len(views) == len(maps) == len(_klq.MAP_NDIMS)
        for m, v in zip(maps, views, strict=True):
            assert v.shape == m.shape and np.array_equal(v, m)
            assert np.shares_memory(v, lq._imap)
        assert lq._imap.size == 4 * len(maps) + sum(m.size for m in maps)


def test_index_maps_of_the_wrong_count_or_dimension_are_refused():
    maps = [np.zeros(3, dtype=np.int64) for _ in _klq.MAP_NDIMS]
    with pytest.raises(ValueError, match="21 index maps expected, got 20"):
        _klq.lq_maps(*maps[:-1])
    with pytest.raises(ValueError, match="map 8 has 1 dimensions, 2 expected"):
        _klq.lq_maps(*maps)


@pytest.mark.parametrize("sizes", [(7, 13), (6, 1), (13, 40)])
def test_min_norm_work_buffers_are_exactly_the_views_the_kernel_sees(sizes):
    fwork, iwork, bwork = _klq.min_norm_work(*sizes)
    views = _klq.min_norm_views(fwork, iwork, bwork)
    covered = _tile(views, (fwork, iwork, bwork))
    assert covered[id(fwork)] == fwork.size
    assert covered[id(iwork)] == iwork.size - 2 and covered[id(bwork)] == bwork.size


@pytest.mark.parametrize("n", [1, 4, 17])
def test_a_factor_grown_row_by_row_is_the_factor_at_once(n):
    """The active set's factor gains a row per joining row (``_cholesky_from``): grown one row
    at a time it must be, to the bit, the factor of the whole matrix, and L Lᵀ the matrix."""
    rng = np.random.default_rng(n)
    G = rng.standard_normal((n, n + 2))
    H = G @ G.T + 0.1 * np.eye(n)
    whole, grown = np.zeros((n, n)), np.zeros((n, n))
    assert _klq._cholesky(H, whole, n)
    for k in range(n):
        assert _klq._cholesky_from(H, grown, k, k + 1)
    assert np.array_equal(np.tril(grown), np.tril(whole))
    L = np.tril(whole)
    assert np.max(np.abs(L @ L.T - H)) < 1e-12 * np.max(np.abs(H))


def test_a_dependent_row_is_refused_where_it_joins():
    """A row that makes the matrix singular is refused when it joins, the rows before it kept."""
    rng = np.random.default_rng(3)
    C = rng.standard_normal((3, 5))
    C = np.vstack([C, C[0] + 2.0 * C[2]])  # row 3 depends on rows 0 and 2
    H = C @ C.T
    L = np.zeros((4, 4))
    assert _klq._cholesky_from(H, L, 0, 3)
    before = L[:3, :3].copy()
    assert not _klq._cholesky_from(H, L, 3, 4)
    assert not _klq._cholesky(H, np.zeros((4, 4)), 4)
    assert np.array_equal(L[:3, :3], before)
