"""The step budget (``TubeMPCConfig.step_budget``): deadlines, time-limited QPs, the
budgeted cold start, ``initialize()``, and faults that spend the whole time limit.

These tests check what the budget does — the time limits handed to the back-ends never
exceed the time left, cut-short steps are flagged with the reason ``budget``, the thrust
is finite and inside the limits, the run recovers — not how long steps take on this
(shared, noisy) machine: the timing targets are measured by ``sqp-tube bench latency
--step-budget`` and ``bench/budget_faults.py`` (see bench/README.md).
"""

from __future__ import annotations

import gc
import time

import numpy as np
import pytest
from helpers.closed_loop import run_steps

import solvers
from solvers.faults import FaultInjectingBackend
from sqp_tube import TubeMPC
from sqp_tube.benchmarks.common import StepCPU
from sqp_tube.scenarios import paper_w1

BUDGET = 0.02  # generous: these tests must not depend on the machine's load


class LimitRecorder(FaultInjectingBackend):
    """Records every time limit set and whether the collector was on during each solve."""

    def __init__(self, inner, rate=0.0, modes=("spend_time_limit",), seed=0):
        super().__init__(inner, rate, modes, seed)
        self.limits: list[float] = []
        self.gc_during_solve: list[bool] = []

    def set_time_limit(self, seconds):
        self.limits.append(float("nan") if seconds is None else float(seconds))
        super().set_time_limit(seconds)

    def solve(self):
        self.gc_during_solve.append(gc.isenabled())
        return super().solve()


def test_budget_is_validated_and_needs_a_time_limit_back_end():
    with pytest.raises(ValueError, match="step_budget"):
        paper_w1().controller_config().replace(step_budget=-1e-3)
    with pytest.raises(ValueError, match="step_budget"):
        paper_w1().controller_config().replace(step_budget=float("inf"))
    pytest.importorskip("daqp")
    sc = paper_w1()
    with pytest.raises(ValueError, match=r"step_budget.*qpsolvers:daqp.*time limit"):
        TubeMPC(sc.path, config=sc.controller_config().replace(step_budget=0.01), backend="qpsolvers:daqp")


def test_every_qp_time_limit_fits_in_the_budget_and_gc_is_off_in_the_step():
    sc = paper_w1()
    made: list[LimitRecorder] = []

    def factory():
        made.append(LimitRecorder(solvers.get("osqp", time_limit=0.05)))
        return made[-1]

    # (every Problem 2 QP to the back-end, whose time limits are checked: p2_lq_solve=False)
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET, p2_lq_solve=False)
    ctrl = TubeMPC(sc.path, config=cfg, backend=factory)
    ctrl.initialize(0.0, sc.initial_state())  # outside the budget: the configured qp_time_limit
    assert all(b.limits == [0.05] for b in made)
    for b in made:
        b.limits.clear()
        b.gc_during_solve.clear()
    # (Problem 1's plans of the first initialize_lookahead instants are initialize()'s)
    recs, _ = run_steps(ctrl, sc, ctrl.config.initialize_lookahead + 10)
    called = [b for b in made if b.gc_during_solve]
    assert any(b is ctrl.p2.ws.backend for b in called)
    if len(called) < len(made):  # (Problem 1's back-end: its QPs had no active inequality;
        assert all(r.p1_lq or r.p1_ahead for r in recs[1:])  # the first plan is initialize()'s)
    for b in called:
        assert b.limits and max(b.limits) <= BUDGET  # inside a step never more than the budget
        assert all(lim > 0 for lim in b.limits)
        assert b.gc_during_solve and not any(b.gc_during_solve)  # no collector inside a step
    assert gc.isenabled()  # switched back on after the step
    assert all(r.budget_s == BUDGET for r in recs)
    assert all(np.isfinite(r.budget_left_s) for r in recs)


def test_faults_spending_the_time_limit_are_flagged_budget_and_the_run_recovers():
    """10 % of the solves spend their whole time limit, then a 1 s burst of all solves (every
    Problem 2 QP to the faulty back-end: ``p2_lq_solve=False``; its Riccati solve would take
    nearly all and leave the faults nothing to hit)."""
    sc = paper_w1()
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET, p2_lq_solve=False)
    clean = TubeMPC(sc.path, config=cfg, backend="osqp")
    clean.initialize(0.0, sc.initial_state())
    _, err_clean = run_steps(clean, sc, 120)

    made: list[LimitRecorder] = []

    def factory():
        made.append(LimitRecorder(solvers.get("osqp", time_limit=0.05), rate=0.1, seed=len(made)))
        return made[-1]

    ctrl = TubeMPC(sc.path, config=cfg, backend=factory)
    ctrl.initialize(0.0, sc.initial_state())
    burst = range(40, 50)  # rate 1.0 for these 10 steps: every solve runs out of time

    def faulty(k):
        for b in made:
            b.rate = 1.0 if k in burst else 0.1

    recs, errs = run_steps(ctrl, sc, 120, before_step=faulty)
    # every solve of the burst, and about 10 % of the others (Problem 2's, mostly: Problem 1's
    # QPs without an active inequality do not reach the back-end, p1_lq_solve)
    assert sum(b.counts["spend_time_limit"] for b in made) >= len(burst) + 5
    in_burst = [recs[k] for k in burst]
    assert all(r.fallback and "budget" in r.fallback_reason for r in in_burst)
    assert all(r.cut_short for r in in_burst)
    # tracking recovers: the last 4 s track as the fault-free run does (within 5 %)
    tail = slice(80, 120)
    rms = np.sqrt(np.mean(errs[tail, :3] ** 2, axis=0)).sum()
    rms_clean = np.sqrt(np.mean(err_clean[tail, :3] ** 2, axis=0)).sum()
    assert rms <= 1.05 * rms_clean + 1e-3


