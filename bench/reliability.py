"""Reliability experiments of issue 7: QP faults, disturbances beyond the bound, random runs.

Usage::

    python bench/reliability.py [--section faults|excess|random|all] [--seeds 3]
                                [--random-runs 200] [--out DIR]

Prints Markdown tables (and, with ``--out``, writes ``reliability.md`` and
``reliability.json``). Every run is the paper's closed loop (δ = 0.1 s, plant RK4
with 10 substeps) with Clarabel inside; the tests in ``tests/test_reliability_*.py``
check the same properties on shorter runs.

* **faults** — :class:`solvers.faults.FaultInjectingBackend` around both problems,
  every fault mode (exception, infeasible, nan, nan_solved, time_limit, max_iter)
  drawn uniformly, at 10 % and 50 % of the solves, over the 20 s of paper-w1 and
  paper-w2; faults throughout, or for t < 10 s only (recovery). Position error
  ``‖(x_e, y_e)‖`` against the fault-free run.
* **excess** — disturbances beyond the declared bound ω̄ (ω2 × 2, × 3, × 4 for
  8–12 s; a step current switched on at 8 s; the vehicle kicked 2 m sideways at
  10 s): largest slack and tube violation while the excess lasts, and how long the
  controller takes to get back into its tube once it ends.
* **random** — random initial errors, sinusoid/circle paths and bounded random
  disturbances within ω̄1 (the property test's space, longer runs): thrust within
  limits at every step, share of runs with full tube containment.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path as FilePath

import numpy as np

import solvers
from solvers.faults import FAULT_MODES, FaultInjectingBackend
from sqp_tube import paths, provenance
from sqp_tube.config import TubeMPCConfig
from sqp_tube.controller import TubeMPC
from sqp_tube.disturbances import BoundedRandom, Constant, FromCallable, Omega1, Omega2, Scaled, Sum
from sqp_tube.plant import Plant
from sqp_tube.scenarios import Scenario, paper_w1, paper_w2

OMEGA1_BAR = np.array([90.0, 250.0, 10.0])
TOL = 1e-9  # tube containment tolerance (SPEC §9)


# ----------------------------------------------------------------------------- loop
@dataclass
class Run:
    """Per-step columns of one closed-loop run (index k ↔ t_k = kδ)."""

    t: np.ndarray
    error: np.ndarray  # X̃_e(t_k), (n, 6)
    tau: np.ndarray  # (n, 3)
    cols: dict[str, np.ndarray] = field(default_factory=dict)
    reasons: list[str] = field(default_factory=list)  # fallback_reason of each fallback step

    @property
    def pos_err(self) -> np.ndarray:
        return np.hypot(self.error[:, 0], self.error[:, 1])


RECORD_FIELDS = (
    "fallback",
    "p1_fallback",
    "p2_fallback",
    "bad_measurement",
    "max_slack",
    "max_slack_excl0",
    "tube_violation",
    "tube_size",
    "total_s",
)


def run_loop(ctrl: TubeMPC, scenario: Scenario, disturbance=None, before_step=None, duration=None) -> Run:
    """The closed loop of :func:`sqp_tube.simulation.simulate`, with two hooks:
    ``before_step(k, t, x, ctrl) -> x`` may switch faults or move the vehicle, and the
    plant's disturbance may differ from the scenario's (beyond what ctrl was told)."""
    dt = scenario.dt
    n = int(round((scenario.duration if duration is None else duration) / dt))
    plant = Plant(ctrl.params, scenario.disturbance if disturbance is None else disturbance, scenario.plant_substeps)
    x = scenario.initial_state()
    ctrl.reset()
    err, taus = np.empty((n, 6)), np.empty((n, 3))
    cols = {name: np.empty(n) for name in RECORD_FIELDS}
    reasons: list[str] = []
    for k in range(n):
        t = k * dt
        if before_step is not None:
            x = before_step(k, t, x, ctrl)
        tau = ctrl.step(t, x)
        rec = ctrl.last
        taus[k], err[k] = tau, rec.error_state
        for name in RECORD_FIELDS:
            cols[name][k] = getattr(rec, name)
        if rec.fallback:
            reasons.append(rec.fallback_reason)
        x = plant.step(x, tau, t, dt)
    return Run(np.arange(n) * dt, err, taus, cols, reasons)


def fallback_summary(reasons: list[str]) -> str:
    """``"2 (P2 time_limit ×2)"``: count and the distinct reasons of fallback steps."""
    if not reasons:
        return "0"
    kinds = sorted(set(reasons))
    return f"{len(reasons)} (" + ", ".join(f"{r} ×{reasons.count(r)}" for r in kinds) + ")"


def thrust_ok(run: Run, params) -> bool:
    """Finite and inside ``[F_min, F_max]`` at every step."""
    tau = run.tau
    return bool(np.all(np.isfinite(tau)) and np.all(tau <= params.tau_max) and np.all(tau >= params.tau_min))


# --------------------------------------------------------------------------- faults
class RecordingFaults(FaultInjectingBackend):
    """Fault injection that also checks the warm start after each failed solve:
    ``stale`` counts warm starts after a failure that still carry duals."""

    def __init__(self, inner, rate, seed):
        super().__init__(inner, rate, modes=FAULT_MODES, seed=seed)
        self._failed = False
        self.stale = 0
        self.resets = 0

    def warm_start(self, z=None, y=None):
        if self._failed:
            if y is not None and np.any(y):
                self.stale += 1
            else:
                self.resets += 1
            self._failed = False
        super().warm_start(z, y)

    def solve(self):
        try:
            res = super().solve()
        except Exception:
            self._failed = True
            raise
        self._failed = not (res.status.usable and np.all(np.isfinite(res.z)))
        return res


def faulty_controller(scenario: Scenario, rate: float, seed: int) -> tuple[TubeMPC, list]:
    cfg = scenario.controller_config()
    made: list[RecordingFaults] = []

    def factory():
        b = RecordingFaults(solvers.get("clarabel", **cfg.qp_settings()), rate, seed=1000 * seed + len(made))
        made.append(b)
        return b

    return TubeMPC(scenario.path, config=cfg, backend=factory), made


def local_feedback_steps(p2_fallback: np.ndarray, n2: int) -> int:
    """Steps on the local-feedback escalation (more than N2 consecutive P2 failures)."""
    run = count = 0
    for f in p2_fallback:
        run = run + 1 if f else 0
        count += run > n2
    return count


def fault_rows(seeds: int) -> list[dict]:
    rows = []
    for make in (paper_w1, paper_w2):
        sc = make()
        ref = run_loop(TubeMPC(sc.path, config=sc.controller_config()), sc)
        after2, after15 = ref.t >= 2.0, ref.t >= 15.0
        rows.append(
            {
                "scenario": sc.name,
                "rate": 0.0,
                "faults_until_s": None,
                "seed": None,
                "faults_p1": 0,
                "faults_p2": 0,
                "fallback_p1": int(ref.cols["p1_fallback"].sum()),
                "fallback_p2": int(ref.cols["p2_fallback"].sum()),
                "local_feedback": 0,
                "thrust_ok": thrust_ok(ref, TubeMPC(sc.path).params),
                "max_err_2_10": float(ref.pos_err[after2 & (ref.t < 10)].max()),
                "max_err_after_15": float(ref.pos_err[after15].max()),
                "rms_err_after_2": float(np.sqrt(np.mean(ref.pos_err[after2] ** 2))),
                "stale_warm_starts": 0,
                "max_step_ms": float(ref.cols["total_s"].max() * 1e3),
            }
        )
        for rate in (0.1, 0.5):
            for until in (None, 10.0):
                for seed in range(seeds):
                    ctrl, made = faulty_controller(sc, rate, seed)

                    def schedule(k, t, x, ctrl, until=until, made=made):
                        for b in made:
                            b.enabled = until is None or t < until
                        return x

                    run = run_loop(ctrl, sc, before_step=schedule)
                    rows.append(
                        {
                            "scenario": sc.name,
                            "rate": rate,
                            "faults_until_s": until,
                            "seed": seed,
                            "faults_p1": made[0].faults,
                            "faults_p2": made[1].faults,
                            "fallback_p1": int(run.cols["p1_fallback"].sum()),
                            "fallback_p2": int(run.cols["p2_fallback"].sum()),
                            "local_feedback": local_feedback_steps(run.cols["p2_fallback"], ctrl.config.n2),
                            "thrust_ok": thrust_ok(run, ctrl.params),
                            "max_err_2_10": float(run.pos_err[after2 & (run.t < 10)].max()),
                            "max_err_after_15": float(run.pos_err[after15].max()),
                            "rms_err_after_2": float(np.sqrt(np.mean(run.pos_err[after2] ** 2))),
                            "stale_warm_starts": sum(b.stale for b in made),
                            "max_step_ms": float(run.cols["total_s"].max() * 1e3),
                        }
                    )
    return rows


def fault_table(rows: list[dict]) -> str:
    out = [
        "| scenario | fault rate | faults during | seed | faults P1/P2 | fallback steps P1/P2 | "
        "local-feedback steps | thrust finite, in limits | max ‖e‖ 2–10 s (m) | max ‖e‖ ≥ 15 s (m) | "
        "RMS ‖e‖ ≥ 2 s (m) | stale duals after failure | max step (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        during = (
            "—" if r["rate"] == 0 else ("0–20 s" if r["faults_until_s"] is None else f"0–{r['faults_until_s']:g} s")
        )
        out.append(
            f"| {r['scenario']} | {r['rate']:.0%} | {during} | {'—' if r['seed'] is None else r['seed']} | "
            f"{r['faults_p1']}/{r['faults_p2']} | {r['fallback_p1']}/{r['fallback_p2']} | {r['local_feedback']} | "
            f"{'yes' if r['thrust_ok'] else '**NO**'} | {r['max_err_2_10']:.3f} | {r['max_err_after_15']:.3f} | "
            f"{r['rms_err_after_2']:.3f} | {r['stale_warm_starts']} | {r['max_step_ms']:.1f} |"
        )
    return "\n".join(out)


# --------------------------------------------------------------------------- excess
def switched(inner, on: float, off: float = math.inf, name: str = "switched") -> FromCallable:
    """``inner`` acting only for ``on ≤ t < off`` (declared bound: zero, i.e. unannounced)."""
    return FromCallable(lambda t, x: inner(t, x) if on <= t < off else np.zeros(3), bound=np.zeros(3), name=name)


def window_scaled(inner, factor: float, on: float, off: float) -> FromCallable:
    """``inner``, multiplied by ``factor`` for ``on ≤ t < off``; keeps ``inner``'s declared bound."""
    return FromCallable(
        lambda t, x: (factor if on <= t < off else 1.0) * inner(t, x),
        bound=inner.bound,
        name=f"{factor:g}x{inner.name} {on:g}-{off:g}s",
    )


