"""``sqp-tube bench horizon``: step time against the horizon N1 = N2, per back-end.

For each back-end (``--backends``, default all available) and each horizon of
``--horizons`` (default 5, 7, 10, 20, 40) one closed-loop run (or more with
``--repeats``) on the scenario; reported are the percentiles of the step and
its growth per added stage: the least-squares slope of the median (and p99)
over all horizons, and the slope between consecutive horizons. A horizon the
tube design refuses (the tightening ``μ_k``, which grows like ``e^{L_x kδ}``,
exceeds ``S̄`` within N2: :func:`sqp_tube.tube.check_tightening`, design §9.2) is
skipped, with the design's reason in the JSON and the Markdown. Writes
``horizon.json``, ``horizon.md``, ``horizon.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path as FilePath

import numpy as np

from sqp_tube.benchmarks import common, plots
from sqp_tube.benchmarks.common import BenchError, BenchmarkSpec, fmt, md_table
from sqp_tube.benchmarks.latency import check_backends, measure

__all__ = ["growth", "parse_horizons", "refused_horizons", "run"]


def parse_horizons(text: str) -> list[int]:
    """``"5,7,10"`` → ``[5, 7, 10]`` (positive integers, BenchError otherwise)."""
    try:
        values = sorted({int(v) for v in text.split(",") if v.strip()})
    except ValueError:
        raise BenchError(f"--horizons must be comma-separated integers, got {text!r}") from None
    if not values or values[0] < 1:
        raise BenchError(f"--horizons must be positive integers, got {text!r}")
    return values


def growth(n: list[int], ms: list[float]) -> dict:
    """Least-squares slope (ms per stage) over all points, and between neighbours."""
    x, y = np.asarray(n, dtype=float), np.asarray(ms, dtype=float)
    ok = np.isfinite(y)
    slope = float(np.polyfit(x[ok], y[ok], 1)[0]) if ok.sum() >= 2 else None
    pairs = [
        {"from": int(a), "to": int(b), "ms_per_stage": float((yb - ya) / (b - a))}
        for a, b, ya, yb in zip(x[:-1], x[1:], y[:-1], y[1:], strict=True)
    ]
    return {"slope_ms_per_stage": slope, "between": pairs}


def refused_horizons(spec: BenchmarkSpec, horizons: list[int]) -> dict[int, str]:
    """The horizons of ``horizons`` whose configuration ``TubeMPC`` refuses, with the reason.

    Each ``N1 = N2 = N`` configuration of ``spec`` is resolved as the controller does
    at construction (:func:`sqp_tube.tube.resolve_config`); a ``ValueError`` (the
    tightened tube cannot hold) marks the horizon refused.
    """
    from sqp_tube.params import AUVParams
    from sqp_tube.tube import resolve_config

    sc = spec.build_scenario()
    out: dict[int, str] = {}
    for n in horizons:
        cfg = dataclasses.replace(spec, n1=n, n2=n)
        try:
            resolve_config(cfg.build_config(sc), AUVParams(), sc.path)
        except ValueError as exc:
            out[n] = str(exc)
    return out


def run(args: argparse.Namespace) -> int:
    """Entry point of ``sqp-tube bench horizon``."""
    import solvers

    names = check_backends(args.backends.split(",")) if args.backends else solvers.available()
    requested = parse_horizons(args.horizons)
    probe = BenchmarkSpec(
        scenario=args.scenario, backend=names[0], norm_mode=args.norm_mode, prediction_hold=args.prediction_hold,
        steps=args.steps,
    )
    refused = refused_horizons(probe, requested)
    for n, why in refused.items():
        print(f"bench horizon: skipping N = {n}: {why}", file=sys.stderr)
    horizons = [n for n in requested if n not in refused]
    if not horizons:
        raise BenchError(f"the tube design refuses every horizon of {requested} (see the messages above)")
    env = common.environment()
    specs = [
        BenchmarkSpec(
            scenario=args.scenario, backend=b, norm_mode=args.norm_mode, prediction_hold=args.prediction_hold,
            steps=args.steps, n1=n, n2=n,
        )  # fmt: skip
        for b in names
        for n in horizons
    ]
    sc = specs[0].build_scenario()
    summaries, _ = measure(specs, args.repeats, args.warmup, args.prime_steps, args.quiet, args.wait_idle)
    for s in summaries:
        s["label_backend"] = f"{s['backend']} ({s['norm_mode']})"
    per_backend = {}
    for b in names:
        rows = [s for s in summaries if s["backend"] == b]
        n = [r["n1"] for r in rows]
        per_backend[b] = {
            "median": growth(n, [r["latency_ms"]["total"]["median"] for r in rows]),
            "p99": growth(n, [r["latency_ms"]["total"]["p99"] for r in rows]),
        }
    payload = {
        "benchmark": "horizon",
        "scenario": common.scenario_info(sc),
        "horizons": horizons,
        "skipped": [{"n": n, "reason": why} for n, why in refused.items()],
        "settings": {
            "repeats": args.repeats,
            "warmup_steps_excluded_per_run": args.warmup,
            "norm_mode": args.norm_mode,
        },
        "runs": summaries,
        "growth": per_backend,
        "environment": env,
        "load_after": common.machine_load(),
    }
    out = FilePath(args.out)
    files = [common.write_json(out / "horizon.json", payload)]
    rows = []
    for s in summaries:
        lat = s["latency_ms"]["total"]
        rows.append(
            [
                s["backend"],
                s["n1"],
                fmt(lat["median"]),
                fmt(lat["p99"]),
                fmt(lat["max"]),
                fmt(s["latency_ms"]["feedback"]["median"]),
                fmt(100 * s["python_share"], ".0f") + " %",
                f"{s['qp_iterations']['p2_median']:.0f}",
                s["fallbacks"],
                fmt(s["closed_loop_cost"], ".4f"),
                fmt(s["max_slack_excl0"], ".2e"),
                s["deadline_misses"],
            ]
        )
    grow_rows = [
        [
            b,
            fmt(g["median"]["slope_ms_per_stage"], ".4f"),
            fmt(g["p99"]["slope_ms_per_stage"], ".4f"),
            ", ".join(f"{p['from']}→{p['to']}: {p['ms_per_stage']:.4f}" for p in g["median"]["between"]),
        ]
        for b, g in per_backend.items()
    ]
    md = [
        f"# Step time against the horizon — scenario `{sc.name}`",
        "",
        f"N1 = N2 ∈ {horizons}; {sc.n_steps} steps per run, {args.repeats} run(s), first {args.warmup} "
        f"step(s) excluded; norms {args.norm_mode}.",
        "",
        *(["Skipped (the tube design refuses them: the tightening μ_k exceeds S̄ within N2):", "",
           *(f"* N = {n}: {why}" for n, why in refused.items()), ""] if refused else []),
        md_table(
            [
                "back-end",
                "N",
                "step median ms",
                "step p99 ms",
                "step max ms",
                "feedback median ms",
                "Python share",
                "P2 iters median",
                "fallbacks",
                "closed-loop cost",
                "max slack (k ≥ 1)",
                "> δ",
            ],
            rows,
        ),
        "",
        "## Growth per added stage (ms per stage)",
        "",
        md_table(["back-end", "median: LSQ slope", "p99: LSQ slope", "median: between horizons"], grow_rows),
        "",
        "## Provenance",
        "",
        common.environment_markdown(env, payload["load_after"]),
        "",
    ]
    (out / "horizon.md").write_text("\n".join(md), encoding="utf-8")
    files.append(out / "horizon.md")
    if not args.no_plot and plots.have_matplotlib():
        files.append(plots.plot_horizon(summaries, out / "horizon.png", f"step time vs horizon — {sc.name}"))
    print("\n".join(md[2:md.index("## Provenance")]))
    print("wrote: " + ", ".join(str(f) for f in files))
    return 0
