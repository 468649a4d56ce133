"""``sqp-tube bench …`` smoke tests with tiny sizes, and the benchmark helpers' values."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import HAS_MPL

from sqp_tube import cli
from sqp_tube.benchmarks import common

TINY = ["--prime-steps", "0", "--quiet", "--repeats", "1"]
LATENCY_TINY = [*TINY, "--fresh", "0"]  # (the fresh-process first steps: their own test)


def _bench(*args: str) -> int:
    return cli.main(["bench", *args])


def _load(path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def _ordered(p: dict) -> bool:
    keys = ("median", "p90", "p99", "p99.9", "max")
    return all(p[a] <= p[b] + 1e-12 for a, b in zip(keys[:-1], keys[1:], strict=True))


def test_latency_writes_json_markdown_plots(tmp_path):
    out = tmp_path / "lat"
    assert _bench("latency", "--backend", "osqp", "--steps", "6", "--out", str(out), *LATENCY_TINY) == 0
    data = _load(out / "latency.json")
    (run,) = data["runs"]
    assert run["steps_timed"] == 5 and run["warmup_excluded_per_run"] == 1
    lat = run["latency_ms"]
    assert _ordered(lat["total"]) and lat["total"]["n"] == 5
    assert lat["qp"]["max"] <= lat["total"]["max"] + 1e-9  # time in the QP is part of the step
    # (every timed QP may be the Riccati solve's, none the back-end's: the share is then 1;
    # counted as the solver's, those solves leave a share below it)
    assert 0.0 < run["python_share"] <= 1.0 and 0.0 < run["python_share_lq_as_solver"] < 1.0
    assert {t["target"] for t in data["targets"]} == set(common.TARGETS)
    assert data["environment"]["load"]["cpu_count"] >= 1
    assert data["environment"]["blas_threads_limit"] in (None, 1)
    md = (out / "latency.md").read_text(encoding="utf-8")
    assert "## Targets" in md and "our Python" in md
    if HAS_MPL:
        assert (out / "latency.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / "latency_phases_osqp_linearized.png").is_file()


def test_latency_lists_each_step_beyond_the_budget_with_its_phases(tmp_path, monkeypatch):
    """With a budget no step meets (20 µs; the controller's refusal of it switched off), the
    latency benchmark lists the steps beyond the budget + 0.2 ms (up to MISSES_LISTED), each
    with its phases, its QPs' times and the part furthest over its median, in the JSON and
    in the Markdown."""
    import sqp_tube.controller

    monkeypatch.setattr(sqp_tube.controller, "TAIL_FLOOR_S", -1.0)
    out = tmp_path / "lat"
    assert _bench("latency", "--backend", "osqp", "--steps", "6", "--step-budget", "0.00002", "--out", str(out),
                  "--no-plot", *LATENCY_TINY) == 0  # fmt: skip
    (run,) = _load(out / "latency.json")["runs"]
    listed = run["budget_beyond_allowance"]
    assert 0 < len(listed) == min(run["budget_misses_beyond_allowance"], common.MISSES_LISTED)
    for m in listed:
        assert m["ms"] > 0.02 + 1e3 * common.BUDGET_ALLOWANCE_S
        assert m["p1_qp_ms"] + m["p2_qp_ms"] <= m["ms"] + 1e-9 and m["preparation_ms"] >= 0.0
        assert m["slowest_part"] in ("P1 QP", "P2 QP", "outside the QPs") and 0 <= m["step"] < 6
        # the step's own CPU time (measured around it) and the rest, time not running
        assert 0.0 < m["cpu_ms"] and m["cpu_ms"] + m["not_running_ms"] >= m["ms"] - 1e-9
        assert m["involuntary_switches"] >= 0 and m["cause"] in common.MISS_CAUSES
    # every step's own CPU time, over the run's 6 steps (its max covers the listed steps')
    assert run["budget_cpu_max_ms"] >= max(m["cpu_ms"] for m in listed)
    assert 0 <= run["budget_cpu_beyond_allowance"] <= 6
    md = (out / "latency.md").read_text(encoding="utf-8")
    assert "### Steps beyond the budget + 0.2 ms" in md and "slowest part, ms over its median" in md
    assert "own CPU time: max ms" in md and "not running ms" in md


def test_latency_times_the_first_step_of_fresh_processes(tmp_path):
    """``--fresh 2``: each back-end's first step in two fresh processes (import,
    construction, ``initialize()``, one step under the budget), as the record times it:
    positive, within the call's own wall time around it, the budget's table counts the
    steps over it; the Markdown has the table."""
    out = tmp_path / "lat"
    assert _bench("latency", "--backend", "osqp", "--steps", "4", "--step-budget", "0.05", "--initialize",
                  "--fresh", "2", "--out", str(out), "--no-plot", *TINY) == 0  # fmt: skip
    (run,) = _load(out / "latency.json")["runs"]
    fresh = run["fresh_first_step"]
    assert fresh["processes"] == 2 and len(fresh["first_step_ms"]) == 2
    assert all(0.0 < ms for ms in fresh["first_step_ms"])
    assert fresh["first_step_ms_max"] == max(fresh["first_step_ms"])
    assert fresh["import_s"] > 0.0 and fresh["construct_s"] > 0.0 and fresh["initialize_s"] > 0.0
    assert fresh["fallbacks"] == 0  # (50 ms: the first step after initialize() fits)
    md = (out / "latency.md").read_text(encoding="utf-8")
    assert "## The first step of a fresh process" in md and "| osqp (linearized) budget 50 ms initialize() | 2 |" in md


def test_a_fresh_process_measures_its_own_first_call():
    """One fresh process: the record's step time is inside the call's wall time around it."""
    from sqp_tube.benchmarks import first_step

    (m,) = first_step.fresh_first_steps(common.BenchmarkSpec(backend="osqp"), 1)
    assert 0.0 < m["first_step_s"] <= m["call_s"] and not m["cut_short"]
    with pytest.raises(common.BenchError, match="--fresh must be a positive integer"):
        first_step.fresh_first_steps(common.BenchmarkSpec(backend="osqp"), 0)


def test_latency_cold_start_option_reaches_the_controller(tmp_path):
    """``--cold-start schedule`` reaches the controller's configuration (the default is
    ``converge``) and is named in the run's label and record."""
    spec = common.BenchmarkSpec(scenario="paper-w1", backend="osqp", cold_start="schedule")
    sc = spec.build_scenario()
    assert spec.build_config(sc).cold_start == "schedule" and spec.label.endswith("cold start schedule")
    assert common.BenchmarkSpec(scenario="paper-w1", backend="osqp").build_config(sc).cold_start == "converge"
    out = tmp_path / "lat"
    assert _bench("latency", "--backend", "osqp", "--steps", "4", "--cold-start", "schedule", "--out", str(out),
                  "--no-plot", *LATENCY_TINY) == 0  # fmt: skip
    (run,) = _load(out / "latency.json")["runs"]
    assert run["cold_start"] == "schedule" and "cold start schedule" in run["label"]