class Oversleeper(LimitRecorder):
    """Sleeps 2 ms past the time limit of every solve while ``armed``: a process that did not
    run for that long inside the solver call."""

    armed = False

    def solve(self):
        res = super().solve()
        if self.armed:
            time.sleep(self.limits[-1] + 2e-3)
        return res


def test_a_qp_that_ends_past_its_time_limit_is_measured_as_an_overrun():
    """``timing.qp_overrun_s``: how far a QP ran past the limit it was given (what the soak
    reports for each budget miss); none on a solver that honours its limit."""
    sc = paper_w1()
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET)
    made: list[Oversleeper] = []

    def factory():
        made.append(Oversleeper(solvers.get("osqp", time_limit=0.05)))
        return made[-1]

    ctrl = TubeMPC(sc.path, config=cfg, backend=factory)
    ctrl.initialize(0.0, sc.initial_state())
    x = sc.initial_state()
    ctrl.step(0.0, x)
    assert ctrl.p1.timing.qp_overrun_s == 0.0 and ctrl.p2.timing.qp_overrun_s == 0.0  # within their limits
    for b in made:
        b.armed = True
    ctrl.step(sc.dt, x)
    assert ctrl.p1.timing.qp_overrun_s >= 1.9e-3 or ctrl.p2.timing.qp_overrun_s >= 1.9e-3
    assert np.all(np.isfinite(ctrl.last.tau))


def test_a_descheduled_step_does_not_starve_problem_2():
    """One step whose tail (thrust, record) measured 50 ms — the process was descheduled
    during it — must not take Problem 2's time for the next steps: the reserves are capped
    at a share of the budget. (Uncapped, Problem 2 had no time for 32 steps, and on a busy
    machine the vehicle then left the tube for good.)"""
    from sqp_tube.budget import TAIL_SHARE

    sc = paper_w1()
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET)
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    ctrl.initialize(0.0, sc.initial_state())

    def descheduled(k):
        if k == 5:
            ctrl._budget.tail.add(0.05)

    recs, _ = run_steps(ctrl, sc, 20, before_step=descheduled)
    assert ctrl._budget.reserve_for_tail() <= TAIL_SHARE * BUDGET
    assert not any(r.p2_fallback for r in recs[5:])


def test_initialize_converges_the_first_plan_into_its_sets():
    sc = paper_w1()
    cfg = sc.controller_config().replace(norm_mode="linearized")
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    ctrl.initialize(0.0, sc.initial_state())
    tol = cfg.nominal_reiterate_tol
    assert ctrl.p1.set_excess(ctrl.p1.z) <= tol  # the first plan is inside its sets
    tau = ctrl.step(0.0, sc.initial_state())
    assert np.all(np.isfinite(tau)) and not ctrl.last.fallback
    assert ctrl.last.p1_status == "solved" and (ctrl.last.p2_iterations > 0 or ctrl.last.p2_lq)
    with pytest.raises(ValueError, match="initialize"):
        ctrl.initialize(0.1, sc.initial_state())


def _tracking_after(errs: np.ndarray, dt: float, t: float = 2.0) -> float:
    """RMS of x_e + y_e + ψ_e over the instants from ``t`` on (the bench's "tracking after 2 s")."""
    return float(np.sqrt(np.mean(errs[int(round(t / dt)) :, :3] ** 2, axis=0)).sum())


COLD_CASES = [(s, b, m) for s in ("paper-w1", "paper-w2") for b, m in (("osqp", "linearized"), ("clarabel", "soc"))]


