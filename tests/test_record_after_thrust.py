"""The thrust leaves before the step's record is complete (``sqp_tube.control_base``): the
record is completed at the next call or at its first read, it is the same record either way,
and its times count its completion once."""

from __future__ import annotations

import numpy as np
import pytest

from sqp_tube import scenarios
from sqp_tube.controller import TubeMPC
from sqp_tube.params import AUVParams
from sqp_tube.plant import Plant
from sqp_tube.registry import CONTROLLERS
from sqp_tube.simulation import simulate

STEPS = 30
#: Record fields compared between a loop that reads every record and one that reads none.
FIELDS = ("t", "tube_size", "tube_size_next", "tube_distance", "tube_violation", "max_slack", "max_slack_excl0",
          "nominal_cost", "saturated", "fallback", "p1_status", "p2_status")  # fmt: skip
ARRAYS = ("tau", "error_state", "nominal_state", "nominal_plan", "nominal_inputs", "ancillary_plan", "tube_plan")


@pytest.fixture(scope="module")
def scenario():
    return scenarios.get("paper-w1").replace(duration=STEPS * 0.1)


def _tube(sc):
    return TubeMPC(sc.path, config=sc.controller_config().replace(norm_mode="linearized"), backend="osqp")


class _Spy:
    """Logs, in call order, each feedback call's return and each record's completion with its
    time (wrapping the controller's own methods on the instance)."""

    def __init__(self, ctrl) -> None:
        self.events: list[tuple[str, float]] = []
        self.spent: dict[float, float] = {}
        feedback, complete = ctrl.feedback, ctrl._complete_pending

        def logged_feedback(t, x):
            tau = feedback(t, x)
            self.events.append(("thrust", t))
            return tau

        def logged_complete():
            rec = ctrl._pending
            spent = complete()
            if rec is not None:
                self.events.append(("completed", rec.t))
                self.spent[rec.t] = spent
            return spent

        ctrl.feedback, ctrl._complete_pending = logged_feedback, logged_complete


def _run(ctrl, sc, read_each: bool, split: bool = False):
    """A closed loop of ``sc``; returns the thrusts and, with ``read_each``, a copy of every
    record read right after its step."""
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    thrusts, records = [], []
    for k in range(sc.n_steps):
        t = k * sc.dt
        tau = ctrl.feedback(t, x) if split else ctrl.step(t, x)
        thrusts.append(tau.copy())
        if split:
            ctrl.prepare(t + sc.dt)
        if read_each:
            records.append(ctrl.last)
        x = plant.step(x, tau, t, sc.dt)
    return np.array(thrusts), records


def test_the_feedback_call_returns_before_its_record_is_completed(scenario):
    """In a real-time-iteration loop (feedback, then prepare of the next instant) each record is
    completed in the prepare() after its thrust returned, never inside the feedback call; once
    completed it holds that thrust and the step's plans."""
    ctrl = _tube(scenario)
    spy = _Spy(ctrl)
    thrusts, records = _run(ctrl, scenario, read_each=True, split=True)
    times = [k * scenario.dt for k in range(STEPS)]
    assert spy.events == [e for t in times for e in (("thrust", t), ("completed", t))]
    for tau, rec in zip(thrusts, records, strict=True):
        assert np.array_equal(rec.tau, tau)
        assert rec.nominal_plan.shape == (ctrl.config.n1 + 1, 6) and np.all(np.isfinite(rec.nominal_plan))
        assert rec.ancillary_plan.shape == (ctrl.config.n2 + 1, 6) and np.all(np.isfinite(rec.ancillary_plan))


def test_a_loop_that_reads_no_record_keeps_the_same_records(scenario):
    """Records completed at the next call (no record read in the loop) equal those completed at
    their first read after each step: the same thrusts, fields and plans, and the history
    holds every one of them in order."""
    read_thrusts, read = _run(_tube(scenario), scenario, read_each=True)
    ctrl = _tube(scenario)
    thrusts, _ = _run(ctrl, scenario, read_each=False)
    assert np.allclose(thrusts, read_thrusts, rtol=0.0, atol=1e-9)
    history = ctrl.history  # (completes the last record)
    assert len(history) == STEPS
    for name in FIELDS:
        kept = history.column(name)
        expected = np.array([getattr(r, name) for r in read])
        if kept.dtype.kind == "f":
            assert np.allclose(kept, expected, rtol=0.0, atol=1e-9), name
        else:
            assert np.array_equal(kept.astype(expected.dtype), expected), name
    for name in ARRAYS:
        assert np.allclose(history.column(name), np.stack([getattr(r, name) for r in read]), rtol=0.0, atol=1e-9), name
    assert np.array_equal(ctrl.last.tau, thrusts[-1])