def test_latency_paced_calls_each_step_at_its_sampling_instant(tmp_path):
    """``--paced`` reaches the closed loop: a run of 4 steps at δ = 0.1 s takes at least the
    3 periods between its steps (back-to-back it takes a fraction of one), it is named in the
    label, the record and the notes, and the controller computes the same thrusts."""
    import time

    out = tmp_path / "lat"
    t0 = time.perf_counter()
    assert _bench("latency", "--backend", "osqp", "--steps", "4", "--paced", "--out", str(out), "--no-plot",
                  *LATENCY_TINY) == 0  # fmt: skip
    assert time.perf_counter() - t0 >= 0.3
    data = _load(out / "latency.json")
    (run,) = data["runs"]
    assert run["paced"] is True and run["label"].endswith(" paced") and data["settings"]["paced"] is True
    assert "Paced: each step called at its sampling instant" in data["notes"]
    spec = common.BenchmarkSpec(scenario="paper-w1", backend="osqp", steps=4)
    paced = common.run_closed_loop(common.BenchmarkSpec(scenario="paper-w1", backend="osqp", steps=4, paced=True),
                                   prime_steps=0)[0]  # fmt: skip
    back_to_back = common.run_closed_loop(spec, prime_steps=0)[0]
    assert np.allclose(paced.thrust, back_to_back.thrust, rtol=0.0, atol=1e-9)
    assert not common.summarize_runs(spec, [back_to_back], 1)["paced"]


