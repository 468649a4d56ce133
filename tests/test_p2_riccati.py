"""Problem 2's QP solved by the Riccati recursion with a small active set (``TubeMPCConfig.p2_lq_solve``).

Its solve is split: the preparation phase factorises and computes the responses of the
active set guessed from the last solution (shifted one stage), the feedback phase runs the
forward pass from the measured state and settles the active set. The last stage's
multipliers, not unique there (the terminal equality pins ``X_N``), are replaced by the
least-norm ones once the thrust is out. Checked here: the solutions taken meet the QP's KKT
conditions and are Clarabel's; the least-norm multipliers are those of an independent solve
of the least-norm problem; the prepared solve is the unprepared one; the closed loop is
OSQP's to within its tolerance's effect.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from helpers.closed_loop import run_steps
from helpers.riccati import tight_solution, workspace_matrices

from sqp_tube import TubeMPC, ancillary_start
from sqp_tube.kernels import lq as _klq
from sqp_tube.ocp.active_lq import AT_BOUND, MAX_ACTIVE
from sqp_tube.ocp.tube_ipm import TubeInteriorPoint
from sqp_tube.scenarios import paper_w1, paper_w2
from sqp_tube.simulation import simulate

STEPS = 40
SCENARIOS = [paper_w1, paper_w2]
IDS = ["paper-w1", "paper-w2"]


def _controller(scenario, lq: bool = True, mode: str = "linearized", backend: str = "osqp") -> TubeMPC:
    cfg = scenario.controller_config().replace(norm_mode=mode, qp_time_limit=None, p2_lq_solve=lq)
    return TubeMPC(scenario.path, config=cfg, backend=backend)


class _Capture:
    """Problem 2's QP data at every Riccati solve, its solution, and the multipliers after
    :meth:`ActiveSetLQ.refine_duals` (the ones the next linearisation reads)."""

    def __init__(self, p2) -> None:
        self.p2, self.lq = p2, p2.lq
        self.solves: list[dict] = []
        attempt, refine = self.lq.attempt, self.lq.refine_duals

        def spy_attempt(q, *time_limit):
            ws = p2.ws
            data = {"P": ws.P_data.copy(), "q": q.copy(), "A": ws.A_data.copy(), "l": ws.l.copy(), "u": ws.u.copy()}
            ok = attempt(q, *time_limit)
            info = self.lq.solution() if ok else None
            data["info"] = info
            data["y_own"] = None if info is None else info.y.copy()
            self.solves.append(data)
            return ok

        def spy_refine(y):
            out = refine(y)
            self.solves[-1]["y_refined"] = y.copy()
            self.solves[-1]["min_norm"] = out
            return out

        self.lq.attempt, self.lq.refine_duals = spy_attempt, spy_refine  # (ActiveSetLQ.solve calls attempt)


def _kkt_residuals(ws, data, z, y):
    """Stationarity, primal violation, wrong-signed multipliers (OSQP's convention)."""
    P_up, A = workspace_matrices(ws, data)
    P = P_up + sp.triu(P_up, 1).T
    stat = float(np.max(np.abs(P @ z + data["q"] + A.T @ y)))
    Az = A @ z
    primal = float(max(np.max(data["l"] - Az), np.max(Az - data["u"]), 0.0))
    at_l, at_u = np.abs(Az - data["l"]) <= 1e-9, np.abs(Az - data["u"]) <= 1e-9
    sign = float(max(np.max(np.where(at_u, 0.0, y), initial=0.0), np.max(np.where(at_l, 0.0, -y), initial=0.0)))
    return stat, primal, sign


def _run(ctrl, scenario, steps):
    recs, _ = run_steps(ctrl, scenario, steps, quiet=True)
    return recs


@pytest.mark.parametrize("scenario", SCENARIOS, ids=IDS)
def test_the_solutions_taken_meet_the_kkt_conditions_and_are_clarabels(scenario):
    sc = scenario()
    ctrl = _controller(sc)
    cap = _Capture(ctrl.p2)
    recs = _run(ctrl, sc, STEPS)
    ws = ctrl.p2.ws
    taken = [d for d in cap.solves if d["info"] is not None]
    # every step's QP, the first step's SQP iterations too (its Riccati solve alone converged)
    first = int(recs[0].p2_sqp_iterations)
    assert recs[0].p2_lq and first > 1
    assert len(taken) == STEPS - 1 + first
    assert sum(r.p2_lq for r in recs) == STEPS
    for data in taken:
        info = data["info"]
        assert info.status == "solved" and info.lq and info.iterations == 0
        for y in (data["y_own"], data.get("y_refined")):  # both the recursion's and the least-norm ones
            if y is None:  # (an earlier SQP iteration's QP of the first step: not refined)
                continue
            stat, primal, sign = _kkt_residuals(ws, data, info.z, y)
            assert stat < 1e-8 and primal < 1e-8 and sign < 1e-9, (stat, primal, sign)
    refined = [d for d in taken if "y_refined" in d]
    assert len(refined) == STEPS and all(d["min_norm"] >= 0 for d in refined)  # (each step's last QP; found)
    for data in (taken[0], taken[len(taken) // 2], taken[-1]):
        res = tight_solution(ws, data)
        P_up, _ = workspace_matrices(ws, data)
        assert np.max(np.abs(res.z - data["info"].z)) < 1e-5
        P = P_up + sp.triu(P_up, 1).T
        obj_lq, obj_ref = (0.5 * w @ (P @ w) + data["q"] @ w for w in (data["info"].z, res.z))
        assert obj_lq <= obj_ref + 1e-9


def _least_norm_reference(ctrl, data) -> tuple[np.ndarray, np.ndarray]:
    """The least-norm problem of the last stage's rows, solved by Clarabel: min ½‖y_L‖² with
    the rows' gradient on ``[X_N, S_N]`` kept and the signs of their bounds."""
    p2, lq = ctrl.p2, ctrl.p2.lq
    ws = p2.ws
    rows = lq._min_norm[0]
    _, A = workspace_matrices(ws, data)
    A = A.toarray()
    z, y = data["info"].z, data["y_own"]
    Az = A[rows] @ z
    l, u = data["l"][rows], data["u"][rows]
    eq = l == u
    at_u, at_l = np.abs(Az - u) <= AT_BOUND, np.abs(Az - l) <= AT_BOUND
    keep = eq | at_u | at_l
    idx = rows[keep]
    last = np.concatenate([p2.X[p2.N], [p2.S[p2.N]]])
    G = A[np.ix_(idx, last)].T
    h = G @ y[idx]
    up = np.flatnonzero(at_u[keep] & ~at_l[keep] & ~eq[keep])
    lo = np.flatnonzero(at_l[keep] & ~at_u[keep] & ~eq[keep])
    k = idx.size
    eye = np.eye(k)
    A_c = sp.csc_matrix(np.vstack([G, -eye[up], eye[lo]]))
    b_c = np.concatenate([h, np.zeros(up.size + lo.size)])
    import clarabel

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-12
    cones = [clarabel.ZeroConeT(G.shape[0]), clarabel.NonnegativeConeT(up.size + lo.size)]
    sol = clarabel.DefaultSolver(sp.identity(k, format="csc"), np.zeros(k), A_c, b_c, cones, settings).solve()
    assert str(sol.status) == "Solved"
    return idx, np.asarray(sol.x)


@pytest.mark.parametrize("scenario", SCENARIOS, ids=IDS)
def test_the_last_stages_multipliers_are_the_least_norm_ones(scenario):
    """Against an interior-point solve of the same least-norm problem; they spread over the
    last stage's rows at their bounds (the recursion's sit on a few), and only the last
    stage's rows and the slacks' rows change."""
    sc = scenario()
    ctrl = _controller(sc)
    cap = _Capture(ctrl.p2)
    _run(ctrl, sc, STEPS)
    taken = [d for d in cap.solves if d["info"] is not None and "y_refined" in d]
    assert len(taken) >= STEPS // 2
    spread = 0
    rows_last = set(ctrl.p2.lq._min_norm[0].tolist()) | set(ctrl.p2.slack_rows.tolist())
    for data in taken[:: max(1, len(taken) // 8)]:
        idx, ref = _least_norm_reference(ctrl, data)
        y = data["y_refined"]
        assert np.max(np.abs(y[idx] - ref)) < 1e-6
        assert np.sum(y[idx] ** 2) <= np.sum(data["y_own"][idx] ** 2) + 1e-12
        changed = np.flatnonzero(np.abs(y - data["y_own"]) > 1e-12)
        assert set(changed.tolist()) <= rows_last
        spread += np.count_nonzero(np.abs(y[idx]) > 1e-9) > np.count_nonzero(np.abs(data["y_own"][idx]) > 1e-9)
    assert spread > 0


def test_the_least_norm_kernel_on_a_small_problem():
    """Three rows at their upper bounds on one variable, multipliers 3, 0, 0: the least-norm
    split is 1, 1, 1; a fourth row on it at its lower bound keeps its sign (y ≤ 0: zero here,
    where the split wants it positive). With that row's coefficient −1 instead, it takes a
    share: 0.75 each (norm² 2.25 against 3)."""
    A_data = np.array([1.0, 1.0, 1.0, 1.0])  # row i's coefficient on the variable: A_data[i]
    l = np.array([-np.inf, -np.inf, -np.inf, 0.0])
    u = np.array([2.0, 2.0, 2.0, np.inf])
    Aw = np.array([2.0, 2.0, 2.0, 0.0])
    y = np.array([3.0, 0.0, 0.0, 0.0])
    rows = np.arange(4, dtype=np.int64)
    g_pos = np.arange(4, dtype=np.int64).reshape(4, 1)
    none = np.zeros(0, dtype=np.int64)
    work = _klq.min_norm_work(1, 4)
    its = _klq.last_stage_min_norm(
        A_data, np.zeros(1), l, u, Aw, y, rows, g_pos, np.zeros(2, dtype=np.int64), none, none, none, none, 1e-9,
        50, *work,
    )  # fmt: skip
    assert its > 0
    np.testing.assert_allclose(y, [1.0, 1.0, 1.0, 0.0], atol=1e-12)
    A_data[3] = -1.0
    y[:] = [3.0, 0.0, 0.0, 0.0]
    _klq.last_stage_min_norm(
        A_data, np.zeros(1), l, u, Aw, y, rows, g_pos, np.zeros(2, dtype=np.int64), none, none, none, none, 1e-9,
        50, *work,
    )  # fmt: skip
    np.testing.assert_allclose(y, [0.75, 0.75, 0.75, -0.75], atol=1e-12)


@pytest.mark.parametrize("scenario", SCENARIOS, ids=IDS)
def test_the_prepared_solve_is_the_unprepared_one(scenario):
    """The split solve (preparation with the guessed active set, then the feedback phase's
    part) on a QP of the run ends at the solution of the solve from no active row, with fewer
    changes of the active set."""
    sc = scenario()
    ctrl = _controller(sc)
    _run(ctrl, sc, STEPS)
    p2, lq = ctrl.p2, ctrl.p2.lq
    assert p2.timing.lq  # (the last step's QP was the Riccati solve's, prepared)
    prepared_changes = lq.last_changes
    z_prepared = p2.z.copy()
    lq.reset()  # no guess, nothing prepared: the whole solve from no active row
    info = lq.solve(p2._lq_q())
    assert info is not None and lq.last_changes >= prepared_changes
    np.testing.assert_allclose(info.z, z_prepared, rtol=0, atol=1e-10)


@pytest.mark.parametrize("scenario", SCENARIOS, ids=IDS)
def test_after_the_exact_cone_problem_2_the_guess_is_its_equality_rows(scenario, monkeypatch):
    """Where the first instant's Problem 2 is solved on exact cones (the Riccati solve alone
    did not converge: here its attempt is capped at one SQP iteration, which never counts as
    converged), the next one has no last active set to shift: its preparation guesses the
    equality rows (the terminal set's, which every solution has active), and the solve ends
    at the solution of the solve from no active row, with fewer changes of the active set."""
    monkeypatch.setattr(ancillary_start, "P2_LQ_FIRST_ITERATIONS", 1)
    sc = scenario()
    ctrl = _controller(sc)
    recs = _run(ctrl, sc, 2)
    p2, lq = ctrl.p2, ctrl.p2.lq
    assert not recs[0].p2_lq and recs[1].p2_lq  # (exact cones, then the prepared Riccati solve)
    guess, side = np.zeros(MAX_ACTIVE, dtype=np.int64), np.zeros(MAX_ACTIVE)
    n = _klq.equality_rows(p2.ws.l, p2.ws.u, lq._guessable, guess, side)
    assert sorted(guess[:n].tolist()) == sorted(np.ravel(p2.term_rows).tolist())
    views = _klq.lq_views(*lq._work)
    active = set(views[28][: lq.last_active].tolist())
    assert set(guess[:n].tolist()) <= active  # (they are in the solution's active set)
    guessed_changes, z_guessed = lq.last_changes, p2.z.copy()
    lq.reset()
    lq._solved_last = True  # (as if the last solve had been this solver's, with no active row)
    assert lq.prepare(p2._lq_q(), shift=False)  # the same QP, prepared from no active row
    info = lq.solve(p2._lq_q())
    assert info is not None
    assert lq.last_changes >= guessed_changes + n  # (each equality row a change of its own there)
    np.testing.assert_allclose(info.z, z_guessed, rtol=0, atol=1e-10)


@pytest.mark.parametrize("scenario", SCENARIOS, ids=IDS)
def test_the_prepared_rows_responses_are_each_rows_own(scenario):
    """The preparation computes the guessed rows' responses all at once (``_responses``, a
    column per row); each must be, to the bit, the row's response computed alone
    (``_row_response``, the one a joining row gets). (That the responses are right is what
    the KKT tests of the solutions check.)"""
    sc = scenario()
    ctrl = _controller(sc)
    _run(ctrl, sc, STEPS)
    p2, lq = ctrl.p2, ctrl.p2.lq
    views = _klq.lq_views(*lq._work)
    n = int(lq._n_last)
    assert n >= 5  # (Problem 2's tube growth rows at their bounds, the last stage's rows)
    guess, side = views[28][:n].copy(), views[29][:n].copy()
    ws = lq.ws
    code = _klq.lq_prepare(ws.P_data, p2._lq_q(), ws.A_data, ws.l, ws.u, lq._imap, guess, side, n, *lq._work)
    assert code == _klq.LQ_SOLVED
    batch = views[23][:n].copy()
    alone = np.zeros(batch.shape[1])
    for j, row in enumerate(guess):
        _klq._row_response(ws.A_data, *lq._maps[2:10], row, alone, views)
        assert np.array_equal(alone, batch[j])
        assert np.any(alone != 0.0)


@pytest.mark.parametrize("scenario", SCENARIOS, ids=IDS)
def test_the_closed_loop_is_osqps_to_its_tolerance(scenario, monkeypatch):
    """200 steps with and without Problem 2's Riccati solve: the same tracking (cost within
    0.3 %, RMS after 2 s within 1 %), thrusts within 1e-2 of the actuator range (measured:
    4.6e-3 / 6.4e-3), no fallback; the Riccati solve takes every QP but the cold start's, and
    the feedback phase is shorter on most steps. Both runs solve the first Problem 2 on exact
    cones (the Riccati solve's own first attempt capped out), so that only the QP solver of
    the steps differs (the first Problem 2 by the Riccati solve: the test below)."""
    monkeypatch.setattr(ancillary_start, "P2_LQ_FIRST_ITERATIONS", 1)
    sc = scenario()
    out = {}
    for lq in (False, True):
        ctrl = _controller(sc, lq)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # (the first plan keeps a slack)
            out[lq] = simulate(ctrl, sc)
    span = ctrl.params.tau_max - ctrl.params.tau_min
    m0, m1 = out[False].metrics(), out[True].metrics()
    assert abs(m1["closed_loop_cost"] / m0["closed_loop_cost"] - 1.0) < 3e-3
    assert abs(m1["rms_x_e_after_2s"] / m0["rms_x_e_after_2s"] - 1.0) < 1e-2
    assert np.max(np.abs(out[True].thrust - out[False].thrust) / span) < 1e-2
    assert m0["fallbacks"] == m1["fallbacks"] == 0
    n = len(out[True].thrust)
    assert m0["p2_lq"] == 0 and m1["p2_lq"] == n - 1
    fb = {k: np.asarray(v.columns["feedback_s"])[1:] for k, v in out.items()}
    assert np.mean(fb[True] < fb[False]) > 0.5


@pytest.mark.parametrize("scenario", SCENARIOS, ids=IDS)
def test_a_row_that_makes_the_active_rows_dependent_is_exchanged(scenario):
    """On the QPs right after the cold start the tube grows at its bound on every stage and
    a joining row makes the active rows dependent. The solve without the exchange
    (``active_set_lq``, Problem 1's) gives up there (``LQ_DEPENDENT``, and the back-end would
    solve); the feedback phase's solve exchanges the joining row for the active row whose
    multiplier reaches zero first along the dual step, and its solution meets the QP's KKT
    conditions and is Clarabel's."""
    sc = scenario()
    ctrl = _controller(sc)
    cap = _Capture(ctrl.p2)
    _run(ctrl, sc, 4)
    lq, ws = ctrl.p2.lq, ctrl.p2.ws
    exchanged = 0
    for data in cap.solves:
        info = data["info"]
        assert info is not None
        w, y, Aw = np.empty(ws.q.size), np.empty(ws.l.size), np.empty(ws.l.size)
        code, _, _ = _klq.active_set_lq(
            data["P"], data["q"], data["A"], data["l"], data["u"], lq._imap, lq._candidate, 1e-9, lq.max_changes,
            w, y, Aw, *lq._work,
        )  # fmt: skip
        if code != _klq.LQ_DEPENDENT:
            continue
        exchanged += 1
        stat, primal, sign = _kkt_residuals(ws, data, info.z, data["y_own"])
        assert stat < 1e-8 and primal < 1e-8 and sign < 1e-9, (stat, primal, sign)
        res = tight_solution(ws, data)
        assert np.max(np.abs(res.z - info.z)) < 1e-5
    assert exchanged >= 1


def test_problem_2_without_the_riccati_solve():
    """``p2_lq_solve=False``: every QP is the back-end's. With exact cones (the tube's cone
    at the last stage is active) Problem 2 has no Riccati solver: its QPs go to the compiled
    interior point first (:class:`~sqp_tube.ocp.tube_ipm.TubeInteriorPoint`), none with
    ``p2_lq_solve=False``."""
    sc = paper_w1()
    assert _controller(sc, lq=False).p2.lq is None
    soc = _controller(sc, mode="soc", backend="clarabel").p2
    assert isinstance(soc.lq, TubeInteriorPoint) and soc.lq is soc.interior_point and not soc.lq.prepares
    assert _controller(sc, mode="soc", backend="clarabel", lq=False).p2.lq is None
    ctrl = _controller(sc)
    assert ctrl.p2.lq is not None and ctrl.p2.lq.prepares
    with pytest.raises(ValueError, match="p2_lq_solve"):
        sc.controller_config().replace(p2_lq_solve="yes")


@pytest.mark.parametrize("scenario", SCENARIOS, ids=IDS)
def test_the_first_problem_2_by_the_riccati_solve_is_the_exact_cones_one(scenario, monkeypatch):
    """Without a budget the first step's Problem 2 is converged by the Riccati solve alone
    (linearised norms, every QP without the back-end) before the exact cones are tried: its
    thrust is the exact-cone solve's to within 1e-4 of the actuator range (measured: 2.7e-5
    / 8.3e-6 on paper-w1 / paper-w2), in fewer SQP iterations than the attempt's cap."""
    sc = scenario()
    rec = _run(_controller(sc), sc, 1)[0]
    assert rec.p2_lq and 1 < rec.p2_sqp_iterations < ancillary_start.P2_LQ_FIRST_ITERATIONS
    assert rec.p2_qp_wall_s == 0.0 and rec.p2_lq_s > 0.0 and not rec.fallback
    monkeypatch.setattr(ancillary_start, "P2_LQ_FIRST_ITERATIONS", 1)  # (the attempt capped out: exact cones)
    ctrl = _controller(sc)
    exact = _run(ctrl, sc, 1)[0]
    assert not exact.p2_lq and exact.p2_qp_wall_s > 0.0
    span = ctrl.params.tau_max - ctrl.params.tau_min
    assert np.max(np.abs(rec.tau - exact.tau) / span) < 1e-4


def test_a_declined_first_attempt_leaves_problem_2_as_it_was():
    """paper-w1 under the thrust hold: the first QP of the Riccati attempt has dependent
    active rows, so the attempt declines; Problem 2 is then as before it — its iterate, the
    QP data linearised at the prepared point (to rounding), no last active set, nothing
    sent to OSQP (``lq_only``) — and the exact cones solve the step."""
    sc = paper_w1()
    cfg = sc.controller_config().replace(norm_mode="linearized", qp_time_limit=None, prediction_hold="thrust")
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    p2, seen = ctrl.p2, {}
    attempt = ctrl._p2_cold_by_lq

    def spy(w2, y2, *args):
        ws = p2.ws
        before = {k: getattr(ws, k).copy() for k in ("P_data", "q", "A_data", "l", "u")}
        z, y, sent = p2.z, p2.y, p2.ws.backend.update_wall_s
        out = attempt(w2, y2, *args)
        seen.update(out=out, same_iterate=p2.z is z and p2.y is y, code=p2.lq.last_code)
        seen["sent"] = p2.ws.backend.update_wall_s != sent
        seen["diff"] = max(float(np.max(np.abs(getattr(ws, k) - v))) for k, v in before.items())
        seen["guess"] = p2.lq._solved_last
        return out

    ctrl._p2_cold_by_lq = spy
    rec = _run(ctrl, sc, 1)[0]
    assert seen["out"][0] is False and seen["out"][1] > 0.0
    assert seen["code"] != _klq.LQ_SOLVED
    assert seen["same_iterate"] and not seen["guess"] and not seen["sent"]
    assert seen["diff"] < 1e-9, seen["diff"]  # (measured: 0, the same arithmetic)
    assert not rec.p2_lq and rec.p2_status == "solved" and not rec.fallback


@pytest.mark.parametrize("scenario", SCENARIOS, ids=IDS)
def test_a_controller_with_exact_cones_takes_its_first_problem_2_from_the_riccati_solve(scenario, monkeypatch):
    """On Clarabel with exact cones the first step's Problem 2 is converged by the Riccati
    solve of a Problem 2 with the linearised norms (:class:`AncillaryRiccatiStart`): no QP of
    that step goes to Clarabel or to the helper's own back-end, and the thrust is the
    exact-cone solve's to within 1e-4 of the actuator range (measured: 1.7e-5 / 1.2e-6)."""
    sc = scenario()
    ctrl = _controller(sc, mode="soc", backend="clarabel")
    aux = ctrl._p2_riccati
    assert isinstance(aux, ancillary_start.AncillaryRiccatiStart) and aux.rti_s > 0.0
    # (its solution is taken up as is: the two problems' variables are laid out alike)
    assert aux.prob.n == ctrl.p2.n
    for name in ("X", "U", "S", "gamma", "slacks"):
        assert np.array_equal(getattr(aux.prob, name), getattr(ctrl.p2, name)), name
    sent = aux.prob.ws.backend.update_wall_s
    rec = _run(ctrl, sc, 1)[0]
    assert rec.p2_lq and rec.p2_qp_wall_s == 0.0 and rec.p2_iterations == 0 and not rec.fallback
    assert 1 < rec.p2_sqp_iterations < ancillary_start.P2_LQ_FIRST_ITERATIONS
    assert aux.prob.ws.backend.update_wall_s == sent
    monkeypatch.setattr(ancillary_start, "P2_LQ_FIRST_ITERATIONS", 1)  # (declined: Clarabel's own solve)
    exact_ctrl = _controller(sc, mode="soc", backend="clarabel")
    exact = _run(exact_ctrl, sc, 1)[0]
    assert not exact.p2_lq and exact.p2_qp_wall_s > 0.0 and exact.p2_iterations > 0
    span = ctrl.params.tau_max - ctrl.params.tau_min
    assert np.max(np.abs(rec.tau - exact.tau) / span) < 1e-4


def test_the_riccati_start_is_for_exact_cones_only():
    sc = paper_w1()
    ctrl = _controller(sc)  # (linearised norms: its own Problem 2 has the Riccati solve)
    assert ctrl._p2_riccati is None
    with pytest.raises(ValueError, match="norm_mode='soc'"):
        ancillary_start.AncillaryRiccatiStart(ctrl.p2, ctrl._ref, ctrl.p2.z_bar, ctrl.p2.v_bar)


def test_without_p2_lq_solve_the_exact_cone_controller_has_no_riccati_start():
    """``p2_lq_solve=False``: every Problem 2 QP is the back-end's, the first instant's too."""
    sc = paper_w1()
    ctrl = TubeMPC(sc.path, config=sc.controller_config().replace(norm_mode="soc", p2_lq_solve=False),
                   backend="clarabel")  # fmt: skip
    assert ctrl._p2_riccati is None
    rec = _run(ctrl, sc, 1)[0]
    assert not rec.p2_lq and rec.p2_iterations > 0 and rec.p2_qp_wall_s > 0.0


def _cut_after(prob, k: int) -> None:
    """``prob``'s solves under a deadline end after ``k`` SQP iterations, as a deadline that
    leaves no time for the next would end them (whatever the machine's speed)."""
    limit, started = prob._qp_time_limit, [0]

    def limited(deadline_ns, reserve_s, post_qp_s, *need):
        if need:  # (the test at the top of each SQP iteration)
            started[0] += 1
            if started[0] > k:
                return None
        return limit(deadline_ns, reserve_s, post_qp_s, *need)

    prob._qp_time_limit = limited


@pytest.mark.parametrize("scenario", SCENARIOS, ids=IDS)
def test_a_first_problem_2_cut_short_after_enough_iterations_is_taken(scenario):
    """Under a deadline, the Riccati solve of the first Problem 2 cut short after
    ``min_iterations`` SQP iterations counts, with its last iterate and ``cut_short`` set: its
    first thrust is within 2e-3 of the actuator range of the converged solve's after
    P2_FIRST_MIN_ITERATIONS (measured: 1.4e-5 / 9.6e-4 on paper-w1 / paper-w2). Cut short
    before, or without ``min_iterations``, it does not count."""
    from sqp_tube import model
    from sqp_tube.cold_start import P2_FIRST_MIN_ITERATIONS

    sc = scenario()
    ctrl = _controller(sc)
    rec = _run(ctrl, sc, 1)[0]  # (the converged first Problem 2: its thrust)
    p1, p2 = ctrl.p1, ctrl.p2
    z_bar, v_bar = p1.unpack(p1.z)
    ref, span = ctrl._ref, ctrl.params.tau_max - ctrl.params.tau_min
    r0 = sc.path.reference(0.0)

    def attempt(k: int, min_iterations):
        p2.reset_warm_start()
        w, y = p2.prepare(ref, z_bar, v_bar, ctrl.config.initial_tube(), True)
        p2.insert_measurement(w, rec.error_state)
        _cut_after(p2, k)
        try:
            deadline = time.perf_counter_ns() + int(10e9)
            return ancillary_start.converge_by_lq(p2, w, y, deadline, 0.0, min_iterations)
        finally:
            del p2._qp_time_limit  # (the class's method again)

    k = P2_FIRST_MIN_ITERATIONS
    assert attempt(k, k) and p2.timing.cut_short and p2.timing.sqp_iterations == k and p2.timing.usable
    tau = np.clip(model.thrust(rec.error_state, p2.first_input(), r0, ctrl.params), ctrl.params.tau_min,
                  ctrl.params.tau_max)  # fmt: skip
    assert np.max(np.abs(tau - rec.tau) / span) < 2e-3
    assert not attempt(k, None) and p2.timing.cut_short
    assert not attempt(k - 1, k) and p2.timing.sqp_iterations == k - 1


@pytest.mark.parametrize("scenario", SCENARIOS, ids=IDS)
def test_the_budgeted_look_ahead_leaves_the_first_problem_2_its_time(scenario):
    """In the budgeted cold start's take-up step of an exact-cone controller, the look-ahead
    keeps the tail's reserve and SAFETY times Problem 2's preparation and
    P2_COLD_ITERATIONS of the Riccati start's iterations; without a first Problem 2 to come
    (or without a Riccati start) it keeps only what it is given. With a budget that does not
    bind, the first step is the unbudgeted one: its Problem 2 converged by the Riccati start,
    the same first thrust."""
    from sqp_tube.budget import SAFETY
    from sqp_tube.cold_start import P2_COLD_ITERATIONS

    sc = scenario()
    cfg = sc.controller_config().replace(norm_mode="soc", step_budget=0.05)
    ctrl = TubeMPC(sc.path, config=cfg, backend="clarabel")
    ric, budget = ctrl._p2_riccati, ctrl._budget
    need = budget.reserve_for_tail() + SAFETY * (ctrl._p2_prep_first_s + P2_COLD_ITERATIONS * ric.rti_s)
    assert ctrl._p2_prep_first_s > 0.0 and need < 0.05
    assert ctrl._lookahead_reserve(1e-6) == pytest.approx(need) and ctrl._lookahead_reserve(0.04) == 0.04
    rec = _run(ctrl, sc, 1)[0]
    assert rec.p2_lq and not rec.cut_short and not rec.fallback and rec.p2_sqp_iterations > 1
    assert ctrl._lookahead_reserve(1e-6) == 1e-6  # (Problem 2 has had its first solve)
    free = _run(_controller(sc, mode="soc", backend="clarabel"), sc, 1)[0]
    span = ctrl.params.tau_max - ctrl.params.tau_min
    assert np.max(np.abs(rec.tau - free.tau) / span) < 1e-9
