"""Under a step budget, Problem 1 handed over to the cold start's problem (exact cones,
interior point) after a plan taken up from it (``sqp_tube.cold_start.HANDOVER_STEPS``):
which steps, what they solve, that a later out-of-time QP does not hand over, and that a
controller on exact cones never does it; Problem 2 handed over to exact cones after a
failure outside its tube (``P2_HANDOVER_STEPS``): that the run then recovers, what the
hand-over solves, and that a budget that cannot hold it does not try. The budget is
generous (no test depends on the machine's speed); the closed-loop effect is measured by
``bench/cold_start.py`` and ``bench/budget_faults.py``. The tests that hand over after
``initialize()`` set ``initialize_lookahead=0``: with plans solved ahead (the default), the
steps after ``initialize()`` solve no Problem 1 of their own (``tests/test_lookahead.py``),
and a hand-over follows a budgeted cold start's take-up instead."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sqp_tube import TubeMPC
from sqp_tube.cold_start import COLD_BACKEND, COLD_OPTIONS, HANDOVER_STEPS, ColdStartSteps
from sqp_tube.nominal import NominalProblem
from sqp_tube.scenarios import paper_w1, paper_w2
from sqp_tube.simulation import simulate
from sqp_tube.steptime import HorizonReference
from tests.helpers.closed_loop import run_steps
from tests.helpers.faults import faulty_run

BUDGET = 0.2  # (generous: the hand-over waits for twice its longest recent time, in wall time)


@pytest.fixture
def tight(monkeypatch):
    """:func:`_tighten` for the test."""
    _tighten(monkeypatch)


def _tighten(monkeypatch):
    """Problem 1's own back-end's solve measured longer than the budget, as on a budget
    that binds (2 ms): the own solve does not go first after a take-up, the hand-over runs
    alone. (On a budget that holds both, the own back-end solves first, as without a
    budget, and the hand-over follows only a solve that was not usable:
    ``tests/test_step_budget.py::test_a_budget_that_does_not_bind_runs_as_no_budget``.)"""
    from sqp_tube.budget import RollingMax
    from sqp_tube.cold_start import RECENT

    reset = ColdStartSteps._reset_cold

    def long_own_solve(self):
        reset(self)
        self._p1_own_s = RollingMax(10 * BUDGET, RECENT)

    monkeypatch.setattr(ColdStartSteps, "_reset_cold", long_own_solve)


def _closed_loop(ctrl, sc, steps, initialize=True):
    """The records of ``steps`` quiet closed-loop steps (thrusts checked, :func:`run_steps`)."""
    return run_steps(ctrl, sc, steps, initialize=initialize, quiet=True)[0]


def test_initialize_under_a_budget_hands_problem1_over(monkeypatch, tight):
    """After ``initialize()`` without plans solved ahead, the next HANDOVER_STEPS steps' Problem 1 is one real-time
    iteration of the exact-cone problem from Problem 1's shifted plan — the same solution
    as an independent solve of that QP — and then Problem 1 is its own back-end's again."""
    sc = paper_w2()
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET, initialize_lookahead=0)
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    seen = []
    handed = ColdStartSteps._p1_handed_over

    def spy(self, t, ref, w1, deadline_ns, reserve_s):
        before = (t, ref.table.copy(), w1.copy(), self.nominal_state.copy())
        done = handed(self, t, ref, w1, deadline_ns, reserve_s)
        if done:
            seen.append(before + (self.p1.z.copy(),))
        return done

    monkeypatch.setattr(ColdStartSteps, "_p1_handed_over", spy)
    recs = _closed_loop(ctrl, sc, HANDOVER_STEPS + 4)
    flags = [r.p1_handed_over for r in recs]
    assert flags == [False] + [True] * HANDOVER_STEPS + [False] * 3
    for r in recs[1 : HANDOVER_STEPS + 1]:
        assert r.p1_status == "solved" and not r.p1_fallback
    # the hand-over's plan is the exact-cone RTI iteration, solved independently here
    own = NominalProblem(ctrl.params, cfg.replace(norm_mode="soc", qp_options=dict(COLD_OPTIONS)), COLD_BACKEND)
    own.use_interior_point()  # (as the cold start's problem: ColdStartSolver)
    assert len(seen) == HANDOVER_STEPS
    for t, table, w1, z0, z_taken in seen:
        ref = HorizonReference(t, table)
        own.setup(ref)
        own.set_instant(ref, z0)
        info = own.solve_from(w1, None)
        assert info.usable
        assert np.max(np.abs(own.z - z_taken)) < 1e-6


