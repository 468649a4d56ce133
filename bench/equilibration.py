"""The QP solvers' equilibration passes against their iterations and the step time (not a test).

Usage: ``python bench/equilibration.py [--backend osqp|clarabel] [--steps 300]
[--passes 1,2,3,5,10] [--holds error_input,thrust] [--problem both|p1|p2] [--out FILE]``

OSQP re-runs its Ruiz equilibration (``scaling`` passes, OSQP's default 10) on
every ``update_data_mat``, i.e. on every SQP linearisation of the tube MPC;
Clarabel equilibrates once at setup (``equilibrate_max_iter`` passes, default
10) and scales every later update with those factors. For each scenario,
prediction hold and number of passes this runs the closed loop (OSQP with
linearised norms, or Clarabel with exact cones; the scenario's configuration)
and reports: mean solver iterations of Problems 1 and 2, fallbacks, the RMS of
the position and heading error after 2 s, the median step time and, for OSQP,
the median time of a step's matrix updates. It chose the back-ends' defaults
(``solvers.osqp_.MPC_DEFAULTS``, ``solvers.clarabel_.MPC_DEFAULTS``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import numpy as np  # noqa: E402

from sqp_tube import scenarios  # noqa: E402
from sqp_tube.ancillary import AncillaryProblem  # noqa: E402
from sqp_tube.controller import TubeMPC  # noqa: E402
from sqp_tube.markdown import StreamedTable  # noqa: E402
from sqp_tube.nominal import NominalProblem  # noqa: E402
from sqp_tube.plant import Plant  # noqa: E402

#: per back-end: the setting that counts the passes, and the norm treatment run
BACKENDS = {"osqp": ("scaling", "linearized"), "clarabel": ("equilibrate_max_iter", "soc")}


def run(
    backend: str, name: str, passes: int, steps: int, hold: str = "error_input", problem: str = "both"
) -> dict[str, float]:
    """One closed loop with ``passes`` equilibration passes (in both problems, or in one only:
    ``problem="p1"`` or ``"p2"``): iterations, fallbacks, RMS, times."""
    option, mode = BACKENDS[backend]
    sc = scenarios.get(name)
    # both back-ends built here (a back-end built by the caller keeps its own options): each
    # problem's options as the controller gives them, the passes where asked
    cfg = sc.controller_config().replace(prediction_hold=hold, norm_mode=mode)
    settings = cfg.qp_settings()
    p1, p2 = (
        cls.named_backend(backend, settings, {option: passes} if problem in ("both", which) else {})
        for cls, which in ((NominalProblem, "p1"), (AncillaryProblem, "p2"))
    )
    ctrl = TubeMPC(sc.path, config=cfg, backend=(p1, p2))
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    exts = [p.ws.backend._ext for p in (ctrl.p1, ctrl.p2)] if backend == "osqp" else []
    x = sc.initial_state()
    step_ns, update_us = [], []
    for k in range(min(sc.n_steps, steps)):
        t = k * sc.dt
        t0 = time.perf_counter_ns()
        tau = ctrl.step(t, x)
        step_ns.append(time.perf_counter_ns() - t0)
        update_us.append(sum(e.info.update_time for e in exts) * 1e6)
        x = plant.step(x, tau, t, sc.dt)
    h = ctrl.history
    e = h.column("error_state")[int(round(2.0 / sc.dt)) :, :3]
    return {
        "p1_iter": float(h.column("p1_iterations")[1:].mean()),
        "p2_iter": float(h.column("p2_iterations")[1:].mean()),
        "fallbacks": int(h.column("fallback").sum()),
        "rms": float(np.sqrt((e**2).sum(axis=1).mean())),
        "step_us": float(np.median(step_ns[1:]) / 1e3),
        "update_us": float(np.median(update_us[1:])) if exts else float("nan"),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", default="osqp", choices=tuple(BACKENDS))
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--passes", default="1,2,3,5,10")
    ap.add_argument("--holds", default="error_input,thrust", help="prediction holds to run")
    ap.add_argument("--problem", default="both", choices=("both", "p1", "p2"),
                    help="the passes in both problems, or in one only (the other as configured)")
    ap.add_argument("--out", type=Path, default=None, help="also write the table (Markdown) here")
    args = ap.parse_args(argv)
    passes = [int(p) for p in args.passes.split(",")]
    table = StreamedTable([
        "scenario", "prediction hold", BACKENDS[args.backend][0], "P1 / P2 solver iterations (mean)", "fallbacks",
        "RMS x+y+ψ after 2 s", "step median µs", "matrix updates µs (P1 + P2)",
    ])  # fmt: skip
    for name in scenarios.names():
        for hold in args.holds.split(","):
            for s in passes:
                r = run(args.backend, name, s, args.steps, hold, args.problem)
                table.row([
                    name, hold, s, f"{r['p1_iter']:.1f} / {r['p2_iter']:.1f}", r["fallbacks"], f"{r['rms']:.4f}",
                    f"{r['step_us']:.0f}", f"{r['update_us']:.0f}",
                ])  # fmt: skip
    if args.out is not None:
        table.write(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