def kick(at: float, metres: float = 2.0):
    """Teleport the vehicle ``metres`` to the left of the path (normal to ψ_m) at ``t = at``."""

    def before(k, t, x, ctrl):
        if abs(t - at) < 1e-9:
            psi = ctrl.path.reference(t).psi_m
            x = x.copy()
            x[0] -= metres * math.sin(psi)
            x[1] += metres * math.cos(psi)
        return x

    return before


def excess_cases():
    """(name, scenario, plant disturbance, before_step, excess on, excess off)."""
    w1, w2 = paper_w1(), paper_w2()
    cur3, cur8 = Constant(3.0 * OMEGA1_BAR), Constant(8.0 * OMEGA1_BAR)
    return [
        ("ω2 × 2, whole run (from 2 s)", w2, Scaled(Omega2(), 2.0), None, 2.0, 20.0),
        ("ω2 × 3, whole run (from 2 s)", w2, Scaled(Omega2(), 3.0), None, 2.0, 20.0),
        ("ω2 × 4 for 8–12 s", w2, window_scaled(Omega2(), 4.0, 8.0, 12.0), None, 8.0, 12.0),
        ("ω1 + current 3 ω̄1 from 8 s", w1, Sum(Omega1(), switched(cur3, 8.0)), None, 8.0, 20.0),
        ("ω1 + current 8 ω̄1 for 8–12 s", w1, Sum(Omega1(), switched(cur8, 8.0, 12.0)), None, 8.0, 12.0),
        ("ω1, kicked 2 m at 10 s", w1, None, kick(10.0), 10.0, 10.0),
        ("ω2, kicked 2 m at 10 s", w2, None, kick(10.0), 10.0, 10.0),
    ]