def test_the_handovers_are_counted(tight):
    """``simulate`` carries the flag as a column, the metrics count it."""
    sc = paper_w2().replace(duration=0.8)
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET, initialize_lookahead=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = simulate(TubeMPC(sc.path, config=cfg, backend="osqp"), sc, initialize=True)
    assert list(np.asarray(res.columns["p1_handed_over"], dtype=bool)[: HANDOVER_STEPS + 2]) == (
        [False] + [True] * HANDOVER_STEPS + [False]
    )
    assert res.metrics()["p1_handovers"] == HANDOVER_STEPS


def test_a_problem1_solve_out_of_time_later_falls_back_without_a_handover(tight):
    """The steps right after ``initialize()`` hand over; a Problem 1 QP that reports
    ``time_limit`` later under a budget falls back (the shifted plan) and the next steps
    are the own back-end's again — a hand-over there took Problem 2's time under faults.
    Without a budget the same fault is rescued instead."""
    cfg = paper_w1().controller_config().replace(norm_mode="linearized", step_budget=BUDGET, initialize_lookahead=0)
    _, recs, taus = faulty_run(cfg, at={6}, steps=12, initialize=True, mode="time_limit")
    assert np.all(np.isfinite(taus))
    flags = [r.p1_handed_over for r in recs]
    assert flags == [False] + [True] * HANDOVER_STEPS + [False] * (12 - 1 - HANDOVER_STEPS)
    assert recs[6].p1_fallback and recs[6].p1_status == "time_limit"
    assert not any(r.p1_fallback for r in recs[7:])

    unbudgeted = cfg.replace(step_budget=None)
    _, recs, _ = faulty_run(unbudgeted, at={6}, steps=8, initialize=True, mode="time_limit")
    assert not any(r.p1_handed_over for r in recs)
    assert recs[6].p1_rescued and not recs[6].p1_fallback


def test_exact_cones_never_hand_over():
    """A controller whose Problem 1 has exact cones solves the cold start's problem already."""
    sc = paper_w1()
    cfg = sc.controller_config().replace(norm_mode="soc", step_budget=BUDGET)
    ctrl = TubeMPC(sc.path, config=cfg, backend="clarabel")
    recs = _closed_loop(ctrl, sc, 6)
    assert not any(r.p1_handed_over for r in recs)


def test_no_handover_without_room_for_it():
    """A hand-over runs only if HANDOVER_MARGIN times its measured time is left before
    Problem 2's reserve: with an estimate longer than any budget, Problem 1 stays on its
    own back-end (and the run is the one without hand-overs)."""
    sc = paper_w2()
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET)
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    ctrl._cold_solver.rti_s = 10 * BUDGET
    recs = _closed_loop(ctrl, sc, 6)
    assert not any(r.p1_handed_over for r in recs)
    assert all(r.p1_iterations > 0 or r.p1_lq for r in recs[1:])  # (Problem 1's own QP solved it)


