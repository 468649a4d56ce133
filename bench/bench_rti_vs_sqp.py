"""RTI (one QP per step) against the converged SQP: closed-loop cost and latency.

Usage: ``python bench/bench_rti_vs_sqp.py [--scenario paper-w1] [--iterations 15]``.
Runs the scenario twice with Clarabel (tight, deterministic), once with
``sqp_iterations=1`` and once with ``sqp_iterations=N``, and prints the
closed-loop cost of both, their ratio, the median step time and how many
steps the SQP ended at its iteration cap (not converged to ``sqp_tol``) and
how many solves took more than one QP (in the RTI run: Problem 1 after a plan
that needed slack, ``nominal_reiterate_tol``; ``--no-reiterate`` turns that
off for a one-QP-per-step RTI everywhere after the cold start). Both
runs start from the same cold start (``max(--cold-start-iterations, N)`` SQP
iterations on the first step), so the comparison is RTI against SQP on the
steps after it.
"""

from __future__ import annotations

import argparse

import numpy as np

from sqp_tube import scenarios
from sqp_tube.controller import TubeMPC
from sqp_tube.simulation import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="paper-w1", choices=scenarios.names())
    ap.add_argument("--iterations", type=int, default=15)
    ap.add_argument("--backend", default="clarabel")
    ap.add_argument("--norm-mode", default="linearized", choices=("linearized", "soc"))
    ap.add_argument(
        "--cold-start-iterations", type=int, default=40,
        help="SQP iterations of the cold first step, the same for both runs (default 40)",
    )
    ap.add_argument(
        "--no-reiterate", action="store_true",
        help="RTI run with nominal_reiterate_tol=None: one QP per problem on every warm step",
    )
    args = ap.parse_args()
    sc = scenarios.get(args.scenario)
    rows = []
    cold = max(args.cold_start_iterations, args.iterations)
    for iters in (1, args.iterations):
        cfg = sc.controller_config().replace(
            sqp_iterations=iters, sqp_tol=1e-9, qp_time_limit=None, norm_mode=args.norm_mode,
            cold_start_iterations=cold, cold_start="schedule",  # (the same cold start for both, as measured)
        )
        if args.no_reiterate:
            cfg = cfg.replace(nominal_reiterate_tol=None)
        res = simulate(TubeMPC(sc.path, config=cfg, backend=args.backend), sc)
        m = res.metrics()
        step = np.median(res.columns["total_s"][1:]) * 1e3
        it1, it2 = res.columns["p1_sqp_iterations"][1:], res.columns["p2_sqp_iterations"][1:]
        capped = int(np.sum(it1 >= iters) + np.sum(it2 >= iters)) if iters > 1 else 0
        multi = int(np.sum(it1 > 1) + np.sum(it2 > 1))
        rows.append((iters, m["closed_loop_cost"], m["fallbacks"], step, capped, multi, it1.size + it2.size))
    print(
        "| sqp_iterations | closed-loop cost | fallbacks | median step (ms) "
        "| solves at the cap | solves with > 1 QP |"
    )
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]:.5f} | {r[2]} | {r[3]:.2f} | {r[4]} of {r[6]} | {r[5]} of {r[6]} |")
    print(f"RTI / converged cost ratio: {rows[0][1] / rows[1][1]:.4f}")


if __name__ == "__main__":
    main()