def back_in_tube(run: Run, off: float) -> float | None:
    """Seconds after ``off`` until the tube holds again for the rest of the run (None: never)."""
    viol = run.cols["tube_violation"] > TOL
    after = np.nonzero(run.t >= off - 1e-9)[0]
    bad = after[viol[after]]
    if bad.size == 0:
        return 0.0
    last = int(bad[-1])
    return None if last + 1 >= run.t.size else float(run.t[last + 1] - off)


def excess_rows(norm_mode: str = "linearized") -> list[dict]:
    rows = []
    for name, sc, dist, before, on, off in excess_cases():
        ctrl = TubeMPC(sc.path, config=sc.controller_config(TubeMPCConfig(norm_mode=norm_mode)))
        error = ""
        try:
            run = run_loop(ctrl, sc, disturbance=dist, before_step=before)
        except Exception as exc:  # the experiment is that there is none
            error = f"{type(exc).__name__}: {exc}"
            rows.append({"case": name, "exception": error})
            continue
        during = (run.t >= on - 1e-9) & (run.t <= max(off, on + 2.0) + 1e-9)
        late = run.t >= off + 5.0
        viol = run.cols["tube_violation"]
        rows.append(
            {
                "case": name,
                "exception": error,
                "thrust_ok": thrust_ok(run, ctrl.params),
                "fallbacks": fallback_summary(run.reasons),
                "max_slack_during": float(run.cols["max_slack"][during].max()),
                "violation_steps_during": int(np.sum(viol[during] > TOL)),
                "max_violation_during": float(viol[during].max()),
                "max_err_during": float(run.pos_err[during].max()),
                "back_in_tube_s": back_in_tube(run, off) if off < run.t[-1] else None,
                "max_slack_late": float(run.cols["max_slack"][late].max()) if late.any() else None,
                "max_violation_late": float(viol[late].max()) if late.any() else None,
            }
        )
    return rows