@pytest.mark.parametrize("name,backend,mode", COLD_CASES)
@pytest.mark.parametrize("p2_in_cold_steps", [True, False], ids=["with-p2", "local-law"])
def test_budgeted_cold_start_joins_the_unbudgeted_run(name, backend, mode, p2_in_cold_steps):
    """Without initialize(), under a budget: the cold start runs across the first steps (one
    SQP iteration a step here, whatever the machine: what a 2 ms budget leaves on OSQP),
    every cold step flagged ``budget`` with a finite thrust inside the limits; the plan it
    takes up within 5 steps is inside its sets, and from 2 s on the run tracks at least as
    well as the unbudgeted run (within 5 %, must-show 2's tolerance) — with Problem 2 around
    the iterate in the cold steps, or with only the local law around it (no time for
    Problem 2 after the SQP iteration, as on OSQP at 2 ms). The one exception, stated: on
    paper-w2 with the local law only, the 5 cold steps leave the run 15–20 % behind over
    2–4 s (9 % over all of t ≥ 2 s); it joins from 4 s on."""
    from sqp_tube.scenarios import get

    sc = get(name)
    cfg = sc.controller_config().replace(norm_mode=mode)
    _, err_free = run_steps(TubeMPC(sc.path, config=cfg, backend=backend), sc, sc.n_steps)
    ctrl = TubeMPC(sc.path, config=cfg.replace(step_budget=BUDGET), backend=backend)
    ctrl._cold_solver.per_step = 1
    cpu = StepCPU(ctrl, sc.n_steps)  # (the step's own CPU time: not the time the OS gave others)
    if not p2_in_cold_steps:
        ctrl._budget.left = lambda deadline_ns: 0.0  # no time for Problem 2 after the SQP
    taken_up = {}

    def watch(k):
        if not ctrl._cold1 and "excess" not in taken_up:
            taken_up.update(step=k - 1, excess=ctrl.p1.set_excess(ctrl.p1.z))

    recs, errs = run_steps(ctrl, sc, sc.n_steps, before_step=watch)
    cold = [r for r in recs if r.p1_fallback]
    assert recs[0] is cold[0] and cpu.cpu_s[0] <= BUDGET
    assert all(r.cut_short and "budget" in r.fallback_reason for r in cold)
    assert taken_up["step"] <= 5 and len(cold) <= taken_up["step"] + 1
    assert taken_up["excess"] <= cfg.nominal_reiterate_tol  # the first plan is inside its sets
    join_by = 4.0 if (name, p2_in_cold_steps) == ("paper-w2", False) else 2.0
    assert _tracking_after(errs, sc.dt, join_by) <= 1.05 * _tracking_after(err_free, sc.dt, join_by)


@pytest.mark.parametrize("name", ["paper-w1", "paper-w2"])
def test_a_cold_start_whose_qps_never_fit_the_budget_takes_its_roll_out_up(name):
    """Every QP of the budgeted cold start's own problem spends its whole time limit and
    reports ``time_limit`` (a cold start that never fits the budget: an interior-point QP cut
    short gives no iterate; the compiled interior point is detached, so that every QP goes to
    the faulty back-end). After STARVED_LOSSES lost iterations the roll-out of its iterate
    is taken up, flagged and warned (ControllerDegraded), and Problem 1's real-time
    iterations on the own back-end go on from it: the run tracks from 6 s on as the
    fault-free budgeted run does (within 5 %). Before this, such a controller never left
    its cold start and the vehicle diverged (paper-w2 on 2 ms: tracking 6.8 against 0.18)."""
    from sqp_tube.cold_start import STARVED_LOSSES
    from sqp_tube.health import ControllerDegraded
    from sqp_tube.scenarios import get

    sc = get(name)
    steps = 100
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET)
    clean = TubeMPC(sc.path, config=cfg, backend="osqp")
    clean._cold_solver.per_step = 1
    _, err_clean = run_steps(clean, sc, steps, quiet=True)
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    ctrl._cold_solver.prob.use_interior_point(False)  # (every QP on the faulty back-end)
    ws = ctrl._cold_solver.prob.ws
    ws.backend = FaultInjectingBackend(ws.backend, 1.0, ("spend_time_limit",))
    cpu = StepCPU(ctrl, steps)  # (the step's own CPU time: not the time the OS gave others)
    with pytest.warns(ControllerDegraded, match="cold start's last 3 SQP iterations ran out"):
        recs, errs = run_steps(ctrl, sc, steps)
    assert ws.backend.counts["spend_time_limit"] == STARVED_LOSSES  # (then never asked again)
    taken_up = STARVED_LOSSES - 1  # one lost iteration a step (20 ms: no step skips one)
    assert all(r.p1_fallback and r.cut_short and "budget" in r.fallback_reason for r in recs[: taken_up + 1])
    assert not ctrl._cold1 and not all(r.p1_fallback for r in recs[taken_up + 1 :])
    assert cpu.count == steps and np.all(cpu.cpu_s <= BUDGET + 0.2e-3)
    assert _tracking_after(errs, sc.dt, 6.0) <= 1.05 * _tracking_after(err_clean, sc.dt, 6.0)