def test_latency_split_runs_the_phases_apart(tmp_path):
    """``--split`` reaches the closed loop: named in the label, the record and the notes; the
    phase table has the calls' latency, which with the phases apart is the feedback call's
    (shorter than the step); the controller computes the same thrusts."""
    out = tmp_path / "lat"
    assert _bench("latency", "--backend", "osqp", "--steps", "6", "--split", "--out", str(out), "--no-plot",
                  *LATENCY_TINY) == 0  # fmt: skip
    data = _load(out / "latency.json")
    (run,) = data["runs"]
    assert run["split"] is True and run["label"].endswith(" split") and data["settings"]["split"] is True
    assert "Split: feedback(t, x) at the measurement" in data["notes"]
    lat = run["latency_ms"]
    assert lat["thrust"]["median"] < lat["total"]["median"]
    assert "the call's latency (entry → thrust returned)" in (out / "latency.md").read_text(encoding="utf-8")
    spec = common.BenchmarkSpec(scenario="paper-w1", backend="osqp", steps=6)
    split = common.run_closed_loop(common.BenchmarkSpec(scenario="paper-w1", backend="osqp", steps=6, split=True),
                                   prime_steps=0)[0]  # fmt: skip
    assert np.allclose(split.thrust, common.run_closed_loop(spec, prime_steps=0)[0].thrust, rtol=0.0, atol=1e-9)


def test_latency_p2_qp_start_option_reaches_the_controller(tmp_path):
    """``--p2-qp-start shifted`` reaches the controller's configuration (the default is
    ``solver``), is named in the run's label and record, and Problem 2 then needs more ADMM
    iterations on OSQP (it is warm-started from the shifted solution on every step) — with
    ``--p2-backend``, which gives every Problem 2 QP to the back-end (named in the label and
    record; without it the Riccati solve takes nearly all)."""
    spec = common.BenchmarkSpec(scenario="paper-w1", backend="osqp", p2_qp_start="shifted")
    sc = spec.build_scenario()
    assert spec.build_config(sc).p2_qp_start == "shifted" and spec.label.endswith("P2 start shifted")
    assert common.BenchmarkSpec(scenario="paper-w1", backend="osqp").build_config(sc).p2_qp_start == "solver"
    runs = {}
    for start in ("shifted", "solver"):
        out = tmp_path / start
        assert _bench("latency", "--backend", "osqp", "--steps", "30", "--p2-qp-start", start, "--p2-backend",
                      "--out", str(out), "--no-plot", *LATENCY_TINY) == 0  # fmt: skip
        (runs[start],) = _load(out / "latency.json")["runs"]
        assert runs[start]["p2_qp_start"] == start and runs[start]["p2_lq_solve"] is False
        assert runs[start]["qp_iterations"]["p2_lq"] == 0 and "P2 back-end only" in runs[start]["label"]
    assert "P2 start shifted" in runs["shifted"]["label"] and "P2 start" not in runs["solver"]["label"]
    assert runs["solver"]["qp_iterations"]["p2_median"] < runs["shifted"]["qp_iterations"]["p2_median"]
    out = tmp_path / "riccati"
    assert _bench("latency", "--backend", "osqp", "--steps", "30", "--out", str(out), "--no-plot", *LATENCY_TINY) == 0
    (run,) = _load(out / "latency.json")["runs"]
    assert run["p2_lq_solve"] is True and run["qp_iterations"]["p2_lq"] >= 25 and "P2 back-end" not in run["label"]


def test_backends_ranks_runs_and_includes_soc(tmp_path):
    out = tmp_path / "be"
    assert _bench("backends", "--backends", "osqp,clarabel", "--steps", "4", "--no-plot", "--out", str(out), *TINY) == 0
    data = _load(out / "backends.json")
    labels = [(r["backend"], r["norm_mode"]) for r in data["ranked"]]
    assert sorted(labels) == [("clarabel", "linearized"), ("clarabel", "soc"), ("osqp", "linearized")]
    keys = [(r["fallbacks"] > 0, r["latency_ms"]["total"]["median"]) for r in data["ranked"]]
    assert keys == sorted(keys)
    assert "rank" in (out / "backends.md").read_text(encoding="utf-8")


