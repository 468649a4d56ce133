"""Markdown of ``sqp-tube bench peer`` (:mod:`sqp_tube.benchmarks.peer`): per scenario and summary."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sqp_tube.benchmarks import common
from sqp_tube.markdown import fmt
from sqp_tube.markdown import markdown_table as md_table

__all__ = ["scenario_markdown", "summary_markdown", "fastest_table"]

_RUN_HEADER = [
    "controller",
    "step median ms",
    "p90 ms",
    "p99 ms",
    "max ms",
    "solver median ms",
    "iters P1 / P2 (median)",
    "closed-loop cost",
    "cost vs converged NLP",
    "fallbacks",
    "tube containment",
    "others' CPU",
]


def _run_row(r: Mapping[str, Any], ref_cost: float | None) -> list[str]:
    lat, it = r["latency_ms"], r["qp_iterations"]
    vs_ref = None if ref_cost is None else 100 * (r["closed_loop_cost"] - ref_cost) / ref_cost
    return [
        r["label"],
        fmt(lat["total"]["median"]),
        fmt(lat["total"]["p90"]),
        fmt(lat["total"]["p99"]),
        fmt(lat["total"]["max"]),
        fmt(lat["qp_solver"]["median"]) if "qp_solver" in lat else fmt(lat["qp"]["median"]),
        f"{it['p1_median']:.0f} / {it['p2_median']:.0f}",
        fmt(r["closed_loop_cost"], ".4f"),
        "—" if vs_ref is None else fmt(vs_ref, "+.2f") + " %",
        r["fallbacks"],
        fmt(r["tube_containment_share"], ".3f"),
        fmt(r.get("others_cores_max"), ".2f"),
    ]


def _ratio_rows(rows: list[Mapping[str, Any]]) -> list[list[str]]:
    return [
        [
            c["ours"],
            c["peer"],
            fmt(c["speedup_median"], ".1f") + "×",
            fmt(c["speedup_p99"], ".1f") + "×",
            "—" if c.get("feedback_speedup_median") is None else fmt(c["feedback_speedup_median"], ".1f") + "×",
            fmt(100 * c["cost_difference"], "+.2f") + " %",
        ]
        for c in rows
    ]


_RATIO_HEADER = [
    "ours", "peer", "speed-up (median)", "speed-up (p99)",
    "our feedback phase against the peer's Problem 2 solve (median)", "cost: ours vs peer",
]  # fmt: skip


def fastest_table(block: Mapping[str, Any]) -> str:
    """Speed-up of our fastest back-end over each peer (median, p99) and the cost difference."""
    rows = [c for c in block["comparison"] if c["ours"] == block["fastest_ours"]]
    return md_table(_RATIO_HEADER, _ratio_rows(rows))


def _pooled_lines(block: Mapping[str, Any]) -> list[str]:
    """What the pooled entry is, if there is one (:func:`sqp_tube.benchmarks.peer.same_computation`)."""
    pooled = block.get("pooled_ours")
    if not pooled:
        return []
    return [
        f"'{pooled['label']}': the runs {', '.join(pooled['pooled_from'])} solved (nearly) every QP by the "
        "Riccati recursion, so they ran the same computation; their steps are pooled into one entry, which "
        "stands for them in the choice of the fastest (the least of their medians would be biased low by "
        "the selection).",
        "",
    ]


def _agreement_lines(block: Mapping[str, Any]) -> list[str]:
    a = block["agreement"]
    lines = []
    fi = a.get("fatrop_vs_ipopt")
    if fi is not None:
        lines.append(
            f"* fatrop against IPOPT: largest thrust difference {fi['max_thrust_difference_share']:.1e} of the "
            f"actuator range over all steps (tolerance {a['thrust_tolerance']:g}: "
            f"{'agree' if fi['agree'] else '**disagree**'}); cost {100 * fi['cost_difference']:+.4f} %."
        )
    for name, v in (a.get("vs_reference") or {}).items():
        lines.append(
            f"* {name} against our SQP to convergence with cones (cost {a['reference_cost']:.4f}): "
            f"{100 * v['cost_difference']:+.3f} % (tolerance {100 * a['cost_tolerance']:g} %: "
            f"{'agree' if v['agree'] else '**disagree**'})."
        )
    return lines


def scenario_markdown(block: Mapping[str, Any], payload: Mapping[str, Any]) -> str:
    """All tables of one scenario (runs, unavailable peers, ratios, agreement) and provenance."""
    sc, st = block["scenario"], payload["settings"]
    pooled = [block["pooled_ours"]] if block.get("pooled_ours") else []
    runs = block["ours"] + pooled + block["peers"] + ([block["reference"]] if block.get("reference") else [])
    unavailable = [f"* `{k}`: {v}" for k, v in block["unavailable"].items()] or ["* none"]
    ref_cost = block["reference"]["closed_loop_cost"] if block.get("reference") else None
    return "\n".join(
        [
            f"# Ours against CasADi peers — scenario `{sc['name']}`",
            "",
            f"Same closed loop (plant simulated), same process, one after the other: {sc['steps']} steps per run, "
            f"{st['repeats']} run(s) in each of {st.get('rounds', 1)} round(s) (ours, then each peer, in turn; "
            "each controller's steps pooled over the rounds), "
            f"the first {st['warmup_steps_excluded_per_run']} step(s) of each run excluded, "
            f"{st['prime_steps_untimed']} untimed priming steps first; "
            + (
                "paced: each step called at its sampling instant in wall-clock time, as a vehicle loop at δ does. "
                if st.get("paced")
                else "back-to-back: each step right after the previous one. "
            )
            + "'solver' column: the QP (ours) or CasADi's own `t_wall_total` of the `nlpsol` calls (peers).",
            "",
            md_table(_RUN_HEADER, [_run_row(r, ref_cost) for r in runs]),
            "",
            "'cost vs converged NLP': against the last row, our SQP iterated to convergence with exact cones "
            "(the NLP's closed loop).",
            "",
            *_pooled_lines(block),
            "Peers unavailable on this machine:",
            "",
            *unavailable,
            "",
            f"## Our fastest back-end ({block['fastest_ours']}) against each peer",
            "",
            fastest_table(block),
            "",
            "## Every back-end against every peer",
            "",
            md_table(_RATIO_HEADER, _ratio_rows(block["comparison"])),
            "",
            "## Do the converged runs solve the same NLP?",
            "",
            *(_agreement_lines(block) or ["* (needs ipopt, fatrop and the reference run)"]),
            "",
            "## Provenance",
            "",
            common.environment_markdown(payload["environment"], payload["load_after"]),
            "",
        ]
    )


def summary_markdown(payload: Mapping[str, Any]) -> str:
    """Per scenario: the fastest-back-end ratio table and the agreement lines."""
    parts = [
        "# Ours against CasADi peers",
        "",
        f"Wall time of the whole command: {payload['wall_time_s']:.0f} s. Full tables: `peer-<scenario>.md`.",
        "",
    ]
    for block in payload["scenarios"]:
        name = block["scenario"]["name"]
        parts += [
            f"## `{name}`: our fastest back-end ({block['fastest_ours']}) against each peer",
            "",
            fastest_table(block),
            "",
            *_pooled_lines(block),
            *_agreement_lines(block),
            "",
        ]
        if block["unavailable"]:
            parts += [f"Unavailable: {', '.join(f'`{k}` ({v})' for k, v in block['unavailable'].items())}", ""]
    parts += ["## Provenance", "", common.environment_markdown(payload["environment"], payload["load_after"]), ""]
    return "\n".join(parts)
