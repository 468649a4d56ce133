"""Problem 2's Clarabel settings against the closed loop and the step time (not a test).

Usage::

    python bench/clarabel_settings.py [--set KEY=V,KEY=V ...] [--scenarios paper-w1,paper-w2]
                                      [--holds error_input,thrust] [--out FILE]

For each scenario and prediction hold, the controller as shipped (Clarabel with exact cones;
Problem 2's options :data:`sqp_tube.ancillary.P2_CLARABEL_OPTIONS` over
:data:`solvers.clarabel_.MPC_DEFAULTS`) and one more per ``--set``, whose Clarabel settings
(names and values, as Python literals) replace those of Problem 2 only. The controllers run
the scenario side by side, each with its own plant, and at every instant their steps are
timed one after the other, in an order that rotates from step to step, so that all of them
see the same phase of the machine. Reported per variant: Problem 2's interior-point
iterations (mean, most), its QPs not solved, fallbacks, the RMS of the position error after
2 s, the largest thrust (N) and tube-size differences from the shipped run, and the median
step time (µs) with its difference from the shipped run's (the median of the per-step
differences). It chose ``P2_CLARABEL_OPTIONS`` and the ``direct_solve_method`` of
``MPC_DEFAULTS`` (``docs/results/hot-path-limits.md``, tenth session).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import numpy as np  # noqa: E402

from sqp_tube import scenarios  # noqa: E402
from sqp_tube.ancillary import AncillaryProblem  # noqa: E402
from sqp_tube.benchmarks.common import parse_settings  # noqa: E402
from sqp_tube.controller import TubeMPC  # noqa: E402
from sqp_tube.markdown import StreamedTable  # noqa: E402
from sqp_tube.nominal import NominalProblem  # noqa: E402
from sqp_tube.plant import Plant  # noqa: E402


def controller(sc, hold: str, extra: dict | None) -> TubeMPC:
    """The scenario's controller with exact cones, ``extra`` over Problem 2's Clarabel settings
    (None: as shipped)."""
    cfg = sc.controller_config().replace(prediction_hold=hold, norm_mode="soc")
    settings = cfg.qp_settings()
    p1 = NominalProblem.named_backend("clarabel", settings)
    p2 = AncillaryProblem.named_backend("clarabel", settings, extra)
    return TubeMPC(sc.path, config=cfg, backend=(p1, p2))


def run(name: str, hold: str, variants: list[dict | None]) -> list[dict]:
    """The side-by-side closed loops of one scenario and hold."""
    sc = scenarios.get(name)
    ctrls = [controller(sc, hold, v) for v in variants]
    plants = [Plant(c.params, sc.disturbance, sc.plant_substeps) for c in ctrls]
    xs = [sc.initial_state() for _ in ctrls]
    ns = np.zeros((len(ctrls), sc.n_steps))
    taus = np.zeros((len(ctrls), sc.n_steps, 3))
    for k in range(sc.n_steps):
        t = k * sc.dt
        for j in np.roll(np.arange(len(ctrls)), k):
            t0 = time.perf_counter_ns()
            taus[j, k] = ctrls[j].step(t, xs[j])
            ns[j, k] = time.perf_counter_ns() - t0
            xs[j] = plants[j].step(xs[j], taus[j, k], t, sc.dt)
    out = []
    size0 = np.asarray(ctrls[0].history.column("tube_size"))
    for j, c in enumerate(ctrls):
        h = c.history
        e = h.column("error_state")[int(round(2.0 / sc.dt)) :, :3]
        it = np.asarray(h.column("p2_iterations")[1:], dtype=float)
        out.append({
            "p2_iter": float(it.mean()), "p2_max": int(it.max()),
            "not_solved": int(sum(s != "solved" for s in h.column("p2_status"))),
            "fallbacks": int(np.sum(h.column("fallback"))), "rms": float(np.sqrt((e**2).sum(axis=1).mean())),
            "dtau": float(np.abs(taus[j] - taus[0]).max()),
            "dS": float(np.abs(np.asarray(h.column("tube_size")) - size0).max()),
            "step_us": float(np.median(ns[j, 1:]) / 1e3), "dstep_us": float(np.median(ns[j, 1:] - ns[0, 1:]) / 1e3),
        })  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", action="append", default=[], help="Problem 2's Clarabel settings of one variant")
    ap.add_argument("--scenarios", default=",".join(scenarios.names()))
    ap.add_argument("--holds", default="error_input,thrust")
    ap.add_argument("--out", type=Path, default=None, help="also write the table (Markdown) here")
    args = ap.parse_args(argv)
    variants = [None, *(parse_settings(v) for v in args.set)]
    labels = ["as shipped", *args.set]
    table = StreamedTable([
        "scenario", "prediction hold", "Problem 2's settings", "P2 IPM iterations mean / most", "P2 not solved",
        "fallbacks", "RMS x+y+ψ after 2 s", "|Δ thrust| max N", "|Δ tube size| max", "step median µs",
        "Δ step median µs",
    ])  # fmt: skip
    warnings.simplefilter("ignore")  # (the scenarios' own warnings: first plans outside their sets)
    for name in args.scenarios.split(","):
        for hold in args.holds.split(","):
            for label, r in zip(labels, run(name, hold, variants), strict=True):
                table.row([
                    name, hold, label, f"{r['p2_iter']:.2f} / {r['p2_max']}", r["not_solved"], r["fallbacks"],
                    f"{r['rms']:.6f}", f"{r['dtau']:.2e}", f"{r['dS']:.1e}", f"{r['step_us']:.0f}",
                    f"{r['dstep_us']:+.0f}",
                ])  # fmt: skip
    if args.out is not None:
        table.write(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