def test_a_cold_start_with_no_time_for_any_qp_is_starved_too():
    """A budget that leaves the cold start's SQP no time for even one QP (its solves see a
    deadline already past: status ``time_limit``, no QP iteration): those forced iterations
    count as lost too, and the roll-out is taken up after STARVED_LOSSES of them (measured:
    a 1 ms budget on OSQP, accepted at construction, diverged on paper-w2 before — tracking
    after 2 s 7.1 — and now takes its plan up at step 44 and tracks)."""
    import time

    from sqp_tube.cold_start import MAX_SKIPS, STARVED_LOSSES

    sc = paper_w1()
    ctrl = TubeMPC(sc.path, config=sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET),
                   backend="osqp")  # fmt: skip
    prob = ctrl._cold_solver.prob
    solve_from = prob.solve_from
    prob.solve_from = lambda *a, **k: solve_from(*a, **{**k, "deadline_ns": time.perf_counter_ns() - 1})
    # (the losses when it starved: the re-iterations after the take-up reuse the solver afresh)
    starved, warn = [], ctrl.health.cold_start_starved
    ctrl.health.cold_start_starved = lambda t, losses, budget_s: (starved.append(losses), warn(t, losses, budget_s))
    recs, _ = run_steps(ctrl, sc, STARVED_LOSSES * (MAX_SKIPS + 1), quiet=True)
    assert len(starved) == 1 and starved[0] >= STARVED_LOSSES and not ctrl._cold1
    lost = [r for r in recs if r.p1_status == "time_limit"]
    assert len(lost) >= STARVED_LOSSES and all(r.p1_fallback and r.p1_iterations == 0 for r in lost)


def test_budgeted_cold_start_begins_again_after_a_reset():
    sc = paper_w1()
    ctrl = TubeMPC(sc.path, config=sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET),
                   backend="osqp")  # fmt: skip
    ctrl._cold_solver.per_step = 1
    run_steps(ctrl, sc, 10)
    assert not ctrl._cold1
    ctrl.reset()
    recs, _ = run_steps(ctrl, sc, 3)
    assert recs[0].p1_fallback and "budget" in recs[0].fallback_reason


@pytest.mark.parametrize("name", ["mpc1", "mpc2", "lmpc", "mpc3"])
def test_comparison_controllers_take_the_same_budget(name):
    """``step_budget`` means the same for the comparison controllers: their QP time limits
    come from the time left, a solve that runs out is flagged ``budget``, the thrust stays
    finite and inside the limits, and a back-end without time limits is refused."""
    from sqp_tube.registry import CONTROLLERS

    sc = paper_w1()
    cfg = sc.controller_config().replace(step_budget=BUDGET)
    made: list[LimitRecorder] = []

    def factory():
        made.append(LimitRecorder(solvers.get("osqp", time_limit=0.05), rate=0.2, seed=len(made)))
        return made[-1]

    ctrl = CONTROLLERS[name](sc.path, None, cfg, factory)
    assert ctrl.config.step_budget == BUDGET
    recs, _ = run_steps(ctrl, sc, 40)
    limits = [lim for b in made for lim in b.limits]
    assert limits and max(limits) <= BUDGET
    faulty = [r for r in recs if r.fallback and "budget" in r.fallback_reason]
    assert faulty and all(r.cut_short for r in faulty)
    assert all(r.budget_s == BUDGET for r in recs)
    pytest.importorskip("daqp")
    with pytest.raises(ValueError, match="step_budget.*time limit"):
        CONTROLLERS[name](sc.path, None, cfg, "qpsolvers:daqp")


@pytest.mark.parametrize("name", ["mpc1", "mpc2", "lmpc", "mpc3"])
def test_comparison_controllers_refuse_a_budget_shorter_than_their_last_qp(name):
    """As TubeMPC: a step budget shorter than the step's last QP (its CPU time, the less of
    two solves on the construction data) is refused when the controller is built, naming
    the field and the measured time; a budget every QP fits (0.5 s: the cold first steps
    take thousands of ADMM iterations) is accepted, and the measurement leaves no state
    behind (the run repeats an unbudgeted controller's first steps)."""
    from sqp_tube.registry import CONTROLLERS

    sc = paper_w1()
    cfg = sc.controller_config()
    with pytest.raises(ValueError, match=r"step_budget=1e-06 s cannot be kept: the step's last QP alone takes"):
        CONTROLLERS[name](sc.path, None, cfg.replace(step_budget=1e-6), "osqp")
    ctrl = CONTROLLERS[name](sc.path, None, cfg.replace(step_budget=0.5), "osqp")
    # without the 50 ms default QP limit: mpc1's first QP takes 5 700 ADMM iterations (20-38 ms
    # here), and on a loaded machine that limit, not the budget's, cut it short
    free = CONTROLLERS[name](sc.path, None, cfg.replace(qp_time_limit=None), "osqp")
    recs, _ = run_steps(ctrl, sc, 5, quiet=True)
    recs_free, _ = run_steps(free, sc, 5, quiet=True)
    np.testing.assert_allclose([r.tau for r in recs], [r.tau for r in recs_free], rtol=0, atol=1e-6)


