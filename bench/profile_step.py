"""Profile the controller's hot path: where one step's time goes (not a test).

Usage::

    python bench/profile_step.py [--backend osqp] [--steps 200] [--warmup 10]
                                 [--top 40] [--out DIR] [--pyinstrument] [--phases]

Runs the paper-w1 closed loop (plant simulated); after ``--warmup`` untimed
steps, only the ``controller.step`` calls are profiled (cProfile switched on
and off around each call, the plant stays outside). Prints the functions by
own time and by cumulative time, per step in µs, and the share of the
profiled time spent in the QP back-end's ``solve`` (the solver) against the
rest (our Python). With ``--pyinstrument`` (``pip install pyinstrument``, not
a dependency) a call tree of the same steps is printed as well. cProfile adds
overhead to every Python call, so the absolute times are inflated (about 2x);
the shares are what to read. cProfile uses this process's CPU time by default
(``--wall-timer`` for wall time), so that other programs on a shared machine do
not leak into the profile; pyinstrument samples wall time.

With ``--phases``, no profiler: each part of the step in :data:`PHASES` is wrapped by a
``perf_counter_ns`` pair and the table gives its own wall time per step (median) and its
share of the mean step, as the solver's (the Riccati solves and the back-end's), the
linearisations' or ours — the shares ``bench latency`` reports, part by part (write
``phases.md`` with ``--out``). Use ``--warmup 25`` or more to time the steps after the 20
instants the first step solves ahead, whose Problem 1 is not solved in the step.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import numpy as np  # noqa: E402

from sqp_tube import scenarios  # noqa: E402
from sqp_tube.controller import TubeMPC  # noqa: E402
from sqp_tube.plant import Plant  # noqa: E402

#: Functions whose cumulative time is "inside the QP solver": the back-end's solve call …
SOLVER_FUNCS = ("_solve",)
#: … and the Riccati solves that take the back-end's place (``sqp_tube.ocp.active_lq``:
#: the preparation and the solve, as ``bench latency`` counts them).
RICCATI_FUNCS = ("prepare", "attempt")

#: ``--phases``: the parts of a step timed by wrapping them (attribute paths on the
#: controller), with their parent part (None: the step itself) and their kind — "solver"
#: (a QP solve: Riccati or the back-end's), "linearisation" (the compiled RK4 with its
#: sensitivities, the thrust-map and norm rows) or "ours" (everything else).
PHASES = (
    ("_check_step", None, "ours"),
    ("_horizon_reference", None, "ours"),
    ("p1.prepare", None, "ours"),
    ("p1._linearize", "p1.prepare", "linearisation"),
    ("p1.solve_warm", None, "ours"),
    ("p1.lq.prepare", "p1.solve_warm", "solver"),
    ("p1.lq.attempt", "p1.solve_warm", "solver"),
    ("p1.ws.solve", "p1.solve_warm", "solver"),
    ("p2.prepare", None, "ours"),
    ("p2._linearize", "p2.prepare", "linearisation"),
    ("p2.lq.prepare", "p2.prepare", "solver"),
    ("p2.insert_measurement", None, "ours"),
    ("p2.solve_from", None, "ours"),
    ("p2.lq.attempt", "p2.solve_from", "solver"),
    ("p2.ws.solve", "p2.solve_from", "solver"),
    ("_finish_step", None, "ours"),
    # the last step's record completed after its thrust, at the start of this step's call
    ("_complete_pending", None, "ours"),
    ("p2.finish_multipliers", "_complete_pending", "ours"),
    ("_record", "_complete_pending", "ours"),
    ("_advance_nominal", "_complete_pending", "ours"),
)


def _loop(ctrl, plant, sc, steps: int, on_step=None):
    x = sc.initial_state()
    for k in range(steps):
        t = k * sc.dt
        tau = on_step(ctrl, t, x) if on_step is not None else ctrl.step(t, x)
        x = plant.step(x, tau, t, sc.dt)
    return x


def _resolve(ctrl, path: str):
    """The object holding the attribute ``path`` ("p1.lq.attempt") and the attribute's name."""
    *owners, name = path.split(".")
    obj = ctrl
    for part in owners:
        obj = getattr(obj, part, None)
        if obj is None:
            return None, name
    return obj, name


