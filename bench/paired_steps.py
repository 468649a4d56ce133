"""Two controller variants timed step by step, interleaved in one process (not a test).

Usage::

    python bench/paired_steps.py --a default --b no-history [--scenarios paper-w1,paper-w2]
                                 [--backend osqp] [--runs 4] [--settle 12] [--null]

On these shared machines a step's time moves by up to 2× within seconds, so two variants
timed in separate runs differ by more than most changes do. Here both controllers run the
same scenario side by side, each with its own plant: at every instant ``A.step`` and
``B.step`` are timed one right after the other (in alternating order from step to step), and
what is reported is the median of the per-step differences ``t_A − t_B`` with its
quartiles — the machine's phase is the same for both members of a pair. ``--null`` first
measures A against a second A (the method's own noise floor).

Variants (``--a`` / ``--b``):

``default``          the controller of the scenario's configuration;
``config:K=V;K=V``   the same with ``TubeMPCConfig`` fields replaced (values as Python
                     literals, e.g. ``config:history_size=256;qp_eps_abs=1e-4``);
``no-history``       the default with ``History.append`` (and its amendment) a no-op: what
                     keeping the step records costs in the loop;
``problems-only``    the two problems' own calls of a real-time iteration (reference,
                     Problem 1's preparation and QP, Problem 2's preparation, measurement and
                     QP, the thrust, the nominal update) without the controller's
                     bookkeeping (checks, step record, history, health, budget and cold-start
                     logic): what that bookkeeping costs. It gives the same thrusts while
                     every QP is usable (reported: the largest thrust difference from A);
                     a step whose QP is not usable stops it with an error.

The first ``--settle`` steps of every run (the cold start and the steps after it) are the
controllers' own full steps in both variants and are not timed. Step times are
``time.perf_counter_ns`` around the call, in µs. Used in ``docs/results/hot-path-limits.md``
(eighth session) to measure savings of a few µs and the bookkeeping's share of a step.
"""

from __future__ import annotations

import argparse
import ast
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import numpy as np  # noqa: E402

from sqp_tube import scenarios  # noqa: E402
from sqp_tube.controller import TubeMPC  # noqa: E402
from sqp_tube.kernels import model as _km  # noqa: E402
from sqp_tube.kernels import step as _kstep  # noqa: E402
from sqp_tube.markdown import StreamedTable  # noqa: E402
from sqp_tube.plant import Plant  # noqa: E402

Stepper = Callable[[float, np.ndarray], np.ndarray]


def problems_only_step(c: TubeMPC) -> Stepper:
    """The real-time iteration of ``c``'s two problems without the controller's bookkeeping
    (the ``problems-only`` variant; the calls are those of ``TubeMPC.step`` on a warm step
    without re-iteration, fallback or budget)."""

    def step(t: float, x: np.ndarray) -> np.ndarray:
        p1, p2 = c.p1, c.p2
        ref = c._ref = c._refs.at(t)
        w1, y1 = p1.prepare(ref, c.nominal_state, False)
        p1.solve_warm(w1, y1, None, 0.0, reiterate=False)
        z_bar, v_bar = p1.unpack(p1.z)
        w2, y2 = p2.prepare(ref, z_bar, v_bar, c.tube_size, False)
        c._x2d[0] = x
        _km.error_state_row(c._x2d, 0, ref.table, 0, c._x_err2d, 0)
        F0 = p2.insert_measurement(w2, c._x_err2d[0])
        p2.solve_from(w2, y2, linearized=True, iterations=1)
        if not (p1.timing.usable and p2.timing.usable):
            raise RuntimeError(f"t = {t:g} s: a QP was not usable ({p1.timing.status}, {p2.timing.status}); "
                               "the problems-only variant measures warm steps only")
        s_next = p2.next_tube_size()
        _kstep.saturated_thrust(F0, c._mass, p2.first_input(), c._tau_min, c._tau_max, c._tau_safe, c._tau,
                                c._tau_sat)  # fmt: skip
        c._advance_nominal(p1.z[p1.V][:1])
        tau = c._tau_sat.copy()
        c.tube_size, c._t_last, c._tau_safe = s_next, t, tau
        return tau

    return step