def test_under_a_budget_a_fallback_warns_at_the_next_call_inside_its_budget():
    """Printing a ControllerDegraded warning costs ~0.1 ms, which the step that fell back
    has not planned for: under a budget it is held and issued by the next budgeted call
    (and by reset() / the end of simulate for the last step's); without one, at once."""
    import warnings

    from sqp_tube.health import ControllerDegraded

    sc = paper_w1()
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET)
    made: list[LimitRecorder] = []

    def factory():
        made.append(LimitRecorder(solvers.get("osqp", time_limit=0.05), rate=0.0, seed=len(made)))
        return made[-1]

    ctrl = TubeMPC(sc.path, config=cfg, backend=factory)
    ctrl.initialize(0.0, sc.initial_state())
    x = sc.initial_state()
    caught = []
    for k in range(3):
        for b in made:
            b.rate = 1.0 if k == 1 else 0.0  # step 1: every solve runs out of time
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            ctrl.step(k * sc.dt, x)
        caught.append([m for m in w if issubclass(m.category, ControllerDegraded)])
        if k == 1:
            assert ctrl.last.fallback and "budget" in ctrl.last.fallback_reason
    assert caught[1] == [], "the step that fell back printed its warning inside its own budget"
    assert len(caught[2]) == 1 and "fell back at t = 0.1 s" in str(caught[2][0].message)
    # a held warning of the run's last step is not lost: reset() issues it
    ctrl.reset()
    ctrl.initialize(0.0, x)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        for k in range(2):
            for b in made:
                b.rate = 1.0 if k == 1 else 0.0
            ctrl.step(k * sc.dt, x)
    assert ctrl.last.fallback and not [m for m in w if issubclass(m.category, ControllerDegraded)]
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        ctrl.reset()
    assert [str(m.message) for m in w if issubclass(m.category, ControllerDegraded)] == [
        str(caught[2][0].message)
    ]


def test_rolling_max_keeps_a_measured_floor_and_replaces_a_guess():
    """A reserve's first value timed at construction is a floor for a window; a guess
    (``provisional``) is replaced by the first measurement: the budgeted cold start's
    150 µs guesses of its local law and roll-out, kept for 32 steps, made the SQP skip
    every second or third cold step (take-up at steps 13–21 on paper-w2, OSQP 2 ms)."""
    from sqp_tube.budget import RollingMax

    floor = RollingMax(150e-6, window=4)
    floor.add(20e-6)
    assert floor.value() == 150e-6
    for _ in range(3):
        floor.add(20e-6)
    assert floor.value() == 20e-6
    guess = RollingMax(150e-6, window=4, provisional=True)
    guess.add(20e-6)
    assert guess.value() == 20e-6
    guess.add(50e-6)
    assert guess.value() == 50e-6
    for _ in range(4):
        guess.add(30e-6)
    assert guess.value() == 30e-6


def test_problem_1_without_time_for_a_qp_keeps_shifting_its_plan():
    """A budgeted step that leaves Problem 1 no time for a single QP iteration (here: the
    reserve for Problem 2 is the whole budget) falls back on the shifted plan, shifted
    again at every such step, and the nominal state follows it. Before the fix the
    fallback kept ``ws.last`` — an earlier instant's solve — as the iterate: the plan froze
    and the nominal state went on with the same first input every step (under a 0.5 ms
    budget on OSQP it grew by 1 a step, to 1e31, and the QP data past OSQP's infinity)."""
    sc = paper_w1()
    # (initialize_lookahead=0: the steps after initialize() solve their own Problem 1)
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET, initialize_lookahead=0)
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")

    def starve_from_6(k):  # from step 6 on Problem 1 finds no time left
        if k == 6:
            ctrl._budget.reserve_for_p2 = lambda: BUDGET

    recs, _ = run_steps(ctrl, sc, 14, before_step=starve_from_6, initialize=True)
    # (steps 1-3: Problem 1 handed over to the cold start's problem after initialize();
    # then its own QPs, whose last solve is what the starved steps must not keep)
    assert all(not r.p1_fallback for r in recs[:6]) and not any(r.p1_handed_over for r in recs[4:6])
    starved = recs[6:]
    assert all(r.p1_fallback and r.p1_iterations == 0 and "budget" in r.fallback_reason for r in starved)
    for prev, rec in zip(recs[5:-1], starved, strict=True):
        # the plan shifted one stage (its last stage extended by the local law; its first
        # state is the nominal state) ...
        np.testing.assert_allclose(rec.nominal_plan[1:-1], prev.nominal_plan[2:], rtol=0, atol=1e-12)
        np.testing.assert_allclose(rec.nominal_inputs[:-1], prev.nominal_inputs[1:], rtol=0, atol=1e-12)
        # ... and the nominal state where the previous plan's first input took it (to the
        # QP's accuracy on its dynamics rows: 2e-4 here)
        np.testing.assert_allclose(rec.nominal_state, prev.nominal_plan[1], rtol=0, atol=1e-3)
    z_norm = [float(np.linalg.norm(r.nominal_state)) for r in recs]
    assert max(z_norm[6:]) <= z_norm[6] + 1e-9  # (the local law's tail: it converges here)


