"""``sqp-tube bench backends``: every available back-end and norm mode on one scenario.

For each back-end of :func:`solvers.available` (or ``--backends``) the norm
constraints are run *linearized* (any QP solver) and, where the back-end takes
second-order cones, as exact *soc*. Per run: latency percentiles, QP iterations,
closed-loop cost, largest slack, fallbacks (failed QPs), tube containment. The
table is ranked: runs without fallbacks by median step time, then the others.
Problem 2's QPs all go to the back-end compared (``TubeMPCConfig.p2_lq_solve=False``: with
its Riccati solve the feedback phase would be ours on every back-end); Problem 1's keep
their Riccati solve (``p1_lq_solve``), as the controller runs. Writes ``backends.json``,
``backends.md``, ``backends.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path as FilePath

from sqp_tube.benchmarks import common, plots, tables
from sqp_tube.benchmarks.common import BenchmarkSpec
from sqp_tube.benchmarks.latency import check_backends, measure

__all__ = ["norm_modes", "rank", "run"]


def norm_modes(backend: str) -> list[str]:
    """``["linearized"]``, plus ``"soc"`` if the back-end takes second-order cones."""
    import solvers

    return ["linearized", "soc"] if solvers.get(backend).supports_cones else ["linearized"]


def rank(runs: list[dict]) -> list[dict]:
    """Runs without fallbacks by median step time first, then the rest (same order)."""
    return sorted(runs, key=lambda r: (r["fallbacks"] > 0, r["latency_ms"]["total"]["median"]))


def run(args: argparse.Namespace) -> int:
    """Entry point of ``sqp-tube bench backends``."""
    import solvers

    names = check_backends(args.backends.split(",")) if args.backends else solvers.available()
    specs = [
        BenchmarkSpec(
            scenario=args.scenario, backend=b, norm_mode=mode, prediction_hold=args.prediction_hold, steps=args.steps,
            p2_lq_solve=False,
        )  # fmt: skip
        for b in names
        for mode in norm_modes(b)
    ]
    env = common.environment()
    sc = specs[0].build_scenario()
    summaries, timings = measure(specs, args.repeats, args.warmup, args.prime_steps, args.quiet, args.wait_idle)
    order = rank(summaries)
    idx = [summaries.index(r) for r in order]
    payload = {
        "benchmark": "backends",
        "scenario": common.scenario_info(sc),
        "settings": {
            "repeats": args.repeats,
            "warmup_steps_excluded_per_run": args.warmup,
            "prime_steps_untimed": args.prime_steps,
            "qp": {s.backend: common.qp_settings_record(s) for s in specs},
        },
        "notes": (
            f"Same scenario for every back-end and norm mode, closed loop with the plant simulated, "
            f"{sc.n_steps} steps per run, {args.repeats} run(s) each; first {args.warmup} step(s) of "
            "each run excluded. Ranked: runs without fallbacks by median step time, then runs with "
            "fallbacks. 'qpsolvers:*' back-ends are stateless (one conversion + solver setup per QP)."
        ),
        "ranked": order,
        "targets": common.evaluate_targets(summaries),
        "environment": env,
        "load_after": common.machine_load(),
    }
    out = FilePath(args.out)
    files = [common.write_json(out / "backends.json", payload)]
    md = [
        f"# QP back-ends — scenario `{sc.name}`",
        "",
        payload["notes"],
        "",
        tables.backend_table(order),
        "",
        "## Step time percentiles",
        "",
        tables.latency_table(order),
        "",
        "## Targets",
        "",
        common.targets_markdown(payload["targets"]),
        "",
        "## Provenance",
        "",
        common.environment_markdown(env, payload["load_after"]),
        "",
    ]
    (out / "backends.md").write_text("\n".join(md), encoding="utf-8")
    files.append(out / "backends.md")
    if not args.no_plot and plots.have_matplotlib():
        series = [(summaries[i]["label"], timings[i]) for i in idx]
        files.append(plots.plot_latency(series, out / "backends.png", sc.dt, f"QP back-ends — {sc.name}", (0.5, 1.5)))
    print(tables.backend_table(order))
    print("wrote: " + ", ".join(str(f) for f in files))
    return 0