def _f(v, fmt="{:.3g}"):
    return "—" if v is None else fmt.format(v)


def excess_table(rows: list[dict]) -> str:
    out = [
        "| case | exception | thrust finite, in limits | fallbacks | max slack during | tube-violation steps "
        "during | max tube violation during | max ‖e‖ during (m) | back in tube after (s) | "
        "max slack ≥ end + 5 s | max violation ≥ end + 5 s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["exception"]:
            out.append(f"| {r['case']} | **{r['exception']}** |" + " |" * 9)
            continue
        out.append(
            f"| {r['case']} | none | {'yes' if r['thrust_ok'] else '**NO**'} | {r['fallbacks']} | "
            f"{_f(r['max_slack_during'])} | {r['violation_steps_during']} | {_f(r['max_violation_during'])} | "
            f"{r['max_err_during']:.2f} | {_f(r['back_in_tube_s'], '{:.1f}')} | {_f(r['max_slack_late'])} | "
            f"{_f(r['max_violation_late'])} |"
        )
    return "\n".join(out)


# --------------------------------------------------------------------------- random
def random_case(rng: np.random.Generator):
    """One draw of the property test's space: path, initial error, disturbance scale."""
    if rng.random() < 0.5:
        path = paths.Sinusoid(
            amplitude=rng.uniform(0.0, 2.0), frequency=rng.uniform(0.2, 1.5), speed=rng.uniform(0.5, 1.5)
        )
    else:
        path = paths.Circle(radius=rng.uniform(2.0, 30.0), speed=rng.choice([-1, 1]) * rng.uniform(0.5, 1.5))
    err0 = np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-0.5, 0.5, 1), rng.uniform(-0.5, 0.5, 3)])
    return path, err0, rng.uniform(0.0, 1.0), int(rng.integers(2**31))


