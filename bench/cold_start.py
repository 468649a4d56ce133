"""The budgeted cold start against the unbudgeted run and the converged NLP (not a test).

Usage::

    python bench/cold_start.py [--repeats 3] [--scenarios paper-w1,paper-w2]
                               [--budgets osqp=0.002,clarabel=0.004] [--out DIR]

For each scenario and each of OSQP (cut + box) with a 2 ms budget and Clarabel (exact
cones) with a 4 ms budget (``--budgets``: other budgets, in seconds, per back-end; a
back-end may be given more than once), 20 s closed-loop runs: the unbudgeted run (the default cold
start at the first step), the unbudgeted run after ``initialize()``, ``--repeats`` runs of
the budgeted cold start (no ``initialize()``: it runs across the first steps) and as
many budgeted runs after ``initialize()``; and the converged NLP (Clarabel, exact cones,
``sqp_iterations=100``). Reported per run: the step at which the cold start's plan is
taken up, the tracking after 2 s (sum of the RMS of x_e, y_e, ψ_e over t ≥ 2 s) against
the unbudgeted run's and the unbudgeted run after ``initialize()``, the closed-loop cost
against the NLP's, the largest step time (the first step included), tube containment,
the largest step's own CPU time (the thread's), the steps beyond the budget + 0.2 ms with
their causes (``sqp_tube.benchmarks.common.miss_cause``: "preempted" — another task ran on
the controller's CPU — "not running", "slow CPU", ...), the set excess of the first plan
taken up, fallbacks and the steps whose Problem 1 was
handed over to exact cones (``StepRecord.p1_handed_over``); then, per budgeted
configuration, the spread over the repeats (closed-loop cost, worst tracking, most
fallbacks, least containment). Writes ``cold_start.json`` and
``cold_start.md`` with the machine's load. ``docs/results/cold-start.md`` explains the
numbers.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import numpy as np  # noqa: E402

from sqp_tube import TubeMPC, TubeMPCConfig  # noqa: E402
from sqp_tube.benchmarks import common  # noqa: E402
from sqp_tube.scenarios import get  # noqa: E402
from sqp_tube.simulation import simulate  # noqa: E402

CONFIGS = (("osqp", "linearized", 0.002), ("clarabel", "soc", 0.004))
MODES = {"osqp": "linearized", "clarabel": "soc"}
#: What is kept of each step beyond the budget + allowance (``common.budget_misses``).
MISS_FIELDS = ("step", "ms", "cpu_ms", "involuntary_switches", "cause")


def parse_budgets(text: str) -> tuple[tuple[str, str, float], ...]:
    """``"osqp=0.002,osqp=0.003"`` → the configurations to run."""
    out = []
    for item in text.split(","):
        backend, _, value = item.partition("=")
        if backend not in MODES or not value:
            raise SystemExit(f"--budgets: expected BACKEND=SECONDS with BACKEND in {sorted(MODES)}, got {item!r}")
        out.append((backend, MODES[backend], float(value)))
    return tuple(out)


def run(name: str, backend: str, mode: str, budget: float | None = None, initialize: bool = False) -> dict:
    sc = get(name)
    ctrl = TubeMPC(sc.path, config=sc.controller_config().replace(norm_mode=mode, step_budget=budget), backend=backend)
    excess: list[float] = []
    if not initialize and budget is not None:  # the first plan taken up: its set excess
        prepare = ctrl._prepare_cold

        def watched(*args, **kwargs):
            prepare(*args, **kwargs)
            if not ctrl._cold1 and not excess:
                excess.append(ctrl.p1.set_excess(ctrl.p1.z))

        ctrl._prepare_cold = watched
    mon = common.LoadMonitor()
    cpu = common.StepCPU(ctrl, sc.n_steps)  # (per step: its CPU time and context switches)
    res = simulate(ctrl, sc, initialize=initialize)
    res.step_cpu = cpu
    misses = common.budget_misses(budget, [res])
    beyond = misses.get("budget_beyond_allowance", [])
    if initialize:
        excess.append(float("nan"))
    m = res.metrics()
    total = np.asarray(res.columns["thrust_s"], dtype=float)  # each call's latency: what the budget bounds
    return {
        "take_up_step": next((k for k, r in enumerate(res.records) if not r.p1_fallback), None),
        "tracking_after_2s": m["rms_x_e_after_2s"] + m["rms_y_e_after_2s"] + m["rms_psi_e_after_2s"],
        "closed_loop_cost": m["closed_loop_cost"],
        "max_step_ms": float(1e3 * total.max()),
        "tube_containment": m["tube_containment_share"],
        "fallbacks": m["fallbacks"],
        "p1_handovers": m["p1_handovers"],
        "first_plan_excess": excess[0] if excess else None,
        "others_cores": mon.stop()["others_cores"],
        "max_step_cpu_ms": float(1e3 * cpu.cpu_s[: cpu.count][int(np.argmax(total[: cpu.count]))]),
        "beyond_allowance": [{k: b[k] for k in MISS_FIELDS} for b in beyond],
    }


def beyond_text(r: dict, budgeted: bool) -> str:
    """The steps beyond the budget + allowance of a run and why (``common.miss_cause``)."""
    if not budgeted:
        return "—"
    causes = Counter(b["cause"] for b in r["beyond_allowance"])
    return str(len(r["beyond_allowance"])) + "".join(f", {n} {c}" for c, n in sorted(causes.items()))


SPREAD_HEAD = ["scenario", "back-end", "budget", "run", "runs", "closed-loop cost vs NLP: min / median / max",
               "tracking after 2 s vs unbudgeted: worst", "fallbacks: max", "tube containment: min"]  # fmt: skip


def spread_rows(runs: list[dict]) -> list[list]:
    """Per budgeted configuration and kind of run, the spread over its repeats: a budget
    shares its time with the machine, and one run of several can take another course
    (a Problem 2 cut short early lets the vehicle leave its tube)."""
    free = {(r["scenario"], r["backend"]): r for r in runs if r["run"] == "unbudgeted"}
    groups: dict[tuple, list[dict]] = {}
    for r in runs:
        if r["run"].startswith("budgeted"):
            groups.setdefault((r["scenario"], r["backend"], r["norm_mode"], r["budget_s"], r["run"]), []).append(r)
    rows = []
    for (name, backend, mode, budget, label), rs in groups.items():
        cost = np.array([r["closed_loop_cost"] / r["nlp_cost"] - 1.0 for r in rs]) * 100
        base = free[(name, backend)]["tracking_after_2s"]
        worst = max(100 * (r["tracking_after_2s"] / base - 1) for r in rs)
        rows.append([
            name, f"{backend} ({mode})", f"{budget * 1e3:g} ms", label, len(rs),
            f"{cost.min():+.2f} / {np.median(cost):+.2f} / {cost.max():+.2f} %", f"{worst:+.1f} %",
            max(r["fallbacks"] for r in rs), common.fmt(min(r["tube_containment"] for r in rs), ".3f"),
        ])  # fmt: skip
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenarios", default="paper-w1,paper-w2")
    ap.add_argument("--budgets", default=",".join(f"{b}={s:g}" for b, _, s in CONFIGS))
    ap.add_argument("--out", default="bench_results/cold_start")
    args = ap.parse_args()
    configs = parse_budgets(args.budgets)
    warnings.simplefilter("ignore")  # the cold steps are flagged fallbacks: ControllerDegraded
    load_before = common.machine_load()
    rows, out = [], {"runs": []}
    for name in args.scenarios.split(","):
        sc = get(name)
        nlp = TubeMPC(sc.path, config=sc.controller_config(TubeMPCConfig(sqp_iterations=100, norm_mode="soc")))
        J = simulate(nlp, sc).metrics()["closed_loop_cost"]
        unbudgeted: dict[str, tuple[dict, dict]] = {}
        for backend, mode, budget in configs:
            first = backend not in unbudgeted  # (the unbudgeted runs once per back-end)
            if first:
                unbudgeted[backend] = (run(name, backend, mode), run(name, backend, mode, initialize=True))
            free, init = unbudgeted[backend]
            cases = [("unbudgeted", free), ("unbudgeted + initialize()", init)] if first else []
            cases += [("budgeted cold start", run(name, backend, mode, budget)) for _ in range(args.repeats)]
            cases += [("budgeted + initialize()", run(name, backend, mode, budget, True)) for _ in range(args.repeats)]
            for label, r in cases:
                r.update(scenario=name, backend=backend, norm_mode=mode, budget_s=budget, run=label, nlp_cost=J)
                out["runs"].append(r)
                budgeted = label.startswith("budgeted")
                rows.append([
                    name, f"{backend} ({mode})", f"{budget * 1e3:g} ms" if budgeted else "—", label,
                    r["take_up_step"] if label == "budgeted cold start" else "—",
                    common.fmt(r["first_plan_excess"], "+.4f") if label == "budgeted cold start" else "—",
                    f"{100 * (r['tracking_after_2s'] / free['tracking_after_2s'] - 1):+.1f} %",
                    f"{100 * (r['tracking_after_2s'] / init['tracking_after_2s'] - 1):+.1f} %",
                    f"{100 * (r['closed_loop_cost'] / J - 1):+.2f} %",
                    common.fmt(r["max_step_ms"]), common.fmt(r["max_step_cpu_ms"]), beyond_text(r, budgeted),
                    common.fmt(r["tube_containment"], ".3f"),
                    r["fallbacks"], r["p1_handovers"], common.fmt(r["others_cores"], ".2f"),
                ])  # fmt: skip
                print(" | ".join(str(c) for c in rows[-1]), flush=True)
    head = ["scenario", "back-end", "budget", "run", "take-up step", "first plan's set excess",
            "tracking after 2 s vs unbudgeted", "vs unbudgeted + initialize()", "closed-loop cost vs NLP",
            "largest step ms (first incl.)", "its CPU ms", "steps beyond budget + 0.2 ms: causes",
            "tube containment", "fallbacks", "hand-overs",
            "others' CPU"]  # fmt: skip
    md = "\n".join([
        "# The budgeted cold start (bench/cold_start.py)", "",
        common.md_table(head, rows), "",
        "## Spread of the budgeted runs", "",
        common.md_table(SPREAD_HEAD, spread_rows(out["runs"])), "",
        "## Provenance", "",
        common.environment_markdown(common.environment(), common.machine_load()), "",
    ])  # fmt: skip
    out.update(load_before=load_before, load_after=common.machine_load(), environment=common.environment())
    path = Path(args.out)
    path.mkdir(parents=True, exist_ok=True)
    common.write_json(path / "cold_start.json", out)
    (path / "cold_start.md").write_text(md, encoding="utf-8")
    print(f"wrote: {path / 'cold_start.json'}, {path / 'cold_start.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