def test_a_budget_shorter_than_problem_2s_qp_is_refused_at_construction():
    """A step budget shorter than one of Problem 2's QPs (its CPU time, the less of two
    solves on the construction data: other programs' load does not count) cannot be kept
    by any step: refused when the controller is built, naming the field and the measured
    time. A budget the QPs fit is accepted."""
    sc = paper_w1()
    cfg = sc.controller_config().replace(norm_mode="linearized")
    refused = r"TubeMPCConfig.step_budget=1e-06 s cannot be kept: Problem 2's QP alone takes [0-9.]+ ms of CPU"
    with pytest.raises(ValueError, match=refused):
        TubeMPC(sc.path, config=cfg.replace(step_budget=1e-6), backend="osqp")
    ctrl = TubeMPC(sc.path, config=cfg.replace(step_budget=BUDGET), backend="osqp")
    assert ctrl._budget.budget == BUDGET


def test_after_a_problem2_cut_short_problem1_leaves_the_budget_to_it():
    """A Problem 2 QP cut short by the budget (a fault reporting ``time_limit`` at step 24,
    after the plans solved ahead): the next P1_YIELD_STEPS steps' Problem 1 solves no QP —
    its plan shifted one stage, flagged ``p1_yielded``, not a fallback — while Problem 2
    solves; then Problem 1 solves again. Measured (12 + 12 interleaved runs, Clarabel with cones at 4 ms after
    ``initialize()``, a noisy phase of the machine): tracking after 2 s at most 0.085 /
    0.135 on paper-w1 / paper-w2 against up to 1.03 / 1.61 without it."""
    from sqp_tube.controller import P1_YIELD_STEPS
    from tests.helpers.faults import faulty_run

    cfg = paper_w1().controller_config().replace(norm_mode="linearized", step_budget=BUDGET)
    ctrl, recs, taus = faulty_run(cfg, at={24}, problem=2, steps=32, initialize=True, mode="time_limit")
    assert np.all(np.isfinite(taus))
    assert np.all(taus <= ctrl.params.tau_max) and np.all(taus >= ctrl.params.tau_min)
    assert recs[24].p2_fallback and "P2 budget" in recs[24].fallback_reason and not recs[24].p1_fallback
    yielded = recs[25 : 25 + P1_YIELD_STEPS]
    for prev, rec in zip(recs[24:], yielded, strict=False):
        assert rec.p1_yielded and rec.p1_iterations == 0 and rec.p1_status == "unsolved"
        assert rec.cut_short and not rec.fallback and rec.fallback_reason == ""
        np.testing.assert_allclose(rec.nominal_plan[1:-1], prev.nominal_plan[2:], rtol=0, atol=1e-12)
        np.testing.assert_allclose(rec.nominal_plan[0], rec.nominal_state, rtol=0, atol=1e-12)
    assert all(not r.fallback and not r.p1_yielded and (r.p1_iterations > 0 or r.p1_lq)
               for r in recs[25 + P1_YIELD_STEPS :])  # fmt: skip
    assert not any(r.p1_fallback or r.p1_yielded for r in recs[:25])

    _, recs, _ = faulty_run(cfg.replace(step_budget=None), at={24}, problem=2, steps=27, initialize=True,
                            mode="time_limit")  # fmt: skip
    assert not any(r.p1_fallback or r.p1_yielded for r in recs)  # (no budget: nothing to leave)


