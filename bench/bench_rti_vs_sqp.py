"""RTI (one QP per step) against the converged SQP: closed-loop cost and latency.

Usage: ``python bench/bench_rti_vs_sqp.py [--scenario paper-w1] [--iterations 15]``.
Runs the scenario twice with Clarabel (tight, deterministic), once with
``sqp_iterations=1`` and once with ``sqp_iterations=N``, and prints the
closed-loop cost of both, their ratio, the median step time and how many
steps the SQP ended at its iteration cap (not converged to ``sqp_tol``). Both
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
    args = ap.parse_args()
    sc = scenarios.get(args.scenario)
    rows = []
    cold = max(args.cold_start_iterations, args.iterations)
    for iters in (1, args.iterations):
        cfg = sc.controller_config().replace(
            sqp_iterations=iters, sqp_tol=1e-9, qp_time_limit=None, norm_mode=args.norm_mode,
            cold_start_iterations=cold,
        )
        res = simulate(TubeMPC(sc.path, config=cfg, backend=args.backend), sc)
        m = res.metrics()
        step = np.median(res.columns["total_s"][1:]) * 1e3
        capped = sum(
            int(np.sum(res.columns[f"{p}_sqp_iterations"][1:] >= iters)) for p in ("p1", "p2")
        ) if iters > 1 else 0
        rows.append((iters, m["closed_loop_cost"], m["fallbacks"], step, capped, 2 * (res.n_steps - 1)))
    print("| sqp_iterations | closed-loop cost | fallbacks | median step (ms) | solves at the cap |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]:.5f} | {r[2]} | {r[3]:.2f} | {r[4]} of {r[5]} |")
    print(f"RTI / converged cost ratio: {rows[0][1] / rows[1][1]:.4f}")


if __name__ == "__main__":
    main()