def random_rows(n_runs: int, duration: float, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    rejected, shares, full, ok, worst, reasons = 0, [], 0, 0, 0.0, []
    runs = 0
    while runs < n_runs:
        path, err0, scale, dseed = random_case(rng)
        dist = BoundedRandom(scale * OMEGA1_BAR, seed=dseed)
        try:
            ctrl = TubeMPC(path, config=TubeMPCConfig(omega_bar=OMEGA1_BAR))
        except ValueError:  # the path needs more thrust than alpha * limits: rejected at construction
            rejected += 1
            continue
        sc = Scenario("random", path, dist, err0, duration=duration, omega_bar=OMEGA1_BAR)
        run = run_loop(ctrl, sc)
        runs += 1
        inside = run.cols["tube_violation"] <= TOL
        shares.append(float(inside.mean()))
        full += bool(inside.all())
        ok += thrust_ok(run, ctrl.params)
        worst = max(worst, float(run.cols["tube_violation"].max()))
        reasons += run.reasons
    return {
        "runs": runs,
        "duration_s": duration,
        "rejected_paths": rejected,
        "thrust_ok_runs": ok,
        "full_containment_runs": full,
        "mean_containment_share": float(np.mean(shares)),
        "min_containment_share": float(np.min(shares)),
        "largest_violation": worst,
        "fallbacks": fallback_summary(reasons),
    }


def random_table(r: dict) -> str:
    return "\n".join(
        [
            "| runs × duration | paths rejected at construction | thrust finite, in limits | full tube containment | "
            "mean / min containment share | largest tube violation | fallbacks |",
            "|---|---|---|---|---|---|---|",
            f"| {r['runs']} × {r['duration_s']:g} s | {r['rejected_paths']} | {r['thrust_ok_runs']}/{r['runs']} | "
            f"{r['full_containment_runs']}/{r['runs']} ({r['full_containment_runs'] / r['runs']:.0%}) | "
            f"{r['mean_containment_share']:.3f} / {r['min_containment_share']:.3f} | {r['largest_violation']:.3g} | "
            f"{r['fallbacks']} |",
        ]
    )


# ----------------------------------------------------------------------------- main
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--section", choices=("faults", "excess", "random", "all"), default="all")
    ap.add_argument("--seeds", type=int, default=3, help="fault schedules per configuration")
    ap.add_argument("--random-runs", type=int, default=200)
    ap.add_argument("--random-duration", type=float, default=5.0)
    ap.add_argument("--norm-mode", choices=("linearized", "soc"), default="linearized", help="for --section excess")
    ap.add_argument("--out", type=FilePath, default=None, help="directory for reliability.md / .json")
    args = ap.parse_args()
    t0 = time.perf_counter()
    prov = provenance.gather()
    md = ["# Reliability (issue 7)", "", provenance.to_markdown(prov), ""]
    data: dict = {"provenance": prov}
    if args.section in ("faults", "all"):
        data["faults"] = rows = fault_rows(args.seeds)
        md += ["## QP faults (all modes, both problems; Clarabel inside)", "", fault_table(rows), ""]
    if args.section in ("excess", "all"):
        data["excess"] = rows = excess_rows(args.norm_mode)
        md += [f"## Beyond the declared bound (norm_mode={args.norm_mode})", "", excess_table(rows), ""]
    if args.section in ("random", "all"):
        data["random"] = r = random_rows(args.random_runs, args.random_duration)
        md += ["## Random initial errors, paths and bounded disturbances (within ω̄1)", "", random_table(r), ""]
    md.append(f"_wall time {time.perf_counter() - t0:.0f} s_")
    text = "\n".join(md)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "reliability.md").write_text(text + "\n", encoding="utf-8")
        (args.out / "reliability.json").write_text(json.dumps(data, indent=2, default=str) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