@pytest.mark.parametrize(
    ("name", "backend", "mode", "lookahead"),
    [
        ("paper-w2", "osqp", "linearized", 20),  # the cold start's look-ahead inside the first step
        ("paper-w2", "osqp", "linearized", 0),  # re-iterations and the first steps after the take-up
        ("paper-w2", "clarabel", "soc", 0),
    ],
)
def test_a_budget_that_does_not_bind_runs_as_no_budget(name, backend, mode, lookahead):
    """A budget far above every step's time changes nothing: the budgeted cold start ends in
    its first step and looks ahead, the re-iterations of Problem 1 are the cold start's
    converged solves, the first Problem 2 is solved with exact cones and no hand-over
    follows the take-up — as without a budget. Every thrust and tube size is the
    unbudgeted run's (before, a 1 s budget on paper-w2 / OSQP differed by 3.9 % of the
    thrust range at step 1 and ended with a closed-loop cost 2.5 % higher)."""
    from sqp_tube.scenarios import get

    sc = get(name)
    runs = []
    for budget in (None, 1.0):
        cfg = sc.controller_config().replace(norm_mode=mode, step_budget=budget, initialize_lookahead=lookahead)
        ctrl = TubeMPC(sc.path, config=cfg, backend=backend)
        runs.append(run_steps(ctrl, sc, 60, quiet=True)[0])
    free, budgeted = runs
    span = np.asarray(ctrl._tau_max) - np.asarray(ctrl._tau_min)
    for k, (a, b) in enumerate(zip(free, budgeted, strict=True)):
        assert np.max(np.abs(a.tau - b.tau) / span) <= 1e-9, k
        assert abs(a.tube_size - b.tube_size) <= 1e-10, k
        assert (a.p1_ahead, a.p1_sqp_iterations) == (b.p1_ahead, b.p1_sqp_iterations), k
        assert not (b.cut_short or b.fallback or b.p1_handed_over or b.p2_handed_over), k
        assert b.budget_s == 1.0
    assert not budgeted[0].p1_fallback  # (the plan taken up at the first step)
    if lookahead:
        assert all(r.p1_ahead for r in budgeted[1 : lookahead + 1])
    else:  # (the re-iterations ran under the budget)
        assert any(r.p1_sqp_iterations > 1 for r in budgeted[1:])


def test_the_budgeted_look_ahead_keeps_only_instants_solved_as_without_a_budget():
    """Under a budget the cold start's step looks ahead only as far as each instant is
    solved as the unbudgeted step would: an instant whose re-iteration the budget leaves to
    the own back-end (here its expected time exceeds any budget) ends the look-ahead without
    it, and the step at that instant solves Problem 1 itself."""
    from sqp_tube.scenarios import paper_w2

    sc = paper_w2()
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=1.0)
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    ctrl._reiteration_estimate = lambda: 10.0  # (no budgeted re-iteration fits)
    recs, _ = run_steps(ctrl, sc, 3, quiet=True)
    assert not recs[0].p1_fallback  # (the plan taken up at the first step)
    assert not recs[1].p1_ahead and recs[1].p1_sqp_iterations > 1  # (t = δ re-iterates, in its own step)
    assert not recs[1].p1_fallback


@pytest.mark.parametrize(
    ("name", "backend", "mode", "budget"),
    [
        ("paper-w1", "osqp", "linearized", 0.004),
        ("paper-w2", "osqp", "linearized", 0.008),
        ("paper-w2", "osqp", "linearized", 0.016),
        ("paper-w1", "clarabel", "soc", 0.008),
        ("paper-w2", "clarabel", "soc", 0.016),
    ],
)
def test_budgets_between_binding_and_not_keep_the_contract(name, backend, mode, budget):
    """Budgets where the cold start, its look-ahead, the converged re-iteration and the first
    exact-cone Problem 2 fit in part (which parts depends on the machine's speed): every
    thrust finite and inside the limits, every record carries the budget, and the cold
    start's plan is taken up (what the closed loop costs there: ``bench/cold_start.py``)."""
    from sqp_tube.scenarios import get

    sc = get(name)
    cfg = sc.controller_config().replace(norm_mode=mode, step_budget=budget)
    ctrl = TubeMPC(sc.path, config=cfg, backend=backend)
    recs, _ = run_steps(ctrl, sc, 40, quiet=True)  # (run_steps checks every thrust's limits too)
    taus = np.array([r.tau for r in recs])
    assert np.all(np.isfinite(taus))
    assert np.all(taus >= ctrl.params.tau_min - 1e-9) and np.all(taus <= ctrl.params.tau_max + 1e-9)
    assert all(r.budget_s == budget for r in recs)
    assert not ctrl._cold1 and any(not r.p1_fallback for r in recs)  # (the plan taken up)


