"""``sqp-tube bench peer``: our RTI against the same problems as CasADi NLPs.

In one process, on one scenario, one after the other: the tube MPC with each of
our back-ends (``--backends``, with norms linearized and, on Clarabel, also as
exact cones), and the peers of :mod:`sqp_tube.peers.casadi_nlp` — Problems 1
and 2 solved to convergence by IPOPT, and one ``sqpmethod`` iteration per step
(RTI-like, QP solver ``--sqp-qpsol``). All run the same closed loop (plant
simulated). Reported: the step-time distribution of each, the ratio of the
IPOPT peer's step time to ours (median and p99), and the difference in
closed-loop cost ``J = Σ δ (X̃ᵀQX̃ + UᵀRU)``. The peers' construction time
(``nlpsol`` built once) is reported and excluded. Writes ``peer.json``,
``peer.md``, ``peer.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path as FilePath

from sqp_tube.benchmarks import common, plots
from sqp_tube.benchmarks.common import BenchError, BenchmarkSpec, fmt, md_table
from sqp_tube.benchmarks.latency import check_backends, measure
from sqp_tube.simulation import simulate

__all__ = ["run", "compare"]

DEFAULT_OURS = ("clarabel", "osqp", "qpsolvers:daqp")
#: Speed-up and cost agreement required by issue 6.
SPEEDUP_TARGET = 30.0
COST_TOLERANCE = 0.02


def _peer_runs(names: list[str], qpsol: str, sc, args, quiet: bool):
    from sqp_tube.peers.casadi_nlp import CasadiTubeMPC

    summaries, timings, builds = [], [], {}
    for name in names:
        cfg = sc.controller_config()
        kw = {"solver": name, "qpsol": qpsol}
        if args.prime_steps > 0:
            prime = sc.replace(duration=min(args.prime_steps, sc.n_steps) * sc.dt)
            simulate(CasadiTubeMPC(prime.path, config=prime.controller_config(), **kw), prime)
        if args.wait_idle > 0:
            common.wait_for_idle(args.wait_idle)
        results = []
        for _ in range(args.repeats):
            ctrl = CasadiTubeMPC(sc.path, config=cfg, **kw)
            builds.setdefault(ctrl.name, []).append(ctrl.build_time_s)
            if not quiet:
                print(f"bench: {sc.name} / {ctrl.name} ({ctrl.backend_name})", flush=True)
            mon = common.LoadMonitor()
            res = simulate(ctrl, sc)
            res.bench_cpu = mon.stop()  # type: ignore[attr-defined]
            results.append(res)
        spec = BenchmarkSpec(sc.name, results[0].backend, "exact" if name == "ipopt" else "cut+box", steps=sc.n_steps)
        s = common.summarize_runs(spec, results, args.warmup)
        s["label"] = f"CasADi {results[0].backend} ({'exact norms' if name == 'ipopt' else 'one SQP iteration'})"
        s["peer"] = name
        summaries.append(s)
        timings.append(common.pooled_timing(results, args.warmup))
    return summaries, timings, builds


def compare(ours: list[dict], peers: list[dict]) -> list[dict]:
    """Ratio of each peer's step time to each of ours and the closed-loop cost difference."""
    rows = []
    for p in peers:
        for o in ours:
            po, oo = p["latency_ms"]["total"], o["latency_ms"]["total"]
            dcost = (o["closed_loop_cost"] - p["closed_loop_cost"]) / p["closed_loop_cost"]
            rows.append(
                {
                    "peer": p["label"],
                    "ours": o["label"],
                    "speedup_median": po["median"] / oo["median"],
                    "speedup_p99": po["p99"] / oo["p99"],
                    "speedup_mean": po["mean"] / oo["mean"],
                    "cost_ours": o["closed_loop_cost"],
                    "cost_peer": p["closed_loop_cost"],
                    "cost_difference": dcost,
                    "meets_target": bool(
                        p.get("peer") == "ipopt"
                        and po["median"] / oo["median"] >= SPEEDUP_TARGET
                        and abs(dcost) <= COST_TOLERANCE
                    ),
                }
            )
    return rows