@pytest.mark.parametrize("split", [False, True], ids=["step", "split"])
def test_each_completion_is_counted_once_in_the_times(scenario, split):
    """``total_s`` holds the record's own completion and not the one its call ran first;
    ``thrust_s``, the call's latency, holds the one it ran first: with the completions timed
    by a spy, ``total_s = thrust_s − (the earlier record's completion, if this call ran it) +
    (preparation_s, if prepared in an earlier call) + its own completion``, step by step, and
    the history holds the completed times."""
    ctrl = _tube(scenario)
    spy = _Spy(ctrl)
    _run(ctrl, scenario, read_each=False, split=split)
    history = ctrl.history
    t, total, thrust = history.column("t"), history.column("total_s"), history.column("thrust_s")
    preparation = history.column("preparation_s")
    assert len(spy.spent) == STEPS and all(s > 0.0 for s in spy.spent.values())
    for k in range(STEPS):
        own = spy.spent[t[k]]
        earlier = spy.spent[t[k - 1]] if (k > 0 and not split) else 0.0  # (split: the prepare ran it)
        prepared_before = preparation[k] if (split and k > 0) else 0.0
        assert total[k] == pytest.approx(thrust[k] - earlier + prepared_before + own, rel=1e-9, abs=1e-12), k
        assert thrust[k] >= history.column("feedback_s")[k]


def test_a_split_simulation_computes_the_same_and_times_the_feedback_calls(scenario):
    """``simulate(split=True)`` runs feedback() and prepare() apart: the same thrusts as with
    step(), and each record's call latency is its feedback call's (shorter than its step)."""
    split = simulate(_tube(scenario), scenario, split=True)
    whole = simulate(_tube(scenario), scenario)
    assert np.allclose(split.thrust, whole.thrust, rtol=0.0, atol=1e-9)
    thrust_s = split.columns["thrust_s"][1:]
    assert np.all(thrust_s < split.columns["total_s"][1:])
    # each later step was prepared by a prepare() call of its own: its latency recorded, the
    # preparation and the record completed in it (step() prepares in the call: 0)
    prepare_call = split.columns["prepare_call_s"]
    assert prepare_call[0] == 0.0 and np.all(prepare_call[1:] > split.columns["preparation_s"][1:])
    assert np.all(whole.columns["prepare_call_s"] == 0.0)
    assert np.all(thrust_s + split.columns["preparation_s"][1:] <= split.columns["total_s"][1:] + 1e-12)
    m = split.metrics()  # (the calls' latency among the reported latencies, first step excluded)
    assert m["latency_thrust_ms"]["median"] == pytest.approx(1e3 * float(np.median(thrust_s)), rel=1e-9)
    assert m["latency_thrust_ms"]["median"] < m["latency_total_ms"]["median"]
    from sqp_tube.report import latency_table

    table = latency_table([split])
    assert "| call → thrust |" in table and "| total |" in table


def test_simulate_leaves_each_record_to_the_next_call(scenario):
    """``simulate`` reads its records one step late (``latest_record(complete=False)``): every
    record but the last is completed inside the next step's call, as in a vehicle loop that
    reads none, so that the calls' latencies (``thrust_s``) hold that work; the result's
    records are complete, in order."""
    ctrl = _tube(scenario)
    spy = _Spy(ctrl)
    inside = {"call": False}
    step = ctrl.step

    def step_in_call(t, x):
        inside["call"] = True
        try:
            return step(t, x)
        finally:
            inside["call"] = False

    ctrl.step = step_in_call
    where = []  # (the record completed, whether a step's call completed it)
    complete = ctrl._complete_pending  # (the spy's)

    def noted():
        if ctrl._pending is not None:
            where.append((round(ctrl._pending.t, 9), inside["call"]))
        return complete()

    ctrl._complete_pending = noted
    result = simulate(ctrl, scenario)
    times = [round(k * scenario.dt, 9) for k in range(STEPS)]
    assert [t for kind, t in spy.events if kind == "completed"] == pytest.approx(times, abs=1e-12)
    assert where == [(t, True) for t in times[:-1]] + [(times[-1], False)]  # (the last: after the loop)
    assert [r.t for r in result.records] == pytest.approx(list(np.arange(STEPS) * scenario.dt), abs=1e-12)
    assert all(r.nominal_plan is not None and r.tau is not None for r in result.records)
    assert np.array_equal(np.array([r.tau for r in result.records]), result.thrust)


def test_latest_record_without_completing_is_the_same_object(scenario):
    """``latest_record(complete=False)`` gives the pending record as it is (not yet complete);
    the next call completes that very object."""
    ctrl = _tube(scenario)
    x = scenario.initial_state()
    tau = ctrl.step(0.0, x)
    rec = ctrl.latest_record(complete=False)
    assert rec.nominal_plan is None and rec.tau is None  # (its completion is pending)
    ctrl.step(0.1, x)
    assert np.array_equal(rec.tau, tau) and rec.nominal_plan is not None
    assert ctrl.history.column("t")[0] == 0.0


