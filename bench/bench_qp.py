"""Micro-benchmark of the QP back-ends on an MPC-sized QP (not a test).

Usage::

    python bench/bench_qp.py [--repeats N] [--out DIR] [--backends a,b] [--deadline-ms D]

Builds ``solvers.problems.mpc_qp`` (84 variables, 159 rows: 6 states x 8
stages, 3 inputs x 7, 15 slacks; dynamics equalities, input boxes and rates,
state boxes, soft rows) and, per back-end, times ``update`` + ``solve``
cycles in which q, l/u (the initial state) and the dynamics' entries of A are
perturbed slightly, as in an MPC loop (warm-started where the back-end can).
Prints median, p90, p99, p99.9 and max of the wall time per cycle, deadline
misses, and the share of wall time spent inside the solver (solver-reported
solve time / cycle wall time; for Clarabel the "solver time" is measured
around its solve call, see ``ClarabelBackend``).  Records library versions and the CPU; with
``--out`` writes ``bench_qp.json`` and ``bench_qp.md``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import solvers  # noqa: E402
from solvers.problems import mpc_qp  # noqa: E402

PACKAGES = ("numpy", "scipy", "osqp", "clarabel", "qpsolvers", "proxsuite", "piqp", "daqp",
            "quadprog", "highspy")


def cpu_model() -> str:
    """CPU model name from /proc/cpuinfo (Linux), else ``platform.processor()``."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def environment() -> dict:
    """Library versions, Python, platform and CPU."""
    versions = {}
    for pkg in PACKAGES:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            continue
    return {"python": platform.python_version(), "platform": platform.platform(),
            "cpu": cpu_model(), "versions": versions}


def perturbations(case, repeats: int, seed: int) -> list[dict[str, np.ndarray]]:
    """Per-cycle update data: q, l/u (initial state) and the dynamics' A entries."""
    rng = np.random.default_rng(seed)
    nx = 6
    eq0 = np.arange(nx)  # x_0 = x_init rows
    rows = case.A.indices
    dyn = (rows >= nx) & (rows < 8 * nx)  # x_{k+1} = Ad x_k + Bd u_k rows
    out = []
    for _ in range(repeats):
        q = case.q + 1e-2 * rng.standard_normal(case.n)
        l, u = case.l.copy(), case.u.copy()
        x_init = case.l[eq0] + 1e-2 * rng.standard_normal(nx)
        l[eq0] = u[eq0] = x_init
        A_data = case.A.data.copy()
        A_data[dyn] += 1e-3 * rng.standard_normal(int(dyn.sum()))
        out.append({"q": q, "l": l, "u": u, "A_data": A_data})
    return out


def run_backend(name: str, case, cycles: list[dict], warmup: int, deadline_s: float) -> dict:
    """Time update+solve cycles of back-end ``name`` (the first ``warmup`` untimed)."""
    backend = solvers.get(name)
    backend.setup(*case.data())
    res = backend.solve()
    walls, solver_times, iterations, statuses = [], [], [], {}
    for i, data in enumerate(cycles):
        t0 = time.perf_counter_ns()
        backend.update(**data)
        if not backend.stateful and res.status.usable:
            backend.warm_start(z=res.z)
        res = backend.solve()
        wall = (time.perf_counter_ns() - t0) * 1e-9
        if i < warmup:
            continue
        walls.append(wall)
        solver_times.append(res.solve_time_s)
        iterations.append(res.iterations)
        statuses[res.status.value] = statuses.get(res.status.value, 0) + 1
    w = np.array(walls)
    return {
        "backend": name,
        "stateful": backend.stateful,
        "cycles": int(w.size),
        "median_ms": float(np.median(w) * 1e3),
        "p90_ms": float(np.percentile(w, 90) * 1e3),
        "p99_ms": float(np.percentile(w, 99) * 1e3),
        "p99_9_ms": float(np.percentile(w, 99.9) * 1e3),
        "max_ms": float(w.max() * 1e3),
        "deadline_misses": int(np.sum(w > deadline_s)),
        "solver_share": float(np.sum(solver_times) / np.sum(w)),
        "median_iterations": float(np.median(iterations)),
        "max_iterations": int(np.max(iterations)),
        "statuses": statuses,
    }


def markdown(results: list[dict], env: dict, deadline_ms: float) -> str:
    """Results as a Markdown table plus the environment."""
    lines = [
        f"| back-end | median ms | p90 ms | p99 ms | p99.9 ms | max ms | > {deadline_ms:g} ms "
        "| solver share | iters median / max | statuses |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        st = ", ".join(f"{k}: {v}" for k, v in sorted(r["statuses"].items()))
        lines.append(
            f"| {r['backend']} | {r['median_ms']:.3f} | {r['p90_ms']:.3f} | {r['p99_ms']:.3f} "
            f"| {r['p99_9_ms']:.3f} | {r['max_ms']:.3f} | {r['deadline_misses']} "
            f"| {100 * r['solver_share']:.0f} % "
            f"| {r['median_iterations']:.0f} / {r['max_iterations']} | {st} |"
        )
    versions = ", ".join(f"{k} {v}" for k, v in env["versions"].items())
    lines += ["", f"CPU: {env['cpu']}; {env['platform']}; Python {env['python']}",
              f"Versions: {versions}"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=1000, help="timed cycles per back-end")
    parser.add_argument("--warmup", type=int, default=20, help="untimed cycles first")
    parser.add_argument("--out", type=Path, default=None, help="directory for JSON + Markdown")
    parser.add_argument("--backends", default=None, help="comma-separated names (default: all)")
    parser.add_argument("--deadline-ms", type=float, default=1.0, help="per-cycle deadline")
    parser.add_argument("--slack-l1", type=float, default=10.0,
                        help="L1 slack weight (OSQP slows sharply as it grows)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    names = args.backends.split(",") if args.backends else solvers.available()
    case = mpc_qp(args.seed, slack_l1=args.slack_l1)
    cycles = perturbations(case, args.repeats + args.warmup, args.seed + 1)
    env = environment()
    print(f"MPC QP: n={case.n}, m={case.m}, nnz(P)={case.P.nnz}, nnz(A)={case.A.nnz}; "
          f"{args.repeats} cycles (+{args.warmup} warm-up) per back-end")
    results = [run_backend(name, case, cycles, args.warmup, args.deadline_ms * 1e-3)
               for name in names]
    table = markdown(results, env, args.deadline_ms)
    print(table)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        payload = {"problem": {"n": case.n, "m": case.m, "nnz_P": case.P.nnz,
                               "nnz_A": case.A.nnz, "slack_l1": args.slack_l1},
                   "repeats": args.repeats, "deadline_ms": args.deadline_ms,
                   "environment": env, "results": results}
        (args.out / "bench_qp.json").write_text(json.dumps(payload, indent=2))
        (args.out / "bench_qp.md").write_text(table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
