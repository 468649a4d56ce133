"""OSQP's ADMM settings of one problem against its iterations and the closed loop (not a test).

Usage::

    python bench/admm_settings.py [--problem p1|p2] [--set alpha=1.4,rho=0.06 ...]
                                  [--scenarios paper-w1,paper-w2] [--holds error_input,thrust]
                                  [--first 10] [--out FILE]

For each scenario and prediction hold, the closed loop after ``initialize()`` (OSQP, cut +
box norms) with the problem's OSQP options as shipped, then with each ``--set`` (OSQP
setting names and values, on top of that problem's shipped options: the back-end its class
builds, ``ShootingProblem.osqp_backend`` — ``solvers.osqp_.MPC_DEFAULTS`` and
``sqp_tube.nominal.P1_OSQP_OPTIONS`` or ``sqp_tube.ancillary.P2_OSQP_OPTIONS``). Reported
per run: the problem's ADMM iterations per step (median and mean over the steps after the
first; at the first step, the sum over the next ``--first`` steps, where the linearised QPs
settle from the exact-cone first plan, and the most at any one step after the first),
fallbacks, the closed-loop cost against the as-shipped run's and the largest thrust
difference from it (N). The iteration counts do not depend on the machine's speed; the
median step time (µs) is given for orientation only (``sqp-tube bench latency`` measures).
It chose Problem 1's and Problem 2's over-relaxation and Problem 1's first ρ
(``docs/results/osqp-scaling.md``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import numpy as np  # noqa: E402

from sqp_tube import scenarios  # noqa: E402
from sqp_tube.ancillary import AncillaryProblem  # noqa: E402
from sqp_tube.benchmarks.common import parse_settings  # noqa: E402
from sqp_tube.controller import TubeMPC  # noqa: E402
from sqp_tube.markdown import StreamedTable  # noqa: E402
from sqp_tube.nominal import NominalProblem  # noqa: E402
from sqp_tube.simulation import simulate  # noqa: E402


def run(name: str, hold: str, problem: str, extra: dict, first: int) -> dict:
    """One closed loop with ``extra`` OSQP options in ``problem``'s back-end."""
    sc = scenarios.get(name)
    cfg = sc.controller_config().replace(prediction_hold=hold, norm_mode="linearized")
    settings = cfg.qp_settings()
    p1 = NominalProblem.osqp_backend(settings, extra if problem == "p1" else None)
    p2 = AncillaryProblem.osqp_backend(settings, extra if problem == "p2" else None)
    ctrl = TubeMPC(sc.path, config=cfg, backend=(p1, p2))
    res = simulate(ctrl, sc, initialize=True)
    every = np.asarray(res.columns[f"{problem}_iterations"], dtype=float)
    it = every[1:]
    return {
        "median": float(np.median(it)),
        "mean": float(it.mean()),
        "step0": float(every[0]),
        "first": float(it[:first].sum()),
        "max": float(it.max()),
        "fallbacks": int(res.metrics()["fallbacks"]),
        "cost": float(res.metrics()["closed_loop_cost"]),
        "tau": np.array([r.tau for r in res.records]),
        "step_us": float(np.median(np.asarray(res.columns["total_s"])[1:]) * 1e6),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--problem", default="p2", choices=("p1", "p2"))
    ap.add_argument("--set", dest="sets", action="append", default=[], help="OSQP options to try (repeatable)")
    ap.add_argument("--scenarios", default="paper-w1,paper-w2")
    ap.add_argument("--holds", default="error_input,thrust")
    ap.add_argument("--first", type=int, default=10, help="steps after the cold start summed apart")
    ap.add_argument("--out", type=Path, default=None, help="also write the table (Markdown) here")
    args = ap.parse_args(argv)
    variants = [("as shipped", {})] + [(s, parse_settings(s)) for s in args.sets]
    table = StreamedTable([
        "scenario", "prediction hold", f"{args.problem}'s OSQP options", "ADMM iterations a step: median / mean",
        "at the first step", f"over steps 1–{args.first}", "most at one step", "fallbacks",
        "closed-loop cost vs as shipped", "largest thrust difference N", "step median µs",
    ])  # fmt: skip
    for name in args.scenarios.split(","):
        for hold in args.holds.split(","):
            base = None
            for label, extra in variants:
                r = run(name, hold, args.problem, extra, args.first)
                base = base or r
                table.row([
                    name, hold, label, f"{r['median']:.0f} / {r['mean']:.1f}", f"{r['step0']:.0f}",
                    f"{r['first']:.0f}", f"{r['max']:.0f}", r["fallbacks"],
                    f"{100 * (r['cost'] / base['cost'] - 1):+.2f} %", f"{np.max(np.abs(r['tau'] - base['tau'])):.2g}",
                    f"{r['step_us']:.0f}",
                ])  # fmt: skip
    if args.out is not None:
        table.write(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