def test_problem1_does_not_yield_for_a_problem2_cut_short_at_the_cold_starts_take_up():
    """A Problem 2 cut short in the step that takes the budgeted cold start's plan up (or in a
    cold step, where Problem 2 tracks an iterate) leaves Problem 1 to solve in the next steps:
    they are the approach, where Problem 1's optimum moves most. Measured with Clarabel at 4 ms
    (``python bench/cold_start.py``): Problem 1 yielding there for P1_YIELD_STEPS steps took
    paper-w1's closed-loop cost to +45.8 % of the converged NLP's and its vehicle out of the
    tube at 4 steps; without those yields +6.6 % and none. One step later the yield is as
    before (the step after it solves no QP of Problem 1)."""
    from sqp_tube.controller import P1_YIELD_STEPS
    from sqp_tube.scenarios import get

    sc = get("paper-w1")
    # (no plans solved ahead: a step that takes one up solves no QP of Problem 1 anyway)
    cfg = sc.controller_config().replace(norm_mode="soc", step_budget=BUDGET, initialize_lookahead=0)
    for delay, yields in ((0, False), (1, True)):
        ctrl = TubeMPC(sc.path, config=cfg, backend="clarabel")
        ctrl._cold_solver.per_step = 1  # (the cold start across steps, whatever the machine)
        solve_from = ctrl.p2.solve_from
        state = {"after": None, "cut": None}

        def cut_short_once(*args, ctrl=ctrl, solve_from=solve_from, state=state, delay=delay, **kwargs):
            info = solve_from(*args, **kwargs)
            if not ctrl._cold1:
                state["after"] = 0 if state["after"] is None else state["after"] + 1
                if state["after"] == delay and state["cut"] is None:
                    state["cut"] = ctrl.expected_time
                    ctrl.p2.timing.cut_short, ctrl.p2.timing.usable, ctrl.p2.timing.status = True, False, "time_limit"
            return info

        ctrl.p2.solve_from = cut_short_once
        recs, _ = run_steps(ctrl, sc, 12, quiet=True)
        k = next(i for i, r in enumerate(recs) if r.p2_fallback and r.p2_status == "time_limit")
        assert not recs[k].p1_fallback and recs[k].cut_short
        after = recs[k + 1 : k + 1 + P1_YIELD_STEPS]
        if yields:
            assert all(r.p1_yielded and r.p1_status == "unsolved" for r in after), k
        else:
            assert not any(r.p1_yielded for r in after) and all(r.p1_status == "solved" for r in after), k


@pytest.mark.parametrize("name", ["paper-w1", "paper-w2"])
def test_problem2_failing_at_the_take_up_falls_back_to_the_local_law_around_the_new_plan(name):
    """A budgeted cold start whose Problem 2 fails at the step that takes the plan up: the
    thrust is the local law around the plan just taken up, ``U = V̄_0 + K (X̃ − Z̄_0)``, not
    the first input of Problem 2's shifted plan — that plan tracked the cold start's
    iterates. Measured before: on paper-w2 with Clarabel at 4 ms, a Problem 2 cut short at
    the take-up step applied the stale plan (its thrust 20 % of the range from the
    converged run's) and the closed-loop cost rose by 66–122 %, in about 1 run of 8."""
    from sqp_tube import model
    from sqp_tube.scenarios import get

    sc = get(name)
    cfg = sc.controller_config().replace(norm_mode="linearized", step_budget=BUDGET)
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    ctrl._cold_solver.per_step = 1
    p2, solve_from = ctrl.p2, ctrl.p2.solve_from
    seen: dict = {}

    def failing_at_take_up(*args, **kwargs):
        info = solve_from(*args, **kwargs)
        if ctrl._took_up_now:  # (every Problem 2 solve of that step: as a budget would cut them)
            z0, v0 = ctrl.p1.first_stage()
            seen.setdefault("plan", (z0.copy(), v0.copy(), p2.first_input(args[0]).copy()))
            t = p2.timing
            t.usable, t.cut_short, t.status = False, True, "time_limit"
        return info

    p2.solve_from = failing_at_take_up
    recs, _ = run_steps(ctrl, sc, 12, quiet=True)
    k = next(i for i, r in enumerate(recs) if r.p1_fallback is False and r.p2_fallback)
    rec, (z0, v0, stale) = recs[k], seen["plan"]
    assert "P2 budget" in rec.fallback_reason and recs[k - 1].p1_fallback  # (a cold step before it)
    x_err = rec.error_state
    ref = sc.path.reference(rec.t)
    p = ctrl.params
    local = np.clip(model.thrust(x_err, v0 + cfg.local_gain @ (x_err - z0), ref, p), p.tau_min, p.tau_max)
    stale_tau = np.clip(model.thrust(x_err, stale, ref, p), p.tau_min, p.tau_max)
    span = p.tau_max - p.tau_min
    assert np.max(np.abs(rec.tau - local) / span) < 1e-9
    assert np.max(np.abs(stale_tau - local) / span) > 1e-2  # (measured: 7.8 / 8.9 % of the range)


@pytest.mark.parametrize("budget", [0.001, 0.004, BUDGET])
def test_the_first_tail_reserve_is_capped_and_then_measured(budget):
    """Before the first step the tail's reserve is TAIL_SHARE of the budget, at most
    FIRST_TAIL_S; the first step's measured tail replaces it."""
    from sqp_tube.budget import FIRST_TAIL_S, SAFETY, TAIL_SHARE, StepBudget

    b = StepBudget(budget, p2_initial=1e-4)
    assert b.reserve_for_tail() == pytest.approx(min(TAIL_SHARE * budget, FIRST_TAIL_S))
    b.tail.add(3e-5)
    assert b.reserve_for_tail() == pytest.approx(SAFETY * 3e-5)
