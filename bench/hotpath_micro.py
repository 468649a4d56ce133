"""Micro-benchmarks of candidate hot-path savings (not a test; nothing here is wired in).

Usage: ``python bench/hotpath_micro.py [--backend osqp] [--repeats 3000]``

Each candidate is timed as it is written now and as it could be written, on
the data of a running controller (paper-w1, after 30 steps), median of
``--repeats`` calls in µs, times the number of calls per controller step:

* ``np.all(np.isfinite(a))`` (numpy's Python-level reduction wrapper) against
  ``np.isfinite(a).all()`` — the controller, the paths and the QP workspace
  make about 20 such checks per step;
* the 9 per-field finiteness checks of the horizon reference against one check
  of the sum of the fields (non-finite iff a field is);
* :meth:`sqp_tube.records.History.append` (one ``getattr`` per field) against
  one ``operator.attrgetter`` call writing a preallocated row;
* the OSQP 1.x Python wrapper (``OSQP.update`` / ``OSQP.solve``) against the
  extension object it wraps (``OSQP._solver.update_data_vec`` / ``.solve()``);
* ``HorizonReference.evaluate`` (the path on the half-step grid, every step).
"""

from __future__ import annotations

import argparse
import operator
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import numpy as np  # noqa: E402

from sqp_tube import scenarios  # noqa: E402
from sqp_tube.controller import TubeMPC  # noqa: E402
from sqp_tube.records import SCALAR_FIELDS  # noqa: E402
from sqp_tube.simulation import simulate  # noqa: E402
from sqp_tube.steptime import HorizonReference  # noqa: E402


def median_us(f, n: int) -> float:
    ts = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        f()
        ts[i] = time.perf_counter_ns() - t0
    return float(np.median(ts) / 1e3)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", default="osqp")
    ap.add_argument("--repeats", type=int, default=3000)
    args = ap.parse_args(argv)
    n = args.repeats
    sc = scenarios.get("paper-w1").replace(duration=3.0)
    ctrl = TubeMPC(sc.path, config=sc.controller_config(), backend=args.backend)
    simulate(ctrl, sc)
    rows = []

    a = np.linspace(0.0, 1.0, 15)
    rows.append(
        (
            "finite check, 15 values",
            median_us(lambda: np.all(np.isfinite(a)), n),
            median_us(lambda: np.isfinite(a).all(), n),
            20,
        )
    )
    ref = HorizonReference.evaluate(sc.path, 3.0, sc.dt, ctrl.config.n1)
    fields = ("x_m", "y_m", "psi_m", "u_m", "v_m", "r_m", "du_m", "dv_m", "dr_m")
    arrays = [getattr(ref.half, f) for f in fields]
    rows.append(
        (
            "reference fields finite (9 checks vs 1)",
            median_us(lambda: all(np.all(np.isfinite(v)) for v in arrays), n),
            median_us(lambda: np.isfinite(np.sum(arrays)), n),
            1,
        )
    )
    rec = ctrl.last
    cols = {name: np.zeros(100) for name in SCALAR_FIELDS}
    table = np.zeros((100, len(SCALAR_FIELDS)))
    getter = operator.attrgetter(*SCALAR_FIELDS)

    def append_now():
        for name, col in cols.items():
            col[7] = getattr(rec, name)

    def append_row():
        table[7] = getter(rec)

    rows.append(("History.append (scalar fields)", median_us(append_now, n), median_us(append_row, n), 1))
    rows.append(
        (
            "HorizonReference.evaluate (2N+1 times)",
            median_us(lambda: HorizonReference.evaluate(sc.path, 3.0, sc.dt, ctrl.config.n1), n),
            float("nan"),
            1,
        )
    )
    be = ctrl.p2.ws.backend
    if args.backend == "osqp":
        wrapper, ext = be._solver, be._solver._solver
        lo, hi = np.maximum(be._l, -1e30), np.minimum(be._u, 1e30)
        rows.append(
            (
                "OSQP bounds update (wrapper vs extension)",
                median_us(lambda: wrapper.update(l=be._l, u=be._u), n),
                median_us(lambda: ext.update_data_vec(q=None, l=lo, u=hi), n),
                1,
            )
        )

        def solve_ext():
            ext.solve()
            info = ext.info
            return info.status_val, info.iter, np.array(ext.solution.x), np.array(ext.solution.y)

        rows.append(
            (
                "OSQP solve (wrapper vs extension), incl. the solve",
                median_us(lambda: wrapper.solve(raise_error=False), n // 3),
                median_us(solve_ext, n // 3),
                2,
            )
        )
    print("| candidate | now (µs) | alternative (µs) | calls per step | saving per step (µs) |")
    print("|---|---|---|---|---|")
    for name, now, alt, calls in rows:
        saving = (now - alt) * calls if np.isfinite(alt) else float("nan")
        alt_s = f"{alt:.1f}" if np.isfinite(alt) else "—"
        sav_s = f"{saving:.0f}" if np.isfinite(saving) else "—"
        print(f"| {name} | {now:.1f} | {alt_s} | {calls} | {sav_s} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
