"""``sqp-tube bench peer``: our tube MPC against the strongest CasADi peers.

In one process, per scenario (default ``paper-w1`` and ``paper-w2``), one after
the other, the same closed loop (plant simulated):

* ours, with each of ``--backends`` (norms linearised and, where the back-end
  takes cones, exact), one RTI step per instant;
* the peers of :mod:`sqp_tube.peers` (``--peers``, default every one): IPOPT and
  fatrop solving Problems 1 and 2 to convergence, and one CasADi ``sqpmethod``
  iteration with qpOASES, HPIPM or qrqp (RTI);
* the reference: our SQP iterated to convergence with exact cones on Clarabel
  (``sqp_iterations = 100``, ``norm_mode = "soc"``; ``--no-reference`` skips it).

Reported: per run the step-time distribution, solver time, closed-loop cost
``J = Σ δ (X̃ᵀQX̃ + UᵀRU)``, tube containment and fallbacks; the ratio of each
peer's step time to each of ours (median, p99) with the cost difference, for
our fastest back-end first (runs whose QPs the Riccati recursion solved all but
2 % of are the same computation: they are pooled into one entry, and that entry,
not the least of their medians, competes for "fastest"); and the agreement of the converged runs (fatrop
against IPOPT: largest thrust difference over the actuator range; each against
the reference: cost). A peer that cannot be built is listed with the reason.
The peers' construction (``nlpsol`` built once) is timed and excluded from the
steps. With ``--rounds R`` the whole sequence (ours, then each peer) runs R times in
turn and each controller's steps are pooled: on a machine whose speed changes from one
minute to the next, every controller then sees the same mix of its phases, and the
speed-ups do not depend on which one happened to run in a slow phase. With ``--paced`` every
closed loop (ours, the peers', the reference) calls each step at its sampling instant in
wall-clock time, as a vehicle loop at δ does, instead of back-to-back. Writes
``peer.json``, ``peer.md``, ``peer-<scenario>.md`` and ``peer-<scenario>.png``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from sqp_tube.benchmarks import common, plots
from sqp_tube.benchmarks.common import BenchError, BenchmarkSpec
from sqp_tube.benchmarks.latency import check_backends, summarize_spec
from sqp_tube.simulation import SimResult, simulate

__all__ = ["run", "compare", "agreement", "fastest", "same_computation", "pooled_summary", "REFERENCE_LABEL"]

DEFAULT_OURS = ("clarabel", "osqp", "qpsolvers:daqp")
DEFAULT_SCENARIOS = ("paper-w1", "paper-w2")
REFERENCE_LABEL = "ours: clarabel (soc), SQP to convergence"
#: Agreement required of the converged runs (thrust: share of the actuator range; cost: relative).
THRUST_TOLERANCE = 1e-4
COST_TOLERANCE = 0.005
#: Our runs with linearised norms in which the Riccati recursion solved at least this share of
#: both problems' timed QPs run the same computation whatever back-end they were given (it
#: solves the rest: on paper-w2, Problem 1's re-iterations right after the cold start, 2 of a
#: run's 199 QPs): their step times differ by the machine's noise, and the least of their
#: medians, taken as "the fastest back-end", would be biased low by the selection (about 3 %
#: among three such runs). They are pooled into one entry (:func:`pooled_summary`).
SAME_COMPUTATION_SHARE = 0.98


def _timed_runs(
    make: Callable[[Any], Any], sc, args: argparse.Namespace, prime_steps: int | None = None
) -> tuple[list[SimResult], list[float]]:
    """``args.repeats`` closed-loop runs of fresh controllers ``make(scenario)`` after
    ``prime_steps`` (default ``args.prime_steps``) untimed steps; returns the results and the
    build times."""
    prime_steps = args.prime_steps if prime_steps is None else prime_steps
    if prime_steps > 0:
        prime = sc.replace(duration=min(prime_steps, sc.n_steps) * sc.dt)
        simulate(make(prime), prime)
    if args.wait_idle > 0:
        common.wait_for_idle(args.wait_idle)
    results, builds = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        ctrl = make(sc)
        builds.append(float(getattr(ctrl, "build_time_s", time.perf_counter() - t0)))
        mon = common.LoadMonitor()
        res = simulate(ctrl, sc, paced=args.paced)
        res.bench_cpu = mon.stop()  # type: ignore[attr-defined]
        results.append(res)
    return results, builds


def _summary(label: str, backend: str, norms: str, results: list[SimResult], warmup: int, **extra: Any) -> dict:
    spec = BenchmarkSpec(scenario=results[0].scenario, backend=backend, norm_mode=norms, steps=results[0].n_steps)
    s = common.summarize_runs(spec, results, warmup)
    s.update(label=label, thrust=results[0].thrust.tolist(), **extra)
    return s


def _peer_maker(name: str) -> Callable[[Any], Any]:
    from sqp_tube.peers.controller import CasadiTubeMPC

    def make(s):
        return CasadiTubeMPC(s.path, config=s.controller_config(), peer=name)

    return make


def _interleaved(specs: list[BenchmarkSpec], names: list[str], sc, args: argparse.Namespace):
    """Our runs of ``specs`` and every available peer of ``names`` on ``sc``, ``args.rounds``
    times in turn (ours, then each peer; ``args.repeats`` runs each per round, the priming
    steps in the first round only), each one's runs pooled: ``(our summaries, our timings,
    peer summaries, peer timings, unavailable {name: reason})``. A peer that cannot be built
    or run is reported, not dropped."""
    from sqp_tube.peers import registry

    ours: list[list[SimResult]] = [[] for _ in specs]
    theirs: dict[str, tuple[list[SimResult], list[float]]] = {}
    idle: list[Any] = [None] * len(specs)
    unavailable: dict[str, str] = {}
    rounds = args.rounds
    for rnd in range(rounds):
        prime = args.prime_steps if rnd == 0 else 0
        for i, spec in enumerate(specs):
            idle[i] = common.wait_for_idle(args.wait_idle) if args.wait_idle > 0 else None
            if not args.quiet:
                print(f"bench: {spec.scenario} / {spec.label}: {args.repeats} run(s), round {rnd + 1}/{rounds}",
                      flush=True)  # fmt: skip
            ours[i] += common.run_closed_loop(spec, repeats=args.repeats, prime_steps=prime)
        for name in names:
            if name in unavailable:
                continue
            reason = registry.unavailable_reason(name)
            if reason is None:
                if not args.quiet:
                    print(f"bench: {sc.name} / peer {name}, round {rnd + 1}/{rounds}", flush=True)
                try:
                    results, builds = _timed_runs(_peer_maker(name), sc, args, prime)
                except Exception as exc:  # a peer that cannot be built or run is reported, not dropped
                    reason = f"{type(exc).__name__}: {str(exc).strip().splitlines()[-1][:300]}"
            if reason is not None:
                unavailable[name] = reason
                theirs.pop(name, None)
                common.print_warning(f"peer {name} unavailable: {reason}")
                continue
            pooled = theirs.setdefault(name, ([], []))
            pooled[0].extend(results)
            pooled[1].extend(builds)
    our_summaries, our_timings = [], []
    for spec, results, waited in zip(specs, ours, idle, strict=True):
        summary, timing = summarize_spec(spec, results, args.warmup, waited)
        our_summaries.append(summary)
        our_timings.append(timing)
    peer_summaries, peer_timings = [], []
    for name, (results, builds) in theirs.items():
        peer = registry.get(name)
        norms = "squared norms" if peer.form == "squared" else "smoothed cut + box"
        label = f"CasADi {name} ({peer.description})"
        peer_summaries.append(
            _summary(
                label, peer.backend_name, norms, results, args.warmup, peer=name, converged=peer.converged,
                build_time_s=builds,
            )
        )  # fmt: skip
        peer_timings.append(common.pooled_timing(results, args.warmup))
    return our_summaries, our_timings, peer_summaries, peer_timings, unavailable


def _reference_run(sc, args: argparse.Namespace):
    """Our SQP iterated to convergence with exact cones on Clarabel."""
    from sqp_tube.config import TubeMPCConfig
    from sqp_tube.controller import TubeMPC

    def make(s):
        cfg = s.controller_config(TubeMPCConfig(sqp_iterations=100, norm_mode="soc"))
        return TubeMPC(s.path, config=cfg, backend="clarabel")

    if not args.quiet:
        print(f"bench: {sc.name} / reference (our converged SQP, cones)", flush=True)
    results, _ = _timed_runs(make, sc, args)
    return _summary(REFERENCE_LABEL, "clarabel", "soc", results, args.warmup, reference=True)


def compare(ours: list[dict], peers: list[dict]) -> list[dict]:
    """Ratio of each peer's step time to each of ours (median, p99), of the peer's
    Problem 2 solve (its ``nlpsol`` call's wall time: one ``sqpmethod`` iteration for the
    RTI peers) to our feedback phase (median: measurement → thrust, Problem 2's QP
    included), and the cost difference ``(J_ours − J_peer) / J_peer``."""
    rows = []
    for p in peers:
        for o in ours:
            po, oo = p["latency_ms"]["total"], o["latency_ms"]["total"]
            p2, fb = p["latency_ms"].get("p2_qp"), o["latency_ms"].get("feedback")
            rows.append(
                {
                    "peer": p["label"],
                    "peer_name": p.get("peer"),
                    "ours": o["label"],
                    "speedup_median": po["median"] / oo["median"],
                    "speedup_p99": po["p99"] / oo["p99"],
                    "speedup_mean": po["mean"] / oo["mean"],
                    "feedback_speedup_median": (
                        p2["median"] / fb["median"] if p2 and fb and fb.get("median") else None
                    ),
                    "cost_ours": o["closed_loop_cost"],
                    "cost_peer": p["closed_loop_cost"],
                    "cost_difference": (o["closed_loop_cost"] - p["closed_loop_cost"]) / p["closed_loop_cost"],
                }
            )
    return rows


def fastest(ours: list[dict]) -> dict:
    """Our run with the smallest median step."""
    return min(ours, key=lambda r: r["latency_ms"]["total"]["median"])


def same_computation(ours: list[dict]) -> list[int]:
    """Indices of our runs that compute the same steps: linearised norms, and at least
    :data:`SAME_COMPUTATION_SHARE` of both problems' timed QPs solved by the Riccati recursion
    (the back-end then solves almost nothing). Fewer than two: none."""
    same = []
    for i, r in enumerate(ours):
        it, n = r["qp_iterations"], r["steps_timed"]
        lq1, lq2 = it.get("p1_lq"), it.get("p2_lq")
        if r["norm_mode"] == "linearized" and lq1 is not None and lq2 is not None and n > 0:
            if min(lq1, lq2) >= SAME_COMPUTATION_SHARE * n:
                same.append(i)
    return same if len(same) >= 2 else []


def pooled_summary(runs: list[dict], timings: list[dict[str, np.ndarray]]) -> dict:
    """One entry for the runs ``runs`` of the same computation (:func:`same_computation`): their
    steps pooled (``timings``: each run's :func:`~sqp_tube.benchmarks.common.pooled_timing`), the
    closed-loop cost the mean of theirs, the fallbacks summed; labelled with their back-ends."""
    from sqp_tube.metrics import percentiles_ms

    keys = timings[0].keys()
    pooled = {k: np.concatenate([t[k] for t in timings]) for k in keys}
    return {
        "label": "Riccati solves, linearized (pooled: " + ", ".join(r["backend"] for r in runs) + ")",
        "backend": "+".join(r["backend"] for r in runs),
        "norm_mode": "linearized",
        "pooled_from": [r["label"] for r in runs],
        "steps_timed": int(pooled["total"].size),
        "latency_ms": {k: percentiles_ms(v) for k, v in pooled.items()},
        "qp_iterations": {
            "p1_median": float(np.median([r["qp_iterations"]["p1_median"] for r in runs])),
            "p2_median": float(np.median([r["qp_iterations"]["p2_median"] for r in runs])),
            "p1_lq": sum(r["qp_iterations"]["p1_lq"] for r in runs),
            "p2_lq": sum(r["qp_iterations"]["p2_lq"] for r in runs),
        },
        "closed_loop_cost": float(np.mean([r["closed_loop_cost"] for r in runs])),
        "closed_loop_cost_runs": [c for r in runs for c in r["closed_loop_cost_runs"]],
        "fallbacks": int(sum(r["fallbacks"] for r in runs)),
        "tube_containment_share": min(r["tube_containment_share"] for r in runs),
        "others_cores_max": max((r.get("others_cores_max") or 0.0) for r in runs),
    }


def agreement(peers: list[dict], reference: dict | None, tau_range: np.ndarray) -> dict:
    """fatrop against IPOPT (largest thrust difference over the actuator range, cost) and
    each converged run against ``reference`` (relative cost difference)."""
    by = {p.get("peer"): p for p in peers}
    out: dict[str, Any] = {"thrust_tolerance": THRUST_TOLERANCE, "cost_tolerance": COST_TOLERANCE}
    if "ipopt" in by and "fatrop" in by:
        d = np.abs(np.asarray(by["fatrop"]["thrust"]) - np.asarray(by["ipopt"]["thrust"])) / tau_range
        c_f, c_i = by["fatrop"]["closed_loop_cost"], by["ipopt"]["closed_loop_cost"]
        out["fatrop_vs_ipopt"] = {
            "max_thrust_difference_share": float(d.max()),
            "cost_difference": (c_f - c_i) / c_i,
            "agree": bool(d.max() <= THRUST_TOLERANCE),
        }
    if reference is not None:
        c_ref = reference["closed_loop_cost"]
        out["reference_cost"] = c_ref
        out["vs_reference"] = {
            name: {
                "cost_difference": (p["closed_loop_cost"] - c_ref) / c_ref,
                "agree": bool(abs(p["closed_loop_cost"] - c_ref) <= COST_TOLERANCE * abs(c_ref)),
            }
            for name, p in by.items()
            if p.get("converged")
        }
    return out


def _scenario_block(name: str, ours_names: list[str], peers: list[str], args: argparse.Namespace):
    import solvers

    specs = []
    for b in ours_names:
        for mode in ("linearized", "soc") if solvers.get(b).supports_cones else ("linearized",):
            specs.append(
                BenchmarkSpec(
                    scenario=name, backend=b, norm_mode=mode, prediction_hold=args.prediction_hold, steps=args.steps,
                    paced=args.paced,
                )
            )
    sc = specs[0].build_scenario()
    ours, t_ours, theirs, t_theirs, unavailable = _interleaved(specs, peers, sc, args)
    reference = None if args.no_reference else _reference_run(sc, args)
    from sqp_tube.params import AUVParams

    p = AUVParams()
    # runs of the same computation count as one (the least of their noisy medians is biased)
    same = same_computation(ours)
    candidates = [r for i, r in enumerate(ours) if i not in same]
    pooled = None
    if same:
        pooled = pooled_summary([ours[i] for i in same], [t_ours[i] for i in same])
        candidates.append(pooled)
    block = {
        "scenario": common.scenario_info(sc),
        "ours": ours,
        "peers": theirs,
        "unavailable": unavailable,
        "reference": reference,
        "pooled_ours": pooled,
        "fastest_ours": fastest(candidates)["label"],
        "comparison": compare(ours + ([pooled] if pooled else []), theirs),
        "agreement": agreement(theirs, reference, p.tau_max - p.tau_min),
    }
    series = [(r["label"], t) for r, t in zip(ours + theirs, t_ours + t_theirs, strict=True)]
    return block, series, sc


def run(args: argparse.Namespace) -> int:
    """Entry point of ``sqp-tube bench peer``."""
    import solvers
    from sqp_tube.benchmarks import peer_report
    from sqp_tube.peers import registry
    from sqp_tube.peers.converged import FATROP_OPTIONS, IPOPT_OPTIONS

    t_start = time.perf_counter()
    peers = [p.strip() for p in (args.peers or ",".join(registry.PEERS)).split(",") if p.strip()]
    for p in peers:
        if p not in registry.PEERS:
            raise BenchError(f"unknown peer {p!r}; known: {', '.join(registry.PEERS)}")
    if args.prediction_hold != "error_input":
        raise BenchError("the peers predict with the error input held: use --prediction-hold error_input")
    names = (
        check_backends(args.backends.split(","))
        if args.backends
        else [b for b in DEFAULT_OURS if b in solvers.available()]
    )
    if not names:
        raise BenchError("none of our back-ends is available")
    scenario_names = [s.strip() for s in args.scenario.split(",") if s.strip()]
    env = common.environment()
    blocks, files = [], []
    out = FilePath(args.out)
    for name in scenario_names:
        block, series, sc = _scenario_block(name, names, peers, args)
        blocks.append(block)
        if not args.no_plot and plots.have_matplotlib():
            files.append(plots.plot_latency(series, out / f"peer-{name}.png", sc.dt, f"ours vs CasADi peers — {name}"))
    payload = {
        "benchmark": "peer",
        "settings": {
            "scenarios": scenario_names,
            "peers": peers,
            "repeats": args.repeats,
            "rounds": args.rounds,
            "paced": bool(args.paced),
            "warmup_steps_excluded_per_run": args.warmup,
            "prime_steps_untimed": args.prime_steps,
            "ipopt_options": dict(IPOPT_OPTIONS),
            "fatrop_options": dict(FATROP_OPTIONS),
        },
        "scenarios": blocks,
        "environment": env,
        "load_after": common.machine_load(),
        "wall_time_s": time.perf_counter() - t_start,
    }
    files.insert(0, common.write_json(out / "peer.json", payload))
    for block in blocks:
        path = out / f"peer-{block['scenario']['name']}.md"
        path.write_text(peer_report.scenario_markdown(block, payload), encoding="utf-8")
        files.append(path)
    md = peer_report.summary_markdown(payload)
    (out / "peer.md").write_text(md, encoding="utf-8")
    files.append(out / "peer.md")
    print(md.split("## Provenance")[0])
    print(f"wall time {payload['wall_time_s']:.0f} s; wrote: " + ", ".join(str(f) for f in files))
    return 0