def run(args: argparse.Namespace) -> int:
    """Entry point of ``sqp-tube bench peer``."""
    import importlib.util

    import solvers

    if importlib.util.find_spec("casadi") is None:
        raise BenchError("the peer needs casadi: pip install 'sqp_tube[bench]' (or pip install casadi)")
    peers = [p.strip() for p in args.peers.split(",") if p.strip()]
    for p in peers:
        if p not in ("ipopt", "sqpmethod"):
            raise BenchError(f"unknown peer {p!r}; known: ipopt, sqpmethod")
    if args.backends:
        names = check_backends(args.backends.split(","))
    else:
        names = [b for b in DEFAULT_OURS if b in solvers.available()]
    specs = []
    for b in names:
        specs.append(BenchmarkSpec(args.scenario, b, "linearized", args.prediction_hold, args.steps))
        if solvers.get(b).supports_cones:
            specs.append(BenchmarkSpec(args.scenario, b, "soc", args.prediction_hold, args.steps))
    env = common.environment()
    sc = specs[0].build_scenario()
    ours, t_ours = measure(specs, args.repeats, args.warmup, args.prime_steps, args.quiet, args.wait_idle)
    theirs, t_theirs, builds = _peer_runs(peers, args.sqp_qpsol, sc, args, args.quiet)
    table = compare(ours, theirs)
    payload = {
        "benchmark": "peer",
        "scenario": common.scenario_info(sc),
        "settings": {
            "repeats": args.repeats,
            "warmup_steps_excluded_per_run": args.warmup,
            "prime_steps_untimed": args.prime_steps,
            "sqp_qpsol": args.sqp_qpsol,
            "ipopt_options": _ipopt_options(),
        },
        "peer_build_time_s": builds,
        "ours": ours,
        "peers": theirs,
        "comparison": table,
        "target": {
            "speedup_vs_ipopt": SPEEDUP_TARGET,
            "cost_tolerance": COST_TOLERANCE,
            "met_by": [r["ours"] for r in table if r["meets_target"]],
        },
        "environment": env,
        "load_after": common.machine_load(),
    }
    out = FilePath(args.out)
    files = [common.write_json(out / "peer.json", payload)]
    md = _markdown(payload)
    (out / "peer.md").write_text(md, encoding="utf-8")
    files.append(out / "peer.md")
    if not args.no_plot and plots.have_matplotlib():
        series = [(r["label"], t) for r, t in zip(ours + theirs, t_ours + t_theirs, strict=True)]
        files.append(plots.plot_latency(series, out / "peer.png", sc.dt, f"ours vs CasADi — {sc.name}", (0.5, 1.5)))
    print(md.split("## Provenance")[0])
    print("wrote: " + ", ".join(str(f) for f in files))
    return 0


def _ipopt_options() -> dict:
    from sqp_tube.peers.casadi_nlp import IPOPT_OPTIONS

    return dict(IPOPT_OPTIONS)


def _markdown(p: dict) -> str:
    runs = p["ours"] + p["peers"]
    rows = []
    for r in runs:
        lat = r["latency_ms"]
        it = r["qp_iterations"]
        rows.append(
            [
                r["label"],
                fmt(lat["total"]["median"]),
                fmt(lat["total"]["p90"]),
                fmt(lat["total"]["p99"]),
                fmt(lat["total"]["max"]),
                fmt(lat["qp"]["median"]),
                f"{it['p1_median']:.0f} / {it['p2_median']:.0f}",
                fmt(r["closed_loop_cost"], ".4f"),
                r["fallbacks"],
                fmt(r["tube_containment_share"], ".3f"),
                fmt(r.get("others_cores_max"), ".2f"),
            ]
        )
    cmp_rows = [
        [
            c["ours"],
            c["peer"],
            fmt(c["speedup_median"], ".1f") + "×",
            fmt(c["speedup_p99"], ".1f") + "×",
            fmt(100 * c["cost_difference"], "+.2f") + " %",
            "yes" if c["meets_target"] else "no",
        ]
        for c in p["comparison"]
    ]
    builds = ", ".join(f"{k}: {', '.join(f'{v:.2f}' for v in vs)} s" for k, vs in p["peer_build_time_s"].items())
    return "\n".join(
        [
            f"# Ours against CasADi — scenario `{p['scenario']['name']}`",
            "",
            "Same scenario, same closed loop (plant simulated), same process, one after the other. "
            f"{p['scenario']['steps']} steps per run, {p['settings']['repeats']} run(s), the first "
            f"{p['settings']['warmup_steps_excluded_per_run']} step(s) of each excluded. Peer NLPs are built "
            f"once (excluded from the step times: {builds}) and warm-started from the shifted previous solution. "
            "'solver' column: the QP (ours) or NLP (peer) solver calls.",
            "",
            md_table(
                [
                    "controller",
                    "step median ms",
                    "p90 ms",
                    "p99 ms",
                    "max ms",
                    "solver median ms",
                    "iters P1 / P2 (median)",
                    "closed-loop cost",
                    "fallbacks",
                    "tube containment",
                    "others' CPU",
                ],
                rows,
            ),
            "",
            f"## Ratio of step times and cost difference (target: ≥ {p['target']['speedup_vs_ipopt']:g}× faster "
            f"than IPOPT with the cost within {100 * p['target']['cost_tolerance']:g} %)",
            "",
            md_table(
                ["ours", "peer", "speed-up (median)", "speed-up (p99)", "cost: ours vs peer", "target met"], cmp_rows
            ),
            "",
            "## Provenance",
            "",
            common.environment_markdown(p["environment"], p["load_after"]),
            "",
        ]
    )