def test_horizon_reports_growth(tmp_path):
    out = tmp_path / "hz"
    assert _bench("horizon", "--backends", "osqp", "--horizons", "3,5", "--steps", "4", "--out", str(out), *TINY) == 0
    data = _load(out / "horizon.json")
    assert [r["n1"] for r in data["runs"]] == [3, 5]
    g = data["growth"]["osqp"]["median"]
    med = [r["latency_ms"]["total"]["median"] for r in data["runs"]]
    assert g["slope_ms_per_stage"] == pytest.approx((med[1] - med[0]) / 2.0)


@pytest.mark.slow
def test_soak_reports_memory_and_drift(tmp_path):
    out = tmp_path / "soak"
    assert (
        _bench(
            "soak",
            "--backend",
            "osqp",
            "--steps",
            "120",
            "--checkpoints",
            "10",
            "--no-plot",
            "--out",
            str(out),
            "--quiet",
        )
        == 0
    )
    data = _load(out / "soak.json")
    res = data["result"]
    assert data["steps"] == 120 and data["simulated_time_s"] == pytest.approx(12.0)
    assert [[w["start"], w["stop"]] for w in res["memory"]["traced_windows"]] == [[12, 24], [96, 108]]
    assert res["memory"]["rss_first10_mib"] > 0.0
    assert len(res["windows"]) == 10 and _ordered(res["latency"]["first10_ms"])
    assert isinstance(res["memory"]["no_growth"], bool) and isinstance(res["latency"]["no_drift"], bool)
    # drift is one-sided: a run that ends faster than it began has not drifted
    lat = res["latency"]
    assert lat["no_drift"] == (lat["median_ratio_last_over_first"] <= 1.0 + lat["threshold_median_drift"])


def test_soak_reports_each_budget_miss_with_the_machine_load(tmp_path, monkeypatch):
    """A budget no step can meet (20 µs; the controller refuses it at construction, which is
    switched off here): the steps beyond it (+ the 0.2 ms allowance) are listed, each with
    the CPU other programs used during its block of steps and its phases."""
    import sqp_tube.controller
    from sqp_tube.benchmarks.soak import CAUSES, LOAD_BLOCK

    monkeypatch.setattr(sqp_tube.controller, "TAIL_FLOOR_S", -1.0)

    out = tmp_path / "soak"
    args = ("--backend", "osqp", "--steps", "250", "--checkpoints", "5", "--no-tracemalloc", "--no-plot")
    probe = ("--stall-probe", "0.05")
    assert _bench("soak", *args, *probe, "--step-budget", "0.00002", "--out", str(out), "--quiet") == 0
    data = _load(out / "soak.json")
    budget = data["result"]["budget"]
    assert budget["misses"] == 250 and budget["misses_beyond_allowance"] > 0
    assert len(budget["beyond_allowance"]) == min(budget["misses_beyond_allowance"], 200)
    assert budget["load_block_steps"] == LOAD_BLOCK
    for miss in budget["beyond_allowance"]:
        assert miss["others_cores"] is None or miss["others_cores"] >= 0.0
        assert miss["ms"] >= miss["feedback_ms"] >= 0.0 and miss["fallback_reason"]
        assert miss["involuntary_switches"] >= 0 and miss["page_faults"] >= 0 and miss["qp_overrun_ms"] >= 0.0
        assert miss["cause"] in CAUSES and miss["slowest_part"] in budget["part_medians_ms"]
        # the thread's CPU time around the step covers the step's work (a step of 20 µs's
        # budget runs ~1 ms of it), and with the time not running makes up the wall time
        assert 0.0 < miss["cpu_ms"] and miss["not_running_ms"] >= 0.0
        assert miss["cpu_ms"] + miss["not_running_ms"] >= miss["ms"] - 1e-9
        # how fast the CPU ran: the step's fixed-size work and the probe after it, × their medians
        assert miss["probe_ratio"] > 0.0
        assert miss["fixed_work_ratio"] is None or miss["fixed_work_ratio"] > 0.0
        if miss["cause"] == "slow CPU":
            assert max(miss["fixed_work_ratio"] or 0.0, miss["probe_ratio"]) >= 2.0
        if miss["cause"] == "not running":  # (only where the work fitted the budget + allowance)
            assert miss["cpu_ms"] <= 1e3 * (budget["step_budget_s"] + budget["allowance_s"])
    assert sum(budget["causes"].values()) == budget["misses_beyond_allowance"]
    for probe_run in data["machine_stalls"].values():  # before and after the run
        assert 0.04 < probe_run["seconds"] < 1.0 and probe_run["gaps_over_threshold"] >= probe_run["gaps_over_1ms"]
        share = probe_run["gap_cpu_share"]
        assert (share is None) == (probe_run["gaps_over_threshold"] == 0) and (share is None or 0.0 <= share <= 1.0)
    md = (out / "soak.md").read_text(encoding="utf-8")
    assert "Steps beyond the budget" in md and "others' CPU (cores)" in md and "Causes" in md