def _out_of_tube_run(monkeypatch, steps=60, p2_handover_steps=None, p2_rti_s=None):
    """paper-w1 under a generous budget after ``initialize()``: Problem 1's first hand-over
    and Problem 2's own back-end fail at steps 1-7 (``time_limit``), which takes the vehicle
    out of its tube (distance 0.85-0.91 against S = 0.60). ``p2_rti_s``: the Problem 2
    hand-over's first time estimate instead of the measured one. Returns the controller and
    the step records. Problem 1 does not leave the budget to Problem 2 after the faults
    (``P1_YIELD_STEPS`` = 0): with its shifted plans there the vehicle re-enters its tube at
    step 7 and OSQP's Problem 2 solves again from step 20 on (19 fallbacks instead of 59
    without the hand-over), which is not the failure the hand-over is for
    (``tests/test_step_budget.py`` tests the yield). Every Problem 2 QP goes to the failing
    back-end (``p2_lq_solve=False``)."""
    import solvers
    import sqp_tube.cold_start as cs
    import sqp_tube.controller as controller
    from tests.helpers.faults import FailAt

    monkeypatch.setattr(controller, "P1_YIELD_STEPS", 0)
    if p2_handover_steps is not None:
        monkeypatch.setattr(cs, "P2_HANDOVER_STEPS", p2_handover_steps)
    handed = ColdStartSteps._p1_handed_over

    def failing_first(self, t, ref, w1, deadline_ns, reserve_s):
        if round(t / 0.1) == 1:  # (the hand-over's QP ran out of time)
            self.p1.timing.usable, self.p1.timing.status, self.p1.timing.cut_short = False, "time_limit", True
            self._p1_handover.left = HANDOVER_STEPS
            return True
        return handed(self, t, ref, w1, deadline_ns, reserve_s)

    monkeypatch.setattr(ColdStartSteps, "_p1_handed_over", failing_first)
    sc = paper_w1()
    cfg = sc.controller_config().replace(
        norm_mode="linearized", step_budget=BUDGET, initialize_lookahead=0, p2_lq_solve=False
    )
    made = []

    def factory():
        b = solvers.get("osqp", **cfg.qp_settings())
        if len(made) == 1:  # Problem 2's
            b = FailAt(b, set(range(1, 8)), "time_limit")
        made.append(b)
        return b

    ctrl = TubeMPC(sc.path, config=cfg, backend=factory)
    if p2_rti_s is not None:
        ctrl._cold2_solver.rti_s = p2_rti_s

    def fail_at(k):
        made[1].enabled = k in made[1].at

    recs, _ = run_steps(ctrl, sc, steps, before_step=fail_at, initialize=True, quiet=True)
    return ctrl, recs


def test_problem2_outside_its_tube_is_handed_over_and_recovers(monkeypatch, tight):
    """Outside its tube OSQP's Problem 2 fails on every step (primal infeasibility with
    slacks of 1e3-1e4 in its scaled variables) and, without the hand-over, the run falls
    back on all of its last 10 steps; with it, Problem 2 is solved with exact cones from
    the first step after the faults, and the run ends without fallbacks, inside its tube."""
    from sqp_tube.cold_start import P2_HANDOVER_STEPS

    _, without = _out_of_tube_run(monkeypatch, p2_handover_steps=0)
    assert max(r.tube_distance - r.tube_size for r in without[:8]) > 0.2  # (left its tube)
    assert all(r.p2_fallback for r in without[-10:]) and not any(r.p2_handed_over for r in without)

    monkeypatch.undo()
    _tighten(monkeypatch)
    _, recs = _out_of_tube_run(monkeypatch)
    flags = [r.p2_handed_over for r in recs]
    assert any(flags[1:8]) and flags[8]  # (the first step after the faults: exact cones)
    assert all(r.p2_status == "solved" for r, f in zip(recs, flags, strict=True) if f)
    assert not any(r.fallback for r in recs[8 + P2_HANDOVER_STEPS :])
    assert max(r.tube_distance - r.tube_size for r in recs[-10:]) <= 0.0


def test_the_handed_over_problem2_is_the_exact_cone_rti_solve(monkeypatch, tight):
    """The hand-over's Problem 2 is one real-time iteration of the exact-cone Problem 2 from
    Problem 2's own prepared iterate: an independent solve of that QP agrees."""
    from sqp_tube.ancillary import AncillaryProblem

    cfg = paper_w1().controller_config().replace(norm_mode="linearized", step_budget=BUDGET, initialize_lookahead=0)
    seen = []
    handed = ColdStartSteps._p2_handed_over

    def spy(self, t, w2, deadline_ns, reserve_s):
        p2 = self.p2
        before = (p2.ref.t0, p2.ref.table.copy(), p2.z_bar.copy(), p2.v_bar.copy(), p2.s0, p2.x0.copy(), w2.copy())
        done = handed(self, t, w2, deadline_ns, reserve_s)
        if done:
            seen.append(before + (p2.z.copy(),))
        return done

    monkeypatch.setattr(ColdStartSteps, "_p2_handed_over", spy)
    ctrl, _ = _out_of_tube_run(monkeypatch, steps=14)
    assert len(seen) >= 3
    # (the hand-over's QP is Clarabel's: so is the independent solve, not the interior point's)
    soc = cfg.replace(norm_mode="soc", qp_options=dict(COLD_OPTIONS), p2_lq_solve=False)
    own = AncillaryProblem(ctrl.params, soc, COLD_BACKEND, path=paper_w1().path)
    for t0, table, z_bar, v_bar, s0, x0, w2, z_taken in seen:
        ref = HorizonReference(t0, table)
        own.setup(ref, z_bar, v_bar, s0)
        w, y = own.prepare(ref, z_bar, v_bar, s0, True, guess=w2)
        own.insert_measurement(w, x0)
        assert own.solve_from(w, y, linearized=True, iterations=1).usable
        assert np.max(np.abs(own.z - z_taken)) < 1e-6
        own.reset_warm_start()


