"""The step budget under faults that spend the whole QP time limit (not a test).

Usage::

    python bench/budget_faults.py [--backend osqp] [--budget 0.002] [--steps 200] [--p2-backend] [--out DIR]

For paper-w1 and paper-w2: a controller with ``step_budget`` whose back-ends (one per
problem) are wrapped by :class:`solvers.faults.FaultInjectingBackend` in mode
``spend_time_limit`` — a faulty solve is busy for its whole time limit and then reports
``time_limit`` — on 10 % of the solves (one run), and on every solve during a 1 s
burst, steps 60–69, and on none outside it (another run). Every run starts with
:meth:`sqp_tube.TubeMPC.initialize`. Reported per run:
the largest step time (the first step included), p99.9 and median, the steps over the
budget and over budget + 0.2 ms, the steps flagged ``budget``, whether every thrust
was finite and inside the limits, and the tracking (sum of RMS x_e + y_e + ψ_e over the
last 5 s) against the same run without faults. The faults are the back-ends': a QP that
Problem 2's Riccati solve takes (``TubeMPCConfig.p2_lq_solve``, the default with the
linearised norms; all but a few), or with exact cones its compiled interior point (all but
the first step's), never reaches them. ``--p2-backend`` gives every Problem 2
QP to the faulty back-end (``p2_lq_solve=False``): the faults then hit every step's. Writes
``budget_faults.json`` and ``budget_faults.md`` with the machine's load and the CPU other
programs used.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import numpy as np  # noqa: E402

import solvers  # noqa: E402
from solvers.faults import FaultInjectingBackend  # noqa: E402
from sqp_tube import TubeMPC, scenarios  # noqa: E402
from sqp_tube.benchmarks import common  # noqa: E402
from sqp_tube.markdown import fmt, markdown_table  # noqa: E402
from sqp_tube.model import error_state  # noqa: E402
from sqp_tube.plant import Plant  # noqa: E402

BURST = range(60, 70)
ALLOWANCE_S = common.BUDGET_ALLOWANCE_S


def run(scenario: str, backend: str, budget: float, steps: int, faults: str, p2_lq: bool = True) -> dict:
    """One closed loop; ``faults`` is ``"none"``, ``"10 %"`` or ``"1 s burst"``; ``p2_lq``:
    ``TubeMPCConfig.p2_lq_solve``."""
    sc = scenarios.get(scenario).replace(duration=steps * 0.1)
    made: list[FaultInjectingBackend] = []

    def factory():
        made.append(
            FaultInjectingBackend(solvers.get(backend, time_limit=0.05), 0.0,
                                  modes=("spend_time_limit",), seed=len(made))
        )  # fmt: skip
        return made[-1]

    norm = "soc" if backend == "clarabel" else "linearized"
    cfg = sc.controller_config().replace(norm_mode=norm, step_budget=budget, p2_lq_solve=p2_lq)
    ctrl = TubeMPC(sc.path, config=cfg, backend=factory)
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    ctrl.initialize(0.0, x)
    mon = common.LoadMonitor()
    errs, ok = [], True
    records = []  # (read after the run: each call completes the record before it, as in a loop reading none)
    for k in range(sc.n_steps):
        for b in made:
            b.rate = {"none": 0.0, "10 %": 0.1, "1 s burst": 1.0 if k in BURST else 0.0}[faults]
        t = k * sc.dt
        tau = ctrl.step(t, x)
        records.append(ctrl.latest_record(complete=False))
        ok &= bool(np.all(np.isfinite(tau)))
        ok &= bool(np.all(tau >= ctrl.params.tau_min) and np.all(tau <= ctrl.params.tau_max))
        errs.append(error_state(x, sc.path.reference(t)))
        x = plant.step(x, tau, t, sc.dt)
    ctrl.last  # noqa: B018  (the last record, completed)
    total = np.array([rec.thrust_s for rec in records])  # each call's latency: what the budget bounds
    flagged = sum("budget" in rec.fallback_reason for rec in records)
    errs = np.array(errs)
    tail = slice(max(sc.n_steps - 50, 0), sc.n_steps)
    return {
        "scenario": scenario,
        "backend": backend,
        "faults": faults,
        "p2_lq_solve": p2_lq,
        "budget_s": budget,
        "max_ms": float(total.max() * 1e3),
        "p999_ms": float(np.percentile(total, 99.9) * 1e3),
        "median_ms": float(np.median(total) * 1e3),
        "over_budget": int(np.sum(total > budget)),
        "over_allowance": int(np.sum(total > budget + ALLOWANCE_S)),
        "flagged_budget": flagged,
        "faults_injected": int(sum(b.faults for b in made)),
        "thrust_ok": ok,
        "rms_last_5s": float(np.sqrt(np.mean(errs[tail, :3] ** 2, axis=0)).sum()),
        "cpu": mon.stop(),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="osqp")
    ap.add_argument("--budget", type=float, default=None, help="seconds (default: 2 ms OSQP, 4 ms Clarabel)")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--p2-backend", action="store_true", help="every Problem 2 QP to the faulty back-end")
    ap.add_argument("--out", default="bench_results/budget_faults")
    args = ap.parse_args()
    budget = args.budget or (0.004 if args.backend == "clarabel" else 0.002)
    rows = [
        run(sc, args.backend, budget, args.steps, faults, p2_lq=not args.p2_backend)
        for sc in ("paper-w1", "paper-w2")
        for faults in ("none", "10 %", "1 s burst")
    ]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = common.environment()
    (out / "budget_faults.json").write_text(json.dumps({"runs": rows, "environment": env}, indent=2, default=str))
    table = markdown_table(
        ["scenario", "faults", "budget ms", "max ms (first incl.)", "p99.9 ms", "median ms", "> budget",
         "> budget + 0.2 ms", "flagged budget", "faults", "thrust finite, in limits", "RMS last 5 s", "others' CPU"],
        [[r["scenario"], r["faults"], fmt(r["budget_s"] * 1e3), fmt(r["max_ms"]),
          fmt(r["p999_ms"]), fmt(r["median_ms"]), r["over_budget"], r["over_allowance"], r["flagged_budget"],
          r["faults_injected"], "yes" if r["thrust_ok"] else "NO", fmt(r["rms_last_5s"], ".4f"),
          fmt(r["cpu"].get("others_cores"), ".2f")] for r in rows],
    )  # fmt: skip
    which = "every Problem 2 QP to the back-end" if args.p2_backend else "Problem 2's Riccati solve first (default)"
    (out / "budget_faults.md").write_text(f"# Step budget under faults ({args.backend}; {which})\n\n{table}\n")
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
