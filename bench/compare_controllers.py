"""The controller comparison of the paper's §V-B (SPEC §11–12), every back-end (not a test).

Usage::

    python bench/compare_controllers.py [--controllers tube,mpc1,mpc2,mpc3,lmpc]
        [--backends clarabel,osqp] [--scenarios paper-w1,paper-w2] [--duration 20] [--out DIR]

Runs every controller of :data:`sqp_tube.registry.CONTROLLERS` on each scenario and
back-end for the scenario's duration (the paper's 20 s), with the scenario's
settings (δ, α, ω̄) as ``sqp-tube reproduce`` does, and prints one Markdown row
per run: fallbacks, thrust within limits, tracking errors after the approach
stage (t ≥ 2 s), peak thrust, step latency (first step excluded) and, for the
LMPC family, the largest violation of the contraction constraint ``V̇(x, τ_0) −
V̇(x, τ_a)`` of the QP solution and of the applied thrust. With ``--out``,
writes ``compare_controllers.json`` and ``compare_controllers.md`` (with the
machine, CPU and library versions).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

from sqp_tube import provenance, scenarios  # noqa: E402
from sqp_tube.config import TubeMPCConfig  # noqa: E402
from sqp_tube.params import AUVParams  # noqa: E402
from sqp_tube.registry import CONTROLLERS  # noqa: E402
from sqp_tube.simulation import json_ready, simulate  # noqa: E402

HEADER = (
    "| scenario | controller | back-end | fallbacks | thrust in limits | RMS x_e / y_e / ψ_e after 2 s "
    "| max \\|x_e\\| / \\|y_e\\| / \\|ψ_e\\| after 2 s | max \\|F_u\\| / \\|F_v\\| / \\|F_r\\| "
    "| step median / p99 (ms) | contraction V̇(τ_0) − V̇(τ_a), max: QP / applied |\n"
    "|---|---|---|---|---|---|---|---|---|---|"
)


def run(scenario: str, controller: str, backend: str, duration: float | None) -> dict:
    """One closed-loop run; its metrics plus the contraction log of the LMPC family."""
    sc = scenarios.get(scenario)
    if duration is not None:
        sc = sc.replace(duration=duration)
    ctrl = CONTROLLERS[controller](sc.path, AUVParams(), sc.controller_config(TubeMPCConfig()), backend)
    res = simulate(ctrl, sc)
    m = res.metrics()
    log = getattr(ctrl, "contraction_log", None)
    if log is not None and len(log):
        m["contraction_violation_qp_max"] = float(np.max(log.column("violation_qp")))
        m["contraction_violation_applied_max"] = float(np.max(log.column("violation")))
        # active: the QP solution on the constraint's boundary (interior-point margin ≤ 1e-3 relative)
        margin = 1e-3 * (1.0 + np.abs(log.column("vdot_aux")))
        m["contraction_active_steps"] = int(np.sum(log.column("violation_qp") > -margin))
    return m


def row(m: dict) -> str:
    def f(v, spec=".3g"):
        return "—" if v is None else format(v, spec)

    lat = m.get("latency_total_ms") or {}
    err = " / ".join(f(m[f"rms_{a}_after_2s"]) for a in ("x_e", "y_e", "psi_e"))
    peak = " / ".join(f(m[f"max_abs_{a}_after_2s"]) for a in ("x_e", "y_e", "psi_e"))
    thrust = " / ".join(f(m[f"max_abs_{a}"], ".0f") for a in ("F_u", "F_v", "F_r"))
    con = "—"
    if "contraction_violation_qp_max" in m:
        con = (
            f"{m['contraction_violation_qp_max']:.1e} / {m['contraction_violation_applied_max']:.1e} "
            f"({m['contraction_active_steps']} active)"
        )
    return (
        f"| {m['scenario']} | {m['controller']} | {m['backend']} | {m['fallbacks']} | "
        f"{'yes' if m['thrust_within_limits'] else '**no**'} | {err} | {peak} | {thrust} | "
        f"{f(lat.get('median'), '.2f')} / {f(lat.get('p99'), '.2f')} | {con} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controllers", default="tube,mpc1,mpc2,mpc3,lmpc")
    ap.add_argument("--backends", default="clarabel,osqp")
    ap.add_argument("--scenarios", default="paper-w1,paper-w2")
    ap.add_argument("--duration", type=float, default=None, help="override the scenarios' 20 s")
    ap.add_argument("--out", default=None, help="directory for compare_controllers.{json,md}")
    args = ap.parse_args()
    rows, results = [], []
    print(HEADER)
    for scenario in args.scenarios.split(","):
        for backend in args.backends.split(","):
            for controller in args.controllers.split(","):
                m = run(scenario, controller, backend, args.duration)
                results.append(m)
                rows.append(row(m))
                print(rows[-1], flush=True)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        info = provenance.gather()
        (out / "compare_controllers.json").write_text(
            json.dumps(json_ready({"runs": results, "provenance": info}), indent=2) + "\n", encoding="utf-8"
        )
        (out / "compare_controllers.md").write_text(
            "# Controller comparison (paper §V-B)\n\n"
            + HEADER
            + "\n"
            + "\n".join(rows)
            + "\n\n"
            + provenance.to_markdown(info)
            + "\n",
            encoding="utf-8",
        )


if __name__ == "__main__":
    main()