def phase_breakdown(ctrl, plant, sc, steps: int, warmup: int) -> str:
    """Wall-clock time of each part of :data:`PHASES` in ``steps`` steps after ``warmup``
    untimed ones: each part wrapped by a ``perf_counter_ns`` pair (about 0.2 µs a call, 20
    calls a step), no profiler. Returns the table: the median µs a step of each part (its
    own time, nested parts excluded), its kind, and the shares of the mean step that are
    solver, linearisation and ours."""
    spent: dict[str, int] = {}
    for path, _, _ in PHASES:
        obj, name = _resolve(ctrl, path)
        if obj is None or not hasattr(obj, name):
            continue
        inner = getattr(obj, name)

        def timed(*a, _inner=inner, _path=path, **k):
            t0 = time.perf_counter_ns()
            try:
                return _inner(*a, **k)
            finally:
                spent[_path] = spent.get(_path, 0) + time.perf_counter_ns() - t0

        setattr(obj, name, timed)
    rows: dict[str, list[float]] = {path: [] for path, _, _ in PHASES}
    totals: list[float] = []
    count = [0]

    def on_step(c, t, x):
        count[0] += 1
        spent.clear()
        t0 = time.perf_counter_ns()
        tau = c.step(t, x)
        total = time.perf_counter_ns() - t0
        if count[0] > warmup:
            totals.append(total * 1e-3)
            for path, _, _ in PHASES:
                rows[path].append(spent.get(path, 0) * 1e-3)
        return tau

    _loop(ctrl, plant, sc, steps + warmup, on_step)
    own = {path: np.asarray(v) for path, v in rows.items()}
    for path, parent, _ in PHASES:  # (a part's own time: its nested parts taken off its parent)
        if parent is not None:
            own[parent] = own[parent] - np.asarray(rows[path])
    total = np.asarray(totals)
    kinds = {"solver": 0.0, "linearisation": 0.0, "ours": 0.0}
    lines = [
        f"phases of {len(total)} steps (wall clock, each part wrapped; after {warmup} untimed steps): "
        f"step median {np.median(total):.1f} µs, mean {total.mean():.1f} µs",
        "",
        "| part | kind | median µs / step (own) | share of the mean step |",
        "|---|---|---|---|",
    ]
    for path, _, kind in PHASES:
        v = own[path]
        if not np.any(np.asarray(rows[path])):
            continue
        kinds[kind] += float(v.mean())
        lines.append(f"| {path} | {kind} | {np.median(v):.1f} | {100 * v.mean() / total.mean():.0f} % |")
    rest = float(total.mean()) - sum(kinds.values())
    kinds["ours"] += rest
    lines.append(f"| (the step's own code between them) | ours | — | {100 * rest / total.mean():.0f} % |")
    lines += [
        "",
        "share of the mean step: "
        + ", ".join(f"{kind} {100 * v / total.mean():.0f} %" for kind, v in kinds.items())
        + f"; outside the solver {100 * (1 - kinds['solver'] / total.mean()):.0f} %",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", default="osqp")
    ap.add_argument("--scenario", default="paper-w1")
    ap.add_argument("--norm-mode", default="linearized", choices=("linearized", "soc"))
    ap.add_argument("--steps", type=int, default=200, help="profiled steps")
    ap.add_argument("--warmup", type=int, default=10, help="unprofiled steps first")
    ap.add_argument("--top", type=int, default=35)
    ap.add_argument("--out", type=Path, default=None, help="write profile.txt (and profile.prof) here")
    ap.add_argument("--pyinstrument", action="store_true", help="also print a pyinstrument call tree (wall clock)")
    ap.add_argument(
        "--wall-timer", dest="cpu_timer", action="store_false", help="cProfile on wall time instead of CPU time"
    )
    ap.add_argument(
        "--phases", action="store_true",
        help="instead of cProfile: the wall-clock time of each part of the step (PHASES), no profiler",
    )  # fmt: skip
    args = ap.parse_args(argv)

    sc = scenarios.get(args.scenario)
    sc = sc.replace(duration=(args.steps + args.warmup) * sc.dt)
    cfg = sc.controller_config().replace(norm_mode=args.norm_mode)
    ctrl = TubeMPC(sc.path, config=cfg, backend=args.backend)
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    if args.phases:
        text = (
            f"scenario {sc.name}, back-end {args.backend}, norms {args.norm_mode}\n"
            + phase_breakdown(ctrl, plant, sc, args.steps, args.warmup)
        )
        print(text)
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "phases.md").write_text(text + "\n", encoding="utf-8")
        return 0
    # CPU time, not wall time: other programs on a shared machine then do not leak into the profile
    prof = cProfile.Profile(time.process_time_ns, 1e-9) if args.cpu_timer else cProfile.Profile()
    walls: list[float] = []
    count = [0]

    def profiled(c, t, x):
        count[0] += 1
        if count[0] <= args.warmup:
            return c.step(t, x)
        t0 = time.perf_counter_ns()
        prof.enable()
        tau = c.step(t, x)
        prof.disable()
        walls.append((time.perf_counter_ns() - t0) * 1e-9)
        return tau

    _loop(ctrl, plant, sc, args.steps + args.warmup, profiled)
    n = len(walls)
    buf = io.StringIO()
    st = pstats.Stats(prof, stream=buf)
    total = sum(v[3] for v in st.stats.values() if v[0] == 0) or sum(walls)  # noqa: F841
    stats = st.stats  # (file, line, func) -> (cc, nc, tt, ct, callers)
    solver_ct = sum(
        v[3] for k, v in stats.items()
        if (k[2] in SOLVER_FUNCS and "solvers" in k[0]) or (k[2] in RICCATI_FUNCS and k[0].endswith("active_lq.py"))
    )  # fmt: skip
    wall = float(sum(v[2] for v in stats.values()))  # total profiled time on the profile's clock
    lines = [
        f"profile of {n} steps of TubeMPC.step, back-end {args.backend}, norms {args.norm_mode}, "
        f"scenario {sc.name} (after {args.warmup} unprofiled steps)",
        f"profiled wall per step: median {1e6 * np.median(walls):.0f} µs (cProfile overhead included); "
        f"profile clock: {'CPU time' if args.cpu_timer else 'wall time'}",
        f"inside the QP solves (the back-end's solve and the Riccati solves, cumulative): "
        f"{1e6 * solver_ct / n:.0f} µs/step = {100 * solver_ct / wall:.0f} % of the profiled time; the rest, "
        f"{100 * (1 - solver_ct / wall):.0f} %, is ours around them (cProfile inflates every Python call: "
        "--phases for wall-clock shares)",
        "",
    ]
    for key, title in (("tottime", "own time"), ("cumulative", "cumulative time")):
        buf.seek(0)
        buf.truncate()
        st.sort_stats(key).print_stats(args.top)
        lines += [f"===== by {title} (seconds over all {n} steps) =====", buf.getvalue()]
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "profile.txt").write_text(text, encoding="utf-8")
        prof.dump_stats(str(args.out / "profile.prof"))
    if args.pyinstrument:
        try:
            from pyinstrument import Profiler
        except ImportError:
            print("pyinstrument is not installed (pip install pyinstrument)", file=sys.stderr)
            return 0
        ctrl2 = TubeMPC(sc.path, config=cfg, backend=args.backend)
        pi = Profiler(interval=0.0001)
        count[0] = 0

        def sampled(c, t, x):
            count[0] += 1
            if count[0] <= args.warmup:
                return c.step(t, x)
            pi.start()
            tau = c.step(t, x)
            pi.stop()
            return tau

        _loop(ctrl2, Plant(ctrl2.params, sc.disturbance, sc.plant_substeps), sc, args.steps + args.warmup, sampled)
        tree = pi.output_text(unicode=True, color=False, show_all=False)
        print(tree)
        if args.out is not None:
            (args.out / "pyinstrument.txt").write_text(tree, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
