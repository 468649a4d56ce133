"""Profile the controller's hot path: where one step's time goes (not a test).

Usage::

    python bench/profile_step.py [--backend osqp] [--steps 200] [--warmup 10]
                                 [--top 40] [--out DIR] [--pyinstrument]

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

#: Functions whose cumulative time is "inside the QP solver" (the back-end's solve call).
SOLVER_FUNCS = ("_solve",)


def _loop(ctrl, plant, sc, steps: int, on_step=None):
    x = sc.initial_state()
    for k in range(steps):
        t = k * sc.dt
        tau = on_step(ctrl, t, x) if on_step is not None else ctrl.step(t, x)
        x = plant.step(x, tau, t, sc.dt)
    return x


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
    args = ap.parse_args(argv)

    sc = scenarios.get(args.scenario)
    sc = sc.replace(duration=(args.steps + args.warmup) * sc.dt)
    cfg = sc.controller_config().replace(norm_mode=args.norm_mode)
    ctrl = TubeMPC(sc.path, config=cfg, backend=args.backend)
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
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
    solver_ct = sum(v[3] for k, v in stats.items() if k[2] in SOLVER_FUNCS and "solvers" in k[0])
    wall = float(sum(v[2] for v in stats.values()))  # total profiled time on the profile's clock
    lines = [
        f"profile of {n} steps of TubeMPC.step, back-end {args.backend}, norms {args.norm_mode}, "
        f"scenario {sc.name} (after {args.warmup} unprofiled steps)",
        f"profiled wall per step: median {1e6 * np.median(walls):.0f} µs (cProfile overhead included); "
        f"profile clock: {'CPU time' if args.cpu_timer else 'wall time'}",
        f"inside back-end solve (cumulative): {1e6 * solver_ct / n:.0f} µs/step = {100 * solver_ct / wall:.0f} % "
        f"of the profiled time; the rest, {100 * (1 - solver_ct / wall):.0f} %, is Python around it",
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