def test_a_split_simulation_needs_a_controller_with_prepare(scenario):
    class NoPrepare:
        path, params = scenario.path, AUVParams()

    with pytest.raises(ValueError, match="split=True needs a controller with prepare"):
        simulate(NoPrepare(), scenario, split=True)


@pytest.mark.parametrize("name", ["mpc1", "lmpc"])
def test_comparison_controllers_complete_their_records_after_the_thrust(scenario, name):
    """The comparison controllers share the mechanism: a loop that reads no record keeps every
    one, each with the thrust its step returned."""
    ctrl = CONTROLLERS[name](scenario.path, AUVParams(), scenario.controller_config(), "osqp")
    thrusts, _ = _run(ctrl, scenario, read_each=False)
    history = ctrl.history
    assert len(history) == STEPS
    assert np.array_equal(history.column("tau"), thrusts)
    assert np.allclose(history.column("t"), np.arange(STEPS) * scenario.dt, rtol=0.0, atol=1e-12)
    assert np.all(history.column("thrust_s") > 0.0)


def test_the_nominal_state_read_after_a_step_is_the_next_steps(scenario):
    """The nominal state is advanced after the thrust; read right after a step it is already the
    next instant's: the ``nominal_state`` the next step's record holds, and reading it changes
    nothing the controller computes."""
    ctrl = _tube(scenario)
    plant = Plant(ctrl.params, scenario.disturbance, scenario.plant_substeps)
    x = scenario.initial_state()
    read, thrusts = [], []
    for k in range(STEPS):
        tau = ctrl.step(k * scenario.dt, x)
        read.append(ctrl.nominal_state.copy())
        thrusts.append(tau.copy())
        x = plant.step(x, tau, k * scenario.dt, scenario.dt)
    recorded = ctrl.history.column("nominal_state")
    assert np.array_equal(np.array(read[:-1]), recorded[1:])
    unread, _ = _run(_tube(scenario), scenario, read_each=False)
    assert np.allclose(np.array(thrusts), unread, rtol=0.0, atol=1e-9)


def test_reset_forgets_a_pending_record(scenario):
    """reset() drops the run with its last record, pending or not: the next run's history starts
    empty and holds only its own records."""
    ctrl = _tube(scenario)
    x = scenario.initial_state()
    ctrl.step(0.0, x)
    ctrl.step(0.1, x)
    ctrl.reset()
    assert len(ctrl.history) == 0 and ctrl.last.t == 0.0 and ctrl.last.tau is None
    ctrl.step(0.0, x)
    assert len(ctrl.history) == 1 and ctrl.last.t == 0.0


def test_the_budget_checks_take_a_steps_longer_call():
    """``budget_misses`` compares each step's longer call with the budget: the feedback call's
    latency (``thrust_s``) or, with the phases split, its ``prepare()`` call's, not the step's
    work (``total_s``), which may hold a record's completion run after the call."""
    from types import SimpleNamespace

    from sqp_tube.benchmarks import common
    from sqp_tube.records import StepRecord

    ms = 1e-3
    zeros = np.zeros(3)
    columns = {name: zeros for name in ("preparation_s", "feedback_s", "p1_preparation_s", "p2_preparation_s",
                                        "p1_feedback_s", "p2_feedback_s", "p1_qp_wall_s", "p2_qp_wall_s",
                                        "p1_qp_solver_s", "p2_qp_solver_s", "qp_update_s")}  # fmt: skip
    columns.update(
        total_s=np.array([1.3, 0.6, 0.5]) * ms, thrust_s=np.array([0.5, 0.6, 0.5]) * ms,
        prepare_call_s=np.array([0.0, 1.5, 0.4]) * ms, cut_short=np.zeros(3, dtype=bool),
    )  # fmt: skip
    res = SimpleNamespace(columns=columns, records=[StepRecord() for _ in range(3)])
    out = common.budget_misses(1.0 * ms, [res])
    assert out["budget_misses"] == 1 and out["budget_misses_beyond_allowance"] == 1
    assert out["budget_max_step_ms"] == pytest.approx(1.5)
    assert [m["step"] for m in out["budget_beyond_allowance"]] == [1]


def test_a_call_that_raised_leaves_no_completion_time_to_the_next(scenario):
    """A call that completes the record before it and then rejects its input (raise mode)
    counts that completion nowhere: the next call's record holds its own time only,
    ``total_s = thrust_s + its own completion``."""
    ctrl = _tube(scenario)
    spy = _Spy(ctrl)
    x = scenario.initial_state()
    ctrl.step(0.0, x)
    with pytest.raises(ValueError, match="x must be finite"):
        ctrl.step(0.1, np.full(6, np.nan))  # (completes the record of t = 0 first)
    ctrl.step(0.1, x)
    rec = ctrl.last
    assert spy.spent[0.0] > 0.0
    assert rec.total_s == pytest.approx(rec.thrust_s + spy.spent[0.1], rel=1e-9, abs=1e-12)