def test_soak_names_the_cause_of_each_budget_miss():
    """Measured inside the step: a context switch is a preemption; a step whose own CPU time
    fitted the budget + allowance was not running for the rest; a QP that ended more than
    0.1 ms past its limit (checked every few µs) stalled; otherwise the part of the step that
    took the extra time decides."""
    from sqp_tube.benchmarks.common import miss_cause as _cause

    assert _cause(1, 0.0, "P2 QP") == "preempted"
    assert _cause(0, 0.5e-3, "P2 QP") == "stalled in a QP"
    # the thread's CPU time within the budget + allowance: its work fitted, it was not running
    assert _cause(0, 0.5e-3, "P2 QP", cpu_s=1.9e-3, limit_s=2.2e-3) == "not running"
    assert _cause(0, 0.5e-3, "P2 QP", cpu_s=2.5e-3, limit_s=2.2e-3) == "stalled in a QP"
    assert _cause(1, 0.0, "P2 QP", cpu_s=1.0e-3, limit_s=2.2e-3) == "preempted"
    assert _cause(0, 0.05e-3, "outside the QPs") == "slow outside the QPs"
    assert _cause(0, 0.05e-3, "P1 QP") == "QP within its limit"
    # own CPU beyond the allowance with the fixed-size work at ≥ 2× its median: the CPU was slow
    assert _cause(0, 0.5e-3, "outside the QPs", cpu_s=2.5e-3, limit_s=2.2e-3, fixed_ratio=3.1) == "slow CPU"
    assert _cause(0, 0.0, "outside the QPs", cpu_s=2.5e-3, limit_s=2.2e-3, fixed_ratio=1.2) == "slow outside the QPs"
    assert _cause(1, 0.0, "outside the QPs", cpu_s=2.5e-3, limit_s=2.2e-3, fixed_ratio=3.1) == "preempted"
    # ... or with the CPU probe after the step at ≥ 2× its median
    slow = _cause(0, 0.0, "outside the QPs", cpu_s=2.5e-3, limit_s=2.2e-3, fixed_ratio=1.2, probe_ratio=2.5)
    assert slow == "slow CPU"


def test_the_cpu_probe_times_a_fixed_piece_of_work():
    from sqp_tube.benchmarks.common import cpu_probe

    times = [cpu_probe() for _ in range(50)]
    assert all(0.0 < t < 0.05 for t in times)  # microseconds of work (generous for a busy machine)


def test_the_fixed_work_ratio_is_against_the_steps_that_prepared_problem_2():
    from sqp_tube.benchmarks.common import fixed_work_ratio

    prep = np.array([0.0, 0.0, 1e-4, 1e-4, 1e-4, 4e-4])  # (no Problem 2 in the cold start's steps)
    assert fixed_work_ratio(prep, 5) == pytest.approx(4.0)
    assert fixed_work_ratio(prep, 2) == pytest.approx(1.0)
    assert fixed_work_ratio(prep, 0) is None


def test_unknown_backend_is_a_usage_error(tmp_path, capsys):
    assert _bench("latency", "--backend", "nosuch", "--out", str(tmp_path), "--quiet") == 2
    assert "available" in capsys.readouterr().err


