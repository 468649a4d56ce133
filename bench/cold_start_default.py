"""The default cold start ``cold_start="converge"`` against the former ``"schedule"`` (not a test).

Usage::

    python bench/cold_start_default.py [--out DIR]

For paper-w1 and paper-w2, OSQP (cut + box) and Clarabel (exact cones), each cold start:
the first plan's set excess, the first step's time (3 runs), the 20 s closed loop's cost
against the converged NLP's (Clarabel with cones, 100 SQP iterations a step: 4.4976 /
5.8163, ``docs/results/cold-start.md``), fallbacks, rescues, the tracking after 2 s and the
later steps' median and largest time. Writes ``cold_start_default.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import numpy as np  # noqa: E402

from sqp_tube import TubeMPC  # noqa: E402
from sqp_tube.scenarios import paper_w1, paper_w2  # noqa: E402
from sqp_tube.simulation import simulate  # noqa: E402

#: Closed-loop cost of the converged NLP (docs/results/cold-start.md, "Must-show 6").
NLP_COST = {"paper-w1": 4.4976, "paper-w2": 5.8163}


def measure(scenario, backend: str, norm_mode: str, cold_start: str, repeats: int = 3) -> dict:
    """One configuration: ``repeats`` closed-loop runs (the first step of each timed)."""
    cfg = scenario.controller_config().replace(norm_mode=norm_mode, cold_start=cold_start)
    first = []
    for _ in range(repeats):
        ctrl = TubeMPC(scenario.path, config=cfg, backend=backend)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # (fallback warnings are counted below)
            res = simulate(ctrl, scenario)
        first.append(res.records[0].total_s * 1e3)
    probe = TubeMPC(scenario.path, config=cfg, backend=backend)
    probe.step(0.0, scenario.initial_state())
    m = res.metrics()
    later = np.array([r.total_s for r in res.records[1:]]) * 1e3
    return {
        "scenario": scenario.name, "backend": backend, "norm_mode": norm_mode, "cold_start": cold_start,
        "first_plan_excess": float(probe.p1.set_excess(probe.p1.z)),
        "first_step_ms": first,
        "closed_loop_cost": m["closed_loop_cost"],
        "cost_vs_nlp": m["closed_loop_cost"] / NLP_COST[scenario.name] - 1.0,
        "fallbacks": m["fallbacks"], "p1_rescues": m["p1_rescues"],
        "rms_after_2s": m["rms_x_e_after_2s"] + m["rms_y_e_after_2s"] + m["rms_psi_e_after_2s"],
        "later_step_median_ms": float(np.median(later)), "later_step_max_ms": float(later.max()),
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("bench_results/cold_start_default"))
    args = ap.parse_args(argv)
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)  # as the benchmarks (bench/README.md, "BLAS threads")
    except ImportError:
        pass
    rows = []
    for sc in (paper_w1(), paper_w2()):
        for backend, mode in (("osqp", "linearized"), ("clarabel", "soc")):
            for cold_start in ("schedule", "converge"):
                row = measure(sc, backend, mode, cold_start)
                rows.append(row)
                print(
                    f"{row['scenario']} {backend} {cold_start}: excess {row['first_plan_excess']:.4f}, first step "
                    f"{', '.join(f'{t:.1f}' for t in row['first_step_ms'])} ms, cost {100 * row['cost_vs_nlp']:+.2f} % "
                    f"vs NLP, {row['fallbacks']} fallbacks, largest later step {row['later_step_max_ms']:.2f} ms"
                )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "cold_start_default.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
