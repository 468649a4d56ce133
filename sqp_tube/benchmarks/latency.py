"""``sqp-tube bench latency``: the controller's step time as a distribution.

Closed-loop, warm-started runs of the tube MPC (:func:`sqp_tube.simulation.simulate`:
the plant runs as usual) on one scenario, for one or more back-ends. Per step:
the whole controller step (P1 + P2), split into preparation and feedback, into
Problem 1 and Problem 2, and into time inside the QP back-end against our
Python (see :mod:`sqp_tube.benchmarks.common`). Warm-up: an untimed priming
run, then the first ``warmup`` steps of every timed run (the cold start) are
excluded. Then, with ``--fresh N`` (default 3), the first step of N fresh processes
per back-end (:mod:`sqp_tube.benchmarks.first_step`: the first step a vehicle's process
makes, without the priming run's warm code paths). Writes ``latency.json``,
``latency.md``, ``latency.png`` (histogram and CDF) and ``latency_phases_<backend>.png``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path as FilePath
from typing import TYPE_CHECKING, Any

from sqp_tube.benchmarks import common, first_step, plots, tables
from sqp_tube.benchmarks.common import BenchError, BenchmarkSpec

if TYPE_CHECKING:
    from sqp_tube.simulation import SimResult

__all__ = ["measure", "run", "safe_name", "summarize_spec"]


def safe_name(name: str) -> str:
    """A file-name fragment for a back-end name (``qpsolvers:daqp`` → ``qpsolvers-daqp``)."""
    return name.replace(":", "-").replace("/", "-").replace("+", "-").replace(" ", "_")


def check_backends(names: Sequence[str]) -> list[str]:
    """``names`` if every one is available (:func:`solvers.available`), else BenchError."""
    import solvers

    valid = solvers.available()
    for name in names:
        if name not in valid:
            raise BenchError(f"unknown or unavailable QP back-end {name!r}; available: {', '.join(valid)}")
    return list(names)


def measure(
    specs: Sequence[BenchmarkSpec],
    repeats: int,
    warmup: int,
    prime_steps: int,
    quiet: bool = False,
    wait_idle: float = 0.0,
):
    """Run every spec; returns ``(summaries, timings)`` (timings: pooled arrays per spec).

    With ``wait_idle > 0`` each spec first waits (up to that many seconds) for the
    machine to be idle (:func:`~sqp_tube.benchmarks.common.wait_for_idle`).
    """
    summaries, timings = [], []
    for spec in specs:
        idle = common.wait_for_idle(wait_idle) if wait_idle > 0 else None
        if not quiet:
            print(f"bench: {spec.scenario} / {spec.label}: {repeats} run(s)", flush=True)
        results = common.run_closed_loop(spec, repeats=repeats, prime_steps=prime_steps)
        summary, timing = summarize_spec(spec, results, warmup, idle)
        summaries.append(summary)
        timings.append(timing)
    return summaries, timings


def summarize_spec(
    spec: BenchmarkSpec, results: Sequence[SimResult], warmup: int, idle: Any = None
) -> tuple[dict, dict]:
    """``(summary, pooled timing)`` of the runs ``results`` of ``spec`` (``idle``: what
    waiting for an idle machine found), with a warning where other programs used the CPU."""
    summary = common.summarize_runs(spec, results, warmup)
    summary["wait_idle"] = idle
    others = summary["others_cores_max"]
    if others is not None and others > 0.3:
        common.print_warning(
            f"{spec.label}: other programs used {others:.2f} cores during the run; "
            "its latency figures are inflated (re-run on an idle machine, or use --wait-idle)"
        )
    return summary, common.pooled_timing(results, warmup)


def report(payload: dict, timings, out: FilePath, plot: bool) -> list[FilePath]:
    """Write JSON, Markdown and figures; returns the files written."""
    runs = payload["runs"]
    files = [common.write_json(out / "latency.json", payload)]
    md = [
        f"# Controller latency — scenario `{payload['scenario']['name']}`",
        "",
        f"{payload['notes']}",
        "",
        "## Step time (P1 + P2)",
        "",
        tables.latency_table(runs),
        "",
    ]
    fresh = tables.fresh_first_step_table(runs)
    if fresh is not None:
        md += [
            "## The first step of a fresh process",
            "",
            "Each process: import, construction, `initialize()` where the run has it, one `step()` at the "
            "scenario's initial state — the first step a vehicle's process makes (the runs above follow a "
            "priming run in their process). The first step is the record's `thrust_s`.",
            "",
            fresh,
            "",
        ]
    if any(r.get("step_budget_s") is not None for r in runs):
        md += ["## Step budget", "", tables.budget_table(runs), ""]
        misses = tables.budget_miss_table(runs)
        if misses is not None:
            md += ["### Steps beyond the budget + 0.2 ms", "", misses, "", tables.cause_legend(runs), ""]
    for r in runs:
        md += [f"## Phases — {r['label']}", "", tables.phase_table(r), ""]
        md += [
            f"Python share of the step: {100 * r['python_share']:.0f} % (sum over steps), "
            f"{100 * r['python_share_median_step']:.0f} % (median per step)"
            + _with_update(r)
            + ". QP iterations "
            f"P1 median {r['qp_iterations']['p1_median']:.0f} (max {r['qp_iterations']['p1_max']}), "
            f"P2 median {r['qp_iterations']['p2_median']:.0f} (max {r['qp_iterations']['p2_max']})"
            + _lq(r)
            + "; "
            f"fallbacks {r['fallbacks']}; closed-loop cost {r['closed_loop_cost']:.4f}; "
            f"cold first step {', '.join(f'{c:.1f}' for c in r['cold_first_step_ms'])} ms (excluded).",
            "",
        ]
    md += ["## Targets", "", common.targets_markdown(payload["targets"]), ""]
    md += ["## Provenance", "", common.environment_markdown(payload["environment"], payload["load_after"]), ""]
    path = out / "latency.md"
    path.write_text("\n".join(md), encoding="utf-8")
    files.append(path)
    if plot and plots.have_matplotlib():
        dt = payload["scenario"]["dt_s"]
        series = [(r["label"], t) for r, t in zip(runs, timings, strict=True)]
        files.append(
            plots.plot_latency(
                series, out / "latency.png", dt, f"controller step — {payload['scenario']['name']}", (0.5, 1.5)
            )
        )
        for r, t in zip(runs, timings, strict=True):
            name = f"latency_phases_{safe_name(r['backend'])}_{r['norm_mode']}.png"
            files.append(plots.plot_phases(r["label"], t, out / name, dt))
    return files


def run(args: argparse.Namespace) -> int:
    """Entry point of ``sqp-tube bench latency``."""
    backends = check_backends(args.backend or [_default_backend()])
    specs = [
        BenchmarkSpec(
            scenario=args.scenario, backend=b, norm_mode=args.norm_mode, prediction_hold=args.prediction_hold,
            steps=args.steps, step_budget=args.step_budget, initialize=args.initialize,
            cold_start=args.cold_start, p2_qp_start=args.p2_qp_start, p2_lq_solve=not args.p2_backend,
            paced=args.paced, split=args.split,
        )  # fmt: skip
        for b in backends
    ]
    env = common.environment()
    sc = specs[0].build_scenario()
    summaries, timings = measure(specs, args.repeats, args.warmup, args.prime_steps, args.quiet, args.wait_idle)
    fresh = args.fresh
    for spec, summary in zip(specs, summaries, strict=True):
        if fresh:
            if not args.quiet:
                print(f"bench: {spec.scenario} / {spec.label}: the first step of {fresh} fresh process(es)", flush=True)
            summary["fresh_first_step"] = first_step.summarize(first_step.fresh_first_steps(spec, fresh))
    payload = {
        "benchmark": "latency",
        "scenario": common.scenario_info(sc),
        "settings": {
            "repeats": args.repeats,
            "warmup_steps_excluded_per_run": args.warmup,
            "prime_steps_untimed": args.prime_steps,
            "paced": bool(args.paced),
            "split": bool(args.split),
            "fresh_processes": fresh,
            "qp": {s.backend: common.qp_settings_record(s) for s in specs},
        },
        "notes": (
            f"Closed loop with the plant simulated ({sc.n_steps} steps of δ = {sc.dt:g} s per run, "
            f"{args.repeats} run(s) per back-end, warm-started RTI). Excluded: an untimed priming run of "
            f"{args.prime_steps} steps, then the first {args.warmup} step(s) of every run (cold start). "
            "Times are perf_counter_ns wall times recorded by the controller itself. "
            + (
                "Paced: each step called at its sampling instant in wall-clock time (the loop sleeps until "
                "k δ after step 0), as in a vehicle loop at δ."
                if args.paced
                else "Back-to-back: each step right after the previous one and the plant's simulation "
                "(--paced calls them at their sampling instants, as a vehicle loop does)."
            )
            + (
                " Split: feedback(t, x) at the measurement, prepare(t + δ) right after the thrust, as a "
                "real-time-iteration loop runs them; 'the call's latency' is then the feedback call's."
                if args.split
                else " Each instant one step(t, x) call (--split runs feedback() and prepare() apart)."
            )
        ),
        "runs": summaries,
        "targets": common.evaluate_targets(summaries),
        "environment": env,
        "load_after": common.machine_load(),
    }
    files = report(payload, timings, FilePath(args.out), not args.no_plot)
    print(tables.latency_table(summaries))
    fresh_md = tables.fresh_first_step_table(summaries)
    if fresh_md is not None:
        print(fresh_md)
    if args.step_budget is not None:
        print(tables.budget_table(summaries))
        misses = tables.budget_miss_table(summaries)
        if misses is not None:
            print(misses)
    print()
    print(common.targets_markdown(payload["targets"]))
    print("wrote: " + ", ".join(str(f) for f in files))
    return 0


def _default_backend() -> str:
    from sqp_tube.controller import DEFAULT_BACKEND

    return DEFAULT_BACKEND


def _lq(r: dict) -> str:
    """The counts of Problem 1 and 2 QPs solved without the back-end, if the run has them, and
    the share outside the solvers with those Riccati solves counted as solver time."""
    out = ""
    for problem in (1, 2):
        n = r["qp_iterations"].get(f"p{problem}_lq")
        if n:
            out += f"; Problem {problem} without the back-end (Riccati + active set) on {n} of {r['steps_timed']}"
    share = r.get("python_share_lq_as_solver")
    if out and share is not None:
        out += f"; {100 * share:.0f} % with those Riccati solves counted as the QP solver's"
    return out


def _with_update(run: dict) -> str:
    """The share with the back-ends' data updates counted as ours (as measured before they
    were timed on their own), for runs that have it."""
    share = run.get("python_share_with_update")
    return "" if share is None else f"; {100 * share:.0f} % with the back-ends' data updates counted as ours"