def test_timing_breakdown_and_targets():
    cols = {name: np.array([2e-3, 4e-3]) for name in ("total_s", "preparation_s", "feedback_s")}
    cols.update(
        {
            f"p{i}_{k}_s": np.array([5e-4, 1e-3])
            for i in (1, 2)
            for k in ("preparation", "feedback", "qp_wall", "qp_solver")
        }
    )
    t = common.timing_columns(cols)
    np.testing.assert_allclose(t["qp"], [1e-3, 2e-3])
    np.testing.assert_allclose(t["python"], [1e-3, 2e-3])  # (records without qp_update_s)
    cols["qp_update_s"] = np.array([2e-4, 5e-4])
    t = common.timing_columns(cols)
    np.testing.assert_allclose(t["qp_update"], [2e-4, 5e-4])
    np.testing.assert_allclose(t["python"], [8e-4, 1.5e-3])
    np.testing.assert_allclose(t["python_with_update"], [1e-3, 2e-3])
    np.testing.assert_allclose(t["feedback_python"], [1.5e-3, 3e-3])
    p = common.percentiles_ms([1e-3, 2e-3, 3e-3])
    assert p["median"] == pytest.approx(2.0) and p["max"] == pytest.approx(3.0) and p["n"] == 3

    def run(backend, median, fallbacks=0):
        lat = {"median": median, "p99": 2 * median}
        return {
            "label": backend,
            "backend": backend,
            "norm_mode": "linearized",
            "fallbacks": fallbacks,
            "latency_ms": {"total": lat, "feedback": {"median": median / 2, "p99": median}},
            "python_share": 0.4,
        }

    targets = {t["target"]: t for t in common.evaluate_targets([run("osqp", 0.4, 1), run("clarabel", 0.8)])}
    assert targets["fastest_step_median_ms"]["run"] == "clarabel"  # OSQP had a fallback
    assert targets["fastest_step_median_ms"]["met"] is False
    assert targets["osqp_step_median_ms"]["value"] == pytest.approx(0.4) and targets["osqp_step_median_ms"]["met"]


def test_bench_defaults_are_the_librarys_norm_mode(tmp_path):
    from sqp_tube import TubeMPC, paths
    from sqp_tube.controller import DEFAULT_BACKEND

    library = TubeMPC(paths.Sinusoid()).config.norm_mode  # what a user gets by default
    out = tmp_path / "lat"
    assert _bench("latency", "--steps", "3", "--no-plot", "--out", str(out), *LATENCY_TINY) == 0
    (run,) = _load(out / "latency.json")["runs"]
    assert (run["backend"], run["norm_mode"]) == (DEFAULT_BACKEND, library)
    assert run["controller_backend"] == TubeMPC(paths.Sinusoid()).backend_name
    assert common.BenchmarkSpec(backend="osqp").norm_mode == "linearized"  # auto on a back-end without cones
    assert _bench(
        "latency", "--norm-mode", "auto", "--backend", "osqp", "--steps", "3", "--out", str(out), *LATENCY_TINY
    ) == 0
    assert _load(out / "latency.json")["runs"][0]["norm_mode"] == "linearized"


def test_blas_threads_limit_applies_with_threadpoolctl(tmp_path):
    pytest.importorskip("threadpoolctl")
    out = tmp_path / "lat"
    assert _bench("latency", "--backend", "osqp", "--steps", "3", "--no-plot", "--out", str(out), *LATENCY_TINY) == 0
    env = _load(out / "latency.json")["environment"]
    assert env["blas_threads_limit"] == 1


def test_parse_settings_takes_literals_booleans_and_names():
    """The benchmarks' ``--set`` values (``bench/admm_settings.py``, ``bench/clarabel_settings.py``)."""
    from sqp_tube.benchmarks.common import parse_settings

    got = parse_settings("alpha=1.4, max_iter=25,polishing=true,warm_starting=False,direct_solve_method=faer,tol=1e-7")
    assert got == {
        "alpha": 1.4, "max_iter": 25, "polishing": True, "warm_starting": False, "direct_solve_method": "faer",
        "tol": 1e-7,
    }  # fmt: skip
    assert type(got["max_iter"]) is int and type(got["polishing"]) is bool
    with pytest.raises(SystemExit, match=r"--set: expected NAME=VALUE.*'rho'"):
        parse_settings("alpha=1.4,rho")
