"""The README's table "QP back-ends: what was measured" (not a test).

Usage: ``python bench/backend_table.py [--scenarios paper-w1,paper-w2] [--out FILE]``

Each paper scenario, 20 s (200 steps), tube MPC with the scenario's default
settings and each back-end / norm treatment named explicitly, simulated with
:func:`sqp_tube.simulation.simulate`: fallbacks, tube containment, RMS of the
tracking errors after 2 s, the largest thrusts, when the nominal enters
‖Z‖ ≤ σ, the final tube size and the step time (median / p99 / max over the
steps after the first; ``sqp-tube bench latency`` measures latency properly).
Back-ends that are not installed are skipped.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import numpy as np  # noqa: E402

import solvers  # noqa: E402
from sqp_tube import scenarios  # noqa: E402
from sqp_tube.controller import TubeMPC  # noqa: E402
from sqp_tube.markdown import markdown_table  # noqa: E402
from sqp_tube.simulation import simulate  # noqa: E402

#: (back-end, norm treatment), in the table's order
RUNS = (
    ("osqp", "linearized"),
    ("clarabel", "linearized"),
    ("clarabel", "soc"),
    ("qpsolvers:proxqp", "linearized"),
    ("qpsolvers:piqp", "linearized"),
    ("qpsolvers:daqp", "linearized"),
)

HEADER = (
    "scenario", "back-end", "norms", "fallbacks", "tube containment", "RMS x_e / y_e / ψ_e after 2 s",
    "max \\|F_u\\| / \\|F_v\\| / \\|F_r\\|", "nominal in ‖Z‖ ≤ σ from", "final tube S",
    "step median / p99 / max (ms)",
)  # fmt: skip


def row(name: str, backend: str, mode: str) -> list[str]:
    """One run of the table."""
    sc = scenarios.get(name)
    ctrl = TubeMPC(sc.path, config=sc.controller_config().replace(norm_mode=mode), backend=backend)
    res = simulate(ctrl, sc)
    m = res.metrics()
    steps_ms = np.asarray(res.columns["total_s"][1:]) * 1e3
    entry = m["terminal_stays_after_s"]
    return [
        name, backend, mode, str(m["fallbacks"]), f"{m['tube_containment_share']:.3f}",
        " / ".join(f"{m[f'rms_{a}_after_2s']:.3f}" for a in ("x_e", "y_e", "psi_e")),
        " / ".join(f"{m[f'max_abs_{a}']:.0f}" for a in ("F_u", "F_v", "F_r")),
        "never" if entry is None else f"{entry:.1f} s", f"{m['tube_size_final']:.3f}",
        " / ".join(f"{v:.2f}" for v in (np.median(steps_ms), np.percentile(steps_ms, 99), steps_ms.max())),
    ]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="paper-w1,paper-w2")
    ap.add_argument("--out", type=Path, default=None, help="also write the table (Markdown) here")
    args = ap.parse_args(argv)
    have = set(solvers.available())
    rows = [row(name, backend, mode) for name in args.scenarios.split(",") for backend, mode in RUNS if backend in have]
    table = markdown_table(HEADER, rows)
    print(table)
    if args.out is not None:
        args.out.write_text(table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
