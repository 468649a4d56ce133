"""What a pause before each step costs on this machine (not a test).

Usage::

    python bench/pause_cost.py [--scenario paper-w1] [--backend osqp] [--steps 120]
                               [--pauses 0,0.2,1,3,6,15,50] [--series 2] [--sleep]

A vehicle loop calls the controller once every δ; the benchmarks call its steps back-to-back.
This script times the step (median over ``--steps`` closed-loop steps, the first three left
out) after a pause of each length in ``--pauses`` (ms): a ``perf_counter`` spin, the core kept
busy (a slower step is then not the CPU's clock coming back from idle), or with ``--sleep`` a
``time.sleep``, as a vehicle loop waits for its next instant. Beside it, two controls
of fixed work after the same pauses: a compiled loop of arithmetic on 32 KB, and a chase of
20 000 dependent loads through a random cycle over 32 KB, 256 KB and 2 MB (one cache line a
load). If the step slows with the pause and the arithmetic does not, while the chase shows
how much of the caches the pause left, the step's extra time is what it touches fetched again.
Prints a markdown table (``docs/results/hot-path-limits.md``, twentieth session).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

from sqp_tube.kernels._jit import jit  # noqa: E402


@jit
def _arithmetic(n, a):
    s = 0.0
    for i in range(n):
        s += a[i % a.size] * 1.0000001 + s * 1e-9
    return s


@jit
def _chase(nxt, steps):
    i = 0
    for _ in range(steps):
        i = nxt[i]
    return i


def _cycle(nbytes: int, rng: np.random.Generator) -> np.ndarray:
    """A random cycle through ``nbytes / 64`` cache lines: entry ``8 j`` holds the next line's."""
    lines = nbytes // 64
    order = rng.permutation(lines)
    nxt = np.zeros(lines * 8, dtype=np.int64)
    nxt[8 * order[:-1]] = 8 * order[1:]
    nxt[8 * order[-1]] = 8 * order[0]
    return nxt


def _spin(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass



def _median_after(pause, pause_s: float, call, n: int) -> float:
    times = []
    for _ in range(n):
        if pause_s > 0.0:
            pause(pause_s)
        t0 = time.perf_counter_ns()
        call()
        times.append(time.perf_counter_ns() - t0)
    return float(np.median(times[1:])) * 1e-3


def _step_median(ctrl, sc, pause, pause_s: float, steps: int) -> float:
    from sqp_tube.plant import Plant

    ctrl.reset()
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    times = []
    for k in range(steps):
        if pause_s > 0.0:
            pause(pause_s)
        t0 = time.perf_counter_ns()
        tau = ctrl.step(k * sc.dt, x)
        times.append(time.perf_counter_ns() - t0)
        x = plant.step(x, tau, k * sc.dt, sc.dt)
    return float(np.median(times[3:])) * 1e-3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper-w1")
    ap.add_argument("--backend", default="osqp")
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--pauses", default="0,0.2,1,3,6,15,50", help="pauses before each step, ms")
    ap.add_argument("--series", type=int, default=2)
    ap.add_argument("--sleep", action="store_true", help="pause with time.sleep instead of a spin")
    args = ap.parse_args(argv)
    pause = time.sleep if args.sleep else _spin
    warnings.simplefilter("ignore")
    from sqp_tube import TubeMPC, scenarios

    sc = scenarios.get(args.scenario)
    mode = "soc" if args.backend == "clarabel" else "linearized"
    ctrl = TubeMPC(sc.path, config=sc.controller_config().replace(norm_mode=mode), backend=args.backend)
    rng = np.random.default_rng(0)
    data = np.random.default_rng(1).random(4096)
    cycles = {kb: _cycle(kb << 10, rng) for kb in (32, 256, 2048)}
    n_arith = 60_000
    _arithmetic(10, data), [_chase(c, 10) for c in cycles.values()]
    pauses = [float(p) for p in args.pauses.split(",")]
    rows = {}
    for _ in range(args.series):
        for p in pauses:
            s = p * 1e-3
            row = rows.setdefault(p, {"step": [], "arith": [], **{kb: [] for kb in cycles}})
            row["step"].append(_step_median(ctrl, sc, pause, s, args.steps))
            row["arith"].append(_median_after(pause, s, lambda: _arithmetic(n_arith, data), 60))
            for kb, c in cycles.items():
                row[kb].append(_median_after(pause, s, lambda c=c: _chase(c, 20_000), 60))
    kind = "sleep" if args.sleep else "spin"
    print(f"{sc.name}, {args.backend} ({mode}); pauses: {kind}; medians in µs, one per series")
    print()
    print("| pause before each | step | arithmetic on 32 KB | chase over 32 KB | 256 KB | 2 MB |")
    print("|---|---|---|---|---|---|")
    for p, row in rows.items():
        cells = [" / ".join(f"{v:.0f}" for v in row[key]) for key in ("step", "arith", *cycles)]
        print(f"| {p:g} ms | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
