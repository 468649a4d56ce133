"""Markdown tables of benchmark run summaries (:func:`~sqp_tube.benchmarks.common.summarize_runs`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from sqp_tube.benchmarks.common import MISS_CAUSES, fmt, md_table

__all__ = [
    "latency_table", "phase_table", "backend_table", "budget_table", "budget_miss_table", "fresh_first_step_table",
]  # fmt: skip

_PCT = ("median", "p90", "p99", "p99.9", "max")


def latency_table(runs: Sequence[Mapping[str, Any]]) -> str:
    """Step-time percentiles (ms), deadline misses and steps timed, one row per run."""
    rows = []
    for r in runs:
        lat = r["latency_ms"]["total"]
        rows.append(
            [
                r["label"],
                *(fmt(lat[k]) for k in _PCT),
                r["deadline_misses"],
                r["steps_timed"],
                fmt(r.get("others_cores_max"), ".2f"),
            ]
        )
    return md_table(
        ["run", "median ms", "p90 ms", "p99 ms", "p99.9 ms", "max ms", "> δ", "steps timed", "others' CPU (cores)"],
        rows,
    )


def budget_table(runs: Sequence[Mapping[str, Any]]) -> str:
    """Steps against the step budget, all steps of every run (the first included)."""
    rows = [
        [
            r["label"],
            fmt(r["step_budget_s"] * 1e3),
            fmt(r["budget_max_step_ms"]),
            fmt(r["budget_p999_step_ms"]),
            fmt(r["budget_median_step_ms"]),
            r["budget_misses"],
            r["budget_misses_beyond_allowance"],
            fmt(r.get("budget_cpu_max_ms")),
            fmt(r.get("budget_cpu_beyond_allowance")),
            r["cut_short_steps"],
            r["fallbacks"],
        ]
        for r in runs
        if r.get("step_budget_s") is not None
    ]
    return md_table(
        [
            "run", "budget ms", "max ms (first step included)", "p99.9 ms", "median ms", "steps over budget",
            "over budget + 0.2 ms", "own CPU time: max ms", "own CPU time over budget + 0.2 ms", "cut short",
            "fallbacks",
        ],
        rows,
    )  # fmt: skip


def budget_miss_table(runs: Sequence[Mapping[str, Any]]) -> str | None:
    """The steps beyond the budget + 0.2 ms of every configuration with where their time
    went (:func:`sqp_tube.benchmarks.common.budget_misses`); None if there are none."""
    rows = [
        [
            r["label"], m["run"], m["step"], fmt(m["ms"]), fmt(m["preparation_ms"]), fmt(m["feedback_ms"]),
            fmt(m["p1_qp_ms"]), fmt(m["p2_qp_ms"]), f"{m['slowest_part']} +{m['slowest_part_excess_ms']:.2f}",
            fmt(m.get("cpu_ms")), fmt(m.get("not_running_ms"), ".2f"), fmt(m.get("fixed_work_ratio"), ".1f"),
            m.get("involuntary_switches", "—"),
            m.get("cause") or "—", m["fallback_reason"] or "—", fmt(m["others_cores"], ".2f"),
        ]
        for r in runs
        for m in r.get("budget_beyond_allowance") or ()
    ]  # fmt: skip
    if not rows:
        return None
    return md_table(
        [
            "configuration", "run", "step", "ms", "preparation ms", "feedback ms", "P1 QP ms", "P2 QP ms",
            "slowest part, ms over its median", "CPU ms", "not running ms", "fixed-size work × its median",
            "involuntary switches", "cause",
            "fallback reason", "others' CPU (cores, the run's)",
        ],
        rows,
    )  # fmt: skip


def fresh_first_step_table(runs: Sequence[Mapping[str, Any]]) -> str | None:
    """The runs' first steps of fresh processes (:mod:`sqp_tube.benchmarks.first_step`,
    ``fresh_first_step`` in a summary); None if no run has them."""
    rows = []
    for r in runs:
        f = r.get("fresh_first_step")
        if not f:
            continue
        budget = r.get("step_budget_s")
        over = "—" if budget is None else str(sum(ms > 1e3 * budget for ms in f["first_step_ms"]))
        init = f"{f['initialize_s']:.3f}" if f["initialize_s"] > 0 else "—"
        rows.append([
            r["label"], f["processes"], f"{f['import_s']:.2f}", f"{f['construct_s']:.3f}", init,
            f"{f['first_step_ms_median']:.3f} / {f['first_step_ms_max']:.3f}", over, f["cut_short"], f["fallbacks"],
        ])  # fmt: skip
    if not rows:
        return None
    return md_table(
        [
            "run", "processes", "import s (median)", "construction s (median)", "initialize() s (median)",
            "first step ms: median / max", "over the budget", "cut short", "fallbacks",
        ],
        rows,
    )  # fmt: skip


def cause_legend(runs: Sequence[Mapping[str, Any]]) -> str:
    """What each cause named in :func:`budget_miss_table` means
    (:data:`sqp_tube.benchmarks.common.MISS_CAUSES`)."""
    named = sorted({m["cause"] for r in runs for m in r.get("budget_beyond_allowance") or () if m.get("cause")})
    return md_table(["cause", "meaning"], [[c, MISS_CAUSES[c]] for c in named]) if named else ""


def phase_table(run: Mapping[str, Any]) -> str:
    """Median / p99 (ms) of every phase of one run, and the share of the step."""
    names = {
        "total": "step (P1 + P2)",
        "preparation": "preparation (P1 + P2 prep.)",
        "feedback": "feedback phase (error state → thrust)",
        "thrust": "the call's latency (entry → thrust returned)",
        "prepare_call": "the prepare() call's latency (split)",
        "p1": "Problem 1 (nominal)",
        "p2": "Problem 2 (ancillary)",
        "qp": "inside QP back-end (wall)",
        "qp_solver": "QP solver-reported",
        "qp_update": "QP back-end data updates (wall; refactorisation)",
        "python": "our Python (step − QP solve − QP update)",
        "feedback_qp": "feedback: QP wall",
        "feedback_python": "feedback: our Python",
        "bookkeeping": "bookkeeping (record after the thrust, nominal update)",
    }
    lat = run["latency_ms"]
    total_mean = lat["total"]["mean"] or float("nan")
    rows = []
    for key, text in names.items():
        v = lat[key]
        share = (v["mean"] / total_mean) if v["mean"] is not None else None
        rows.append(
            [
                text,
                fmt(v["median"]),
                fmt(v["p99"]),
                fmt(v["max"]),
                fmt(None if share is None else 100 * share, ".0f") + " %",
            ]
        )
    return md_table(["phase", "median ms", "p99 ms", "max ms", "share of mean step"], rows)


def backend_table(runs: Sequence[Mapping[str, Any]]) -> str:
    """The ranked back-end table: latency, iterations, cost, slack, failures."""
    rows = []
    for rank, r in enumerate(runs, 1):
        lat, it = r["latency_ms"], r["qp_iterations"]
        rows.append(
            [
                rank,
                r["backend"],
                r["norm_mode"],
                fmt(lat["total"]["median"]),
                fmt(lat["total"]["p99"]),
                fmt(lat["total"]["max"]),
                fmt(lat["feedback"]["median"]),
                fmt(100 * r["python_share"], ".0f") + " %",
                f"{it['p1_median']:.0f} / {it['p1_max']}",
                f"{it['p2_median']:.0f} / {it['p2_max']}",
                fmt(r["closed_loop_cost"], ".4f"),
                fmt(r["max_slack_excl0"], ".2e"),
                r["fallbacks"],
                fmt(r["tube_containment_share"], ".3f"),
            ]
        )
    return md_table(
        [
            "rank",
            "back-end",
            "norms",
            "step median ms",
            "step p99 ms",
            "step max ms",
            "feedback median ms",
            "Python share",
            "P1 iters med / max",
            "P2 iters med / max",
            "closed-loop cost",
            "max slack (k ≥ 1)",
            "fallbacks",
            "tube containment",
        ],
        rows,
    )