def build(spec: str, sc, backend: str) -> tuple[TubeMPC, Stepper]:
    """The controller of variant ``spec`` and the call that steps it."""
    cfg = sc.controller_config()
    if spec.startswith("config:"):
        pairs = [p for p in spec[len("config:"):].split(";") if p]
        cfg = cfg.replace(**{k.strip(): ast.literal_eval(v.strip()) for k, v in (p.split("=", 1) for p in pairs)})
    elif spec not in ("default", "no-history", "problems-only"):
        raise SystemExit(f"unknown variant {spec!r}: default, config:K=V;..., no-history or problems-only")
    c = TubeMPC(sc.path, config=cfg, backend=backend)
    if spec == "no-history":
        c.history.append = lambda rec: None
        c.history.amend_last = lambda rec, names: None
    return c, (problems_only_step(c) if spec == "problems-only" else c.step)


def paired(spec_a: str, spec_b: str, name: str, backend: str, runs: int, settle: int) -> dict:
    """Step-interleaved runs of the two variants on scenario ``name``; µs."""
    sc = scenarios.get(name)
    ctrls, steppers = zip(build(spec_a, sc, backend), build(spec_b, sc, backend), strict=True)
    n = int(round(sc.duration / sc.dt))
    times: tuple[list[int], list[int]] = ([], [])
    dtau = 0.0
    clock = time.perf_counter_ns
    for r in range(runs):
        for c in ctrls:
            c.reset()
        plants = [Plant(c.params, sc.disturbance, sc.plant_substeps) for c in ctrls]
        x = [sc.initial_state(), sc.initial_state()]
        u = [None, None]
        for k in range(n):
            t = k * sc.dt
            for j in (0, 1) if (r + k) % 2 == 0 else (1, 0):  # (the order alternates step by step)
                if k < settle:
                    u[j] = ctrls[j].step(t, x[j])
                    continue
                t0 = clock()
                u[j] = steppers[j](t, x[j])
                times[j].append(clock() - t0)
            if k >= settle:
                dtau = max(dtau, float(np.max(np.abs(u[0] - u[1]))))
            x = [p.step(xj, uj, t, sc.dt) for p, xj, uj in zip(plants, x, u, strict=True)]
    a, b = np.array(times[0]) / 1e3, np.array(times[1]) / 1e3
    d = a - b
    return {
        "scenario": name, "a": spec_a, "b": spec_b, "steps": int(a.size),
        "a_median": float(np.median(a)), "b_median": float(np.median(b)),
        "diff_median": float(np.median(d)), "diff_q1": float(np.percentile(d, 25)),
        "diff_q3": float(np.percentile(d, 75)), "max_thrust_diff": dtau,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--a", default="default", help="variant A (default: %(default)s)")
    ap.add_argument("--b", default="no-history", help="variant B (default: %(default)s)")
    ap.add_argument("--scenarios", default="paper-w1,paper-w2")
    ap.add_argument("--backend", default="osqp")
    ap.add_argument("--runs", type=int, default=4, help="closed-loop runs per scenario (default: %(default)s)")
    ap.add_argument("--settle", type=int, default=12, help="untimed full steps at the start of each run")
    ap.add_argument("--null", action="store_true", help="also A against A: the method's noise floor")
    args = ap.parse_args(argv)
    if args.runs < 1 or args.settle < 1:
        ap.error("--runs and --settle must be at least 1")
    pairs = ([(args.a, args.a)] if args.null else []) + [(args.a, args.b)]
    table = StreamedTable([
        "scenario", "A", "B", "A median µs", "B median µs", "A − B, median of pairs (quartiles) µs",
        "largest thrust difference N",
    ])  # fmt: skip
    for name in args.scenarios.split(","):
        for a, b in pairs:
            r = paired(a, b, name, args.backend, args.runs, args.settle)
            table.row([
                name, a, b, f"{r['a_median']:.1f}", f"{r['b_median']:.1f}",
                f"{r['diff_median']:.1f} ({r['diff_q1']:.1f} … {r['diff_q3']:.1f})", f"{r['max_thrust_diff']:.3g}",
            ])  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
