"""The soak's budget misses and fallbacks leave the traced windows out and count them apart."""

from __future__ import annotations

from collections import Counter

import numpy as np

from sqp_tube.benchmarks.soak import WINDOWS, analyse, trace_windows


def _data(steps: int, budget: float) -> dict:
    """A soak's arrays: every step at half the budget, except inside the traced windows, where
    every 4th step is 3x the budget and falls back; one untraced step beyond the allowance."""
    total = np.full(steps, 0.5 * budget)
    traced = np.zeros(steps, dtype=bool)
    for a, b in trace_windows(steps):
        traced[a:b] = True
    slow = traced & (np.arange(steps) % 4 == 0)
    total[slow] = 3.0 * budget
    total[7] = 2.0 * budget  # (untraced, beyond budget + 0.2 ms)
    fallback = slow.copy()
    fallback[7] = True
    return {
        "checkpoints": {"rss_mib": np.full(10, 100.0), "gc_objects": np.full(10, 1000)},
        "traced": [],
        "total": total,
        "feedback": 0.2 * total,
        "preparation": 0.5 * total,
        "window_cpu": [{"others_cores": 0.0}] * WINDOWS,
        "traced_step": traced,
        "fallback": fallback,
        "fallback_reasons": [Counter() for _ in range(WINDOWS + 1)],
        "miss_reasons": {},
        "cost": np.zeros(steps),
        "sim_time_s": steps * 0.1,
        "cpu": 0.9 * total,
    }


def test_traced_steps_are_not_the_controllers_misses_or_fallbacks():
    steps, budget = 400, 0.002
    data = _data(steps, budget)
    res = analyse(data, steps, 0.1, budget)
    b = res["budget"]
    traced = data["traced_step"]
    slow_traced = int(np.sum(traced & (np.arange(steps) % 4 == 0)))
    assert b["traced_steps"] == int(traced.sum()) == 80
    assert b["traced_misses"] == b["traced_misses_beyond_allowance"] == slow_traced == 20
    # the untraced steps: the one step at 2x the budget, nothing else
    assert b["misses"] == b["misses_beyond_allowance"] == 1
    assert [m["step"] for m in b["beyond_allowance"]] == [7]
    assert b["max_ms"] == 2.0 * budget * 1e3
    assert b["cpu_max_ms"] == 0.9 * 2.0 * budget * 1e3 and b["cpu_beyond_allowance"] == 1
    assert res["fallbacks"] == 1 and res["first_fallback_step"] == 7
    assert res["traced_fallbacks"] == slow_traced


def test_an_untraced_soak_counts_every_step():
    steps, budget = 200, 0.002
    data = _data(steps, budget)
    data["traced_step"][:] = False
    res = analyse(data, steps, 0.1, budget)
    b = res["budget"]
    assert b["traced_steps"] == b["traced_misses"] == res["traced_fallbacks"] == 0
    n_slow = int(np.sum(data["total"] > budget))
    assert b["misses"] == n_slow and res["fallbacks"] == int(np.sum(data["fallback"]))


def test_the_report_gives_the_traced_windows_counts_in_a_sentence_of_their_own():
    from sqp_tube.benchmarks.soak import _traced_counts

    steps, budget = 400, 0.002
    res = analyse(_data(steps, budget), steps, 0.1, budget)
    text = _traced_counts(res)
    assert "(80 steps)" in text and "20 over the budget, 20 beyond +0.2 ms, 20 fallbacks" in text
    # untraced runs and runs without a budget that had no traced fallback: nothing to add
    assert _traced_counts({"budget": None, "traced_fallbacks": 0}) == ""
    assert _traced_counts({"budget": {"traced_steps": 0}, "traced_fallbacks": 0}) == ""


def test_a_split_soak_times_each_step_by_its_longer_call(monkeypatch):
    """``bench soak --split``: feedback(t, x), then prepare(t + δ); a step's time is the longer
    of its feedback call and the prepare() call that prepared it (each call has the budget to
    itself), as the controller's own records give them."""
    from sqp_tube.benchmarks import soak as soak_mod
    from sqp_tube.benchmarks.common import BenchmarkSpec

    built = []
    build = BenchmarkSpec.build_controller

    def keep(self, sc, params=None):
        ctrl = build(self, sc, params)
        built.append(ctrl)
        return ctrl

    monkeypatch.setattr(BenchmarkSpec, "build_controller", keep)
    spec = BenchmarkSpec(scenario="paper-w1", backend="osqp", step_budget=0.05, initialize=True, split=True)
    steps = 100
    data = soak_mod.soak(spec, steps, 5, trace=False, quiet=True)
    ctrl = built[-1]
    thrust, prepare = ctrl.history.column("thrust_s"), ctrl.history.column("prepare_call_s")
    assert thrust.shape == (steps,)
    assert prepare[0] == 0.0 and np.all(prepare[1:] > 0.0)  # (step 0 was prepared by initialize())
    np.testing.assert_array_equal(data["total"], np.maximum(thrust, prepare))
    # a plain soak: the step() calls, no prepare() call of their own
    plain = soak_mod.soak(BenchmarkSpec(scenario="paper-w1", backend="osqp", step_budget=0.05), steps, 5, False, True)
    assert np.all(built[-1].history.column("prepare_call_s") == 0.0)
    np.testing.assert_array_equal(plain["total"], built[-1].history.column("thrust_s"))


def test_the_report_names_the_first_fallback_only_where_there_was_one():
    from sqp_tube.benchmarks.soak import _markdown

    steps, budget = 400, 0.002
    data = _data(steps, budget)
    data["traced_step"][:] = False
    data["fallback"][:] = False
    res = analyse(data, steps, 0.1, budget)
    payload = {
        "result": res, "steps": steps, "simulated_time_s": 40.0, "backend": "osqp", "what_is_simulated": "x",
        "scenario": {"name": "paper-w1"}, "wall_time_s": 1.0, "tracemalloc": False, "environment": {},
        "load_after": {},
    }  # fmt: skip
    res["retained_sites"] = []
    line = next(li for li in _markdown(payload).splitlines() if li.startswith("All untraced"))
    assert "fallbacks 0;" in line and "None" not in line
