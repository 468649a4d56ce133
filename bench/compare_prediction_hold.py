"""The paper's error-input prediction against the thrust hold (SPEC §7, issue 9).

Usage: ``python bench/compare_prediction_hold.py [--backend clarabel] [--repeats 3]``.

Prints three Markdown tables:

1. one-step prediction against the undisturbed plant (10-substep RK4, thrust held)
   along the paper's ω1 closed loop, for the error-input hold and for the thrust
   hold with 1 … 10 RK4 substeps;
2. for paper-w1 and paper-w2 with each ``prediction_hold``: tube containment, RMS
   tracking errors, the largest slack, fallbacks and closed-loop cost;
3. latency of both options: median / p99 of ``total_s`` and ``p2_preparation_s``
   (the first, cold step excluded; steps of all repeats pooled).

Then the machine, CPU and library versions. Not a test: wall times depend on the machine.
"""

from __future__ import annotations

import argparse
import os
import timeit

import numpy as np

from sqp_tube import model, provenance, scenarios
from sqp_tube.config import TubeMPCConfig
from sqp_tube.controller import TubeMPC
from sqp_tube.discretization import half_step_times, rk4_error_input, rk4_thrust_hold
from sqp_tube.markdown import fmt
from sqp_tube.params import AUVParams
from sqp_tube.plant import Plant
from sqp_tube.simulation import simulate

HOLDS = ("error_input", "thrust")
SUBSTEPS = (1, 2, 3, 4, 5, 6, 8, 10)


def one_step_table(res, params) -> str:
    """Prediction of each closed-loop interval against the undisturbed plant."""
    sc = scenarios.paper_w1()
    path, dt = sc.path, sc.dt
    X, U, t = res.error_states[:-1], res.error_inputs, res.times
    plant = Plant(params, None, substeps=10)
    ref = path.reference(t)
    x = model.vehicle_state(X, ref)
    tau = model.thrust(X, U, ref, params)
    truth = model.error_state(
        np.array([plant.step(x[k], tau[k], t[k], dt) for k in range(len(t))]), path.reference(t + dt)
    )
    rows = []
    r_half = path.reference(half_step_times(0.0, dt, len(t))).r_m
    pred = rk4_error_input(X, U, r_half, dt, False)[0]
    rows.append(("error input (paper)", "1", pred))
    for m in SUBSTEPS:
        ref_half = path.reference(half_step_times(0.0, dt / m, len(t) * m))
        rows.append(("thrust", str(m), rk4_thrust_hold(X, U, ref_half, dt, params, False, substeps=m)[0]))
    lines = [
        "| hold | RK4 substeps | max ‖ΔX‖∞ | median ‖ΔX‖∞ | ‖ΔX‖₂ at t = 0 | meets 1e-6 |",
        "|---|---|---|---|---|---|",
    ]
    for name, m, p in rows:
        e = np.max(np.abs(p - truth), axis=1)
        e0 = float(np.linalg.norm(p[0] - truth[0]))
        lines.append(
            f"| {name} | {m} | {e.max():.2e} | {np.median(e):.2e} | {e0:.2e} | {'yes' if e.max() <= 1e-6 else 'no'} |"
        )
    return "\n".join(lines)


def discretization_timing(params, n: int = 7) -> str:
    """Best-of wall time of one call (all N2 stages, with sensitivities): the part of
    the P2 preparation that the option changes, measured without the QP's noise."""
    path = scenarios.paper_w1().path
    rng = np.random.default_rng(0)
    X, U = 0.3 * rng.standard_normal((n, 6)), 0.3 * rng.standard_normal((n, 3))
    r_half = path.reference(half_step_times(1.0, 0.1, n))
    calls = {"rk4_error_input": lambda: rk4_error_input(X, U, r_half.r_m, 0.1)}
    for m in (1, 10):
        ref = path.reference(half_step_times(1.0, 0.1 / m, n * m))
        calls[f"rk4_thrust_hold, {m} substep(s)"] = lambda ref=ref, m=m: rk4_thrust_hold(
            X, U, ref, 0.1, params, substeps=m
        )
    lines = [f"| discretisation call (N = {n}, with Ad, Bd) | best of 7 × 200 (µs) |", "|---|---|"]
    for name, fn in calls.items():
        best = min(timeit.repeat(fn, number=200, repeat=7)) / 200
        lines.append(f"| {name} | {best * 1e6:.0f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backend", default="clarabel")
    ap.add_argument("--repeats", type=int, default=3, help="runs per configuration (latency is pooled)")
    args = ap.parse_args()

    results: dict[tuple[str, str], list] = {(n, h): [] for n in ("paper-w1", "paper-w2") for h in HOLDS}
    for _ in range(args.repeats):  # interleaved, so that a load spike hits both options alike
        for name, hold in results:
            sc = scenarios.get(name)
            cfg = sc.controller_config(TubeMPCConfig(prediction_hold=hold))
            ctrl = TubeMPC(sc.path, config=cfg, backend=args.backend)
            results[(name, hold)].append(simulate(ctrl, sc))
    params = AUVParams()  # the scenarios' vehicle (the controller's default)

    print("## 1. One-step prediction against the undisturbed plant (paper-w1 closed loop, 200 intervals)\n")
    print(one_step_table(results[("paper-w1", "error_input")][0], params))

    print(f"\n## 2. Closed loop ({args.backend}, RTI)\n")
    print(
        "| scenario | prediction_hold | tube containment | violations | largest violation "
        "| RMS x_e (m) | RMS y_e (m) | RMS ψ_e (rad) | max slack | max slack k≥1 | fallbacks | closed-loop cost |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for (name, hold), runs in results.items():
        m = runs[0].metrics()  # deterministic: every repeat gives the same trajectory
        print(
            f"| {name} | {hold} | {100 * m['tube_containment_share']:.1f} % | {m['tube_violations']} "
            f"| {fmt(m['tube_largest_violation'], '.2e')} | {fmt(m['rms_x_e'], '.4f')} | {fmt(m['rms_y_e'], '.4f')} "
            f"| {fmt(m['rms_psi_e'], '.4f')} | {fmt(m['max_slack'], '.2e')} | {fmt(m['max_slack_excl0'], '.2e')} "
            f"| {m['fallbacks']} | {fmt(m['closed_loop_cost'], '.4f')} |"
        )

    print(f"\n## 3. Latency (ms; {args.repeats} interleaved runs × 199 warm steps pooled)\n")
    print(
        "| scenario | prediction_hold | total median | total p99 | P2 preparation median "
        "| P2 preparation p99 | P2 QP iterations median | P1 QP wall median (same QP: noise control) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for (name, hold), runs in results.items():
        def pooled(key, runs=runs):
            return np.concatenate([r.columns[key][1:] for r in runs]).astype(float)

        tot, prep = pooled("total_s") * 1e3, pooled("p2_preparation_s") * 1e3
        print(
            f"| {name} | {hold} | {np.median(tot):.2f} | {np.percentile(tot, 99):.2f} "
            f"| {np.median(prep):.3f} | {np.percentile(prep, 99):.3f} "
            f"| {np.median(pooled('p2_iterations')):.0f} | {np.median(pooled('p1_qp_wall_s')) * 1e3:.2f} |"
        )
    print("\n" + discretization_timing(params))
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    print(f"\nload average at the end: {load}\n")
    print(provenance.to_markdown())


if __name__ == "__main__":
    main()