def test_where_the_budget_cannot_hold_the_problem2_handover_the_tube_is_resized(monkeypatch, tight):
    """A Problem 2 hand-over whose reserve exceeds P2_HANDOVER_SHARE of the budget is never
    begun. Instead, the first failed step outside the tube re-sizes the tube carried to the
    next step to one that holds the vehicle's distance (TUBE_RESIZE_MARGIN times it, plus
    the smallest tube the tightening allows), warns NoTubeRecovery once,
    and OSQP's Problem 2 solves again from the first step after the faults; its own tube
    dynamics shrink the tube back and the vehicle ends inside it. (With the tube kept, this
    run fell back on every step from step 8 on: OSQP's Problem 2 does not converge outside
    its tube.)"""
    from sqp_tube.cold_start import TUBE_RESIZE_MARGIN
    from sqp_tube.health import Health, NoTubeRecovery

    warned = []
    monkeypatch.setattr(Health, "_warn", lambda self, message, category=None: warned.append((message, category)))
    ctrl, recs = _out_of_tube_run(monkeypatch, steps=40, p2_rti_s=BUDGET)
    assert not any(r.p2_handed_over for r in recs)
    resized = [k for k, r in enumerate(recs) if r.tube_resized]
    assert len(resized) == 1
    first = recs[resized[0]]
    assert first.p2_fallback and first.tube_distance > first.tube_size  # (failed, outside)
    assert all(not (r.p2_fallback and r.tube_distance > r.tube_size) for r in recs[: resized[0]])
    cfg = ctrl.config
    mu = cfg.tightening()
    need = max(float(np.max(mu - cfg.dt * cfg.gamma_max * np.arange(mu.size))), 0.0)
    assert need == pytest.approx(cfg.initial_tube())  # (the "auto" rule: 0.59 on paper-w1)
    assert first.tube_size_next == pytest.approx(min(cfg.S_max, TUBE_RESIZE_MARGIN * first.tube_distance + need))
    assert recs[resized[0] + 1].tube_size == first.tube_size_next
    # ... said once, at that step
    told = [m for m, c in warned if c is NoTubeRecovery]
    assert len(told) == 1 and f"at t = {first.t:.6g} s" in told[0] and "re-sized" in told[0]
    # Problem 2 solves again once the faults end, and the tube shrinks back
    assert not any(r.p2_fallback for r in recs[8:])
    assert recs[-1].tube_size == pytest.approx(recs[0].tube_size_next, abs=1e-3)  # (back to its floor, ~0.596)
    assert max(r.tube_distance - r.tube_size for r in recs[-10:]) <= 0.0
    assert int(ctrl.history.column("tube_resized").sum()) == 1  # (the history carries the flag)


def test_no_tube_recovery_warns_once_per_run():
    """``Health.no_tube_recovery`` warns once, with the reserve and the budget, until reset."""
    import warnings

    from sqp_tube.health import Health, NoTubeRecovery

    h = Health("TubeMPC")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        h.no_tube_recovery(0.8, 1.79e-3, 1.4e-3, 2e-3, 0.95)
        h.no_tube_recovery(0.9, 1.79e-3, 1.4e-3, 2e-3, 0.95)
        h.reset()
        h.no_tube_recovery(1.0, 1.79e-3, 1.4e-3, 2e-3, 0.95)
    got = [w for w in seen if issubclass(w.category, NoTubeRecovery)]
    assert [("t = 0.8 s" in str(w.message), "t = 1 s" in str(w.message)) for w in got] == [(True, False), (False, True)]
    message = str(got[0].message)
    assert "1.79 ms" in message and "1.4 ms" in message and "2 ms" in message and "S = 0.95" in message
