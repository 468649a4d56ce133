"""``sqp-tube bench condensed``: a dense condensed QP for dense active-set solvers (prototype).

Question: for daqp, quadprog and proxqp (dense), does eliminating the states
through the dynamics (condensing) beat handing them the sparse QP?

1. *Capture*: the tube MPC runs the scenario (``--steps`` steps, Clarabel, at
   each horizon of ``--horizons``) behind a recording back-end that keeps every
   QP as it is solved (``P``, ``q``, ``A``, ``l``, ``u``) and Clarabel's solution.
2. *Condense* (per QP, timed): the equality rows (initial state, dynamics,
   tube-size dynamics) give the states ``z_D`` (``X``, ``S`` or ``Z``) from the
   free variables ``z_F`` (inputs, γ, slacks): ``E_D z_D + E_F z_F = e``; with
   the rows and states ordered by stage ``E_D`` is unit lower triangular, so
   ``z_D = T z_F + t`` costs one triangular solve. Then ``H = MᵀPM``,
   ``g = Mᵀ(Pm + q)``, ``C = A_I M`` for the inequality rows, ``z = M z_F + m``.
3. *Solve* each QP with: the sparse back-ends the controller uses (``osqp``,
   ``clarabel``, ``qpsolvers:daqp`` / ``quadprog`` / ``proxqp``: update + solve
   on the captured data) and the condensed form with ``daqp`` (cold, and
   warm-started with the previous active set), ``quadprog`` and proxqp dense
   (warm-started), called directly. The time of a condensed variant is
   condensing + solve + expansion.

Reported per horizon and problem: median / p99 time per QP of each variant, the
solution's largest deviation from Clarabel's, failures. Nothing here is wired
into the controller: this is the measurement that decides whether to.
Writes ``condensed.json`` and ``condensed.md``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path as FilePath
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from solvers.base import QPBackend
from sqp_tube.benchmarks import common
from sqp_tube.benchmarks.common import RunSpec, fmt, md_table

__all__ = ["RecordingBackend", "CapturedQP", "Condenser", "capture", "run"]


_SOLVED = ("solved", "solved_inaccurate")


class CapturedQP:
    """One QP as solved: symmetric dense-able data and the reference solution."""

    __slots__ = ("P_data", "q", "A_data", "l", "u", "z_ref", "status")

    def __init__(self, P_data, q, A_data, l, u, z_ref, status) -> None:
        self.P_data, self.q, self.A_data, self.l, self.u = P_data, q, A_data, l, u
        self.z_ref, self.status = z_ref, status


class RecordingBackend(QPBackend):
    """Wraps a back-end; keeps a copy of every QP it solves (and the solution)."""

    def __init__(self, inner: QPBackend) -> None:
        super().__init__(inner.settings)
        self.inner = inner
        self.name = f"recording:{inner.name}"  # type: ignore[misc]
        self.supports_cones = inner.supports_cones  # type: ignore[misc]
        self.captured: list[CapturedQP] = []
        self.start = 0  # index of the first QP after the cold first step (set by capture)

    def _setup(self, P, q, A, cones) -> None:
        self.P_pattern = sp.csc_matrix((np.zeros(P.nnz), P.indices, P.indptr), shape=P.shape)
        self.A_pattern = sp.csc_matrix((np.zeros(A.nnz), A.indices, A.indptr), shape=A.shape)
        self._P, self._q, self._A = np.array(P.data, float), np.array(q, float), np.array(A.data, float)
        self.inner.setup(P, q, A, self._l, self._u, cones)

    def _update(self, q, bounds, P_data, A_data, cone_data, cone_offset) -> None:
        if q is not None:
            self._q[:] = q
        if P_data is not None:
            self._P[:] = P_data
        if A_data is not None:
            self._A[:] = A_data
        self.inner.update(
            q=q,
            l=self._l if bounds else None,
            u=self._u if bounds else None,
            P_data=P_data,
            A_data=A_data,
            cone_data=cone_data,
            cone_offset=cone_offset,
        )

    def _warm_start(self, z, y) -> None:
        self.inner.warm_start(z=z, y=y)

    def _solve(self):
        res = self.inner.solve()
        self.captured.append(
            CapturedQP(
                self._P.copy(),
                self._q.copy(),
                self._A.copy(),
                self._l.copy(),
                self._u.copy(),
                np.array(res.z, float),
                res.status.value,
            )
        )
        return res


def capture(n: int, steps: int, scenario: str = "paper-w1"):
    """Run the tube MPC (Clarabel) for ``steps`` steps at horizon ``n``; returns
    ``(controller, [P1 recorder, P2 recorder])``."""
    import solvers
    from sqp_tube.controller import TubeMPC
    from sqp_tube.simulation import simulate

    spec = RunSpec(scenario, "clarabel", "linearized", steps=steps, n1=n, n2=n)  # dense solvers take no cones
    sc = spec.build_scenario()
    cfg = spec.build_config(sc)
    recorders: list[RecordingBackend] = []

    def factory() -> RecordingBackend:
        rec = RecordingBackend(solvers.get("clarabel", **cfg.qp_settings()))
        recorders.append(rec)
        return rec

    ctrl = TubeMPC(sc.path, config=cfg, backend=factory)

    def after_step(k: int, total: int) -> None:
        if k == 1:  # the cold first step (several SQP iterations) is not part of the sample
            for rec in recorders:
                rec.start = len(rec.captured)

    simulate(ctrl, sc, progress=after_step)
    return ctrl, recorders


# ------------------------------------------------------------------- condensing
class Condenser:
    """Eliminates the states of one shooting problem's QP (structure fixed at construction).

    Parameters
    ----------
    problem : NominalProblem or AncillaryProblem
        Supplies the variable and row layout (``Z`` or ``X``/``S``, ``init_rows``,
        ``dyn.rows``, ``sdyn_rows``).
    P_pattern, A_pattern : scipy CSC
        The frozen patterns of the QP (upper-triangular P).
    """

    def __init__(self, problem, P_pattern: sp.csc_matrix, A_pattern: sp.csc_matrix) -> None:
        if hasattr(problem, "S"):  # Problem 2: X and S; rows init X, dyn, init S, tube dynamics
            dep = np.concatenate([problem.X.ravel(), problem.S.ravel()])
            eq = np.concatenate(
                [problem.init_rows[:6], problem.dyn.rows.ravel(), problem.init_rows[6:], problem.sdyn_rows.ravel()]
            )
        else:  # Problem 1: Z; rows init, dyn
            dep = problem.Z.ravel()
            eq = np.concatenate([problem.init_rows.ravel(), problem.dyn.rows.ravel()])
        n, m = A_pattern.shape[1], A_pattern.shape[0]
        if dep.size != eq.size:
            raise ValueError(f"condensing needs as many equality rows ({eq.size}) as states ({dep.size})")
        self.dep, self.eq = dep, eq
        self.free = np.setdiff1d(np.arange(n), dep)
        self.ineq = np.setdiff1d(np.arange(m), eq)
        self.n, self.m = n, m
        self._P_rows, self._P_cols = P_pattern.indices, np.repeat(np.arange(n), np.diff(P_pattern.indptr))
        self._A_rows, self._A_cols = A_pattern.indices, np.repeat(np.arange(n), np.diff(A_pattern.indptr))
        self._P = np.zeros((n, n))
        self._A = np.zeros((m, n))

    def dense(self, qp: CapturedQP) -> tuple[np.ndarray, np.ndarray]:
        """Full symmetric P and dense A of a captured QP (written in preallocated arrays)."""
        P, A = self._P, self._A
        P[:] = 0.0
        P[self._P_rows, self._P_cols] = qp.P_data
        P[self._P_cols, self._P_rows] = qp.P_data
        A[:] = 0.0
        A[self._A_rows, self._A_cols] = qp.A_data
        return P, A

    def condense(self, qp: CapturedQP):
        """``(H, g, C, lo, hi, M, m)``: the condensed QP over ``z_F`` and the expansion."""
        P, A = self.dense(qp)
        Ee = A[self.eq]
        E_D, E_F = Ee[:, self.dep], Ee[:, self.free]
        e = qp.u[self.eq]
        rhs = np.column_stack([e, -E_F])
        sol = sla.solve_triangular(E_D, rhs, lower=True, unit_diagonal=True, check_finite=False)
        t, T = sol[:, 0], sol[:, 1:]
        nf = self.free.size
        M = np.zeros((self.n, nf))
        M[self.dep] = T
        M[self.free, np.arange(nf)] = 1.0
        mvec = np.zeros(self.n)
        mvec[self.dep] = t
        PM = P @ M
        H = M.T @ PM
        H = 0.5 * (H + H.T)
        g = M.T @ (P @ mvec + qp.q)
        AI = A[self.ineq]
        C = AI @ M
        off = AI @ mvec
        lo, hi = qp.l[self.ineq] - off, qp.u[self.ineq] - off
        return H, g, C, lo, hi, M, mvec

    def quality(self, qp: CapturedQP, z: np.ndarray) -> tuple[float, float]:
        """Relative objective gap to the reference solution (NaN if Clarabel did not solve
        this QP) and largest row violation of ``z``."""
        P, A = self.dense(qp)

        def f(v):
            return 0.5 * v @ P @ v + qp.q @ v

        Az = A @ z
        viol = max(float(np.max(Az - qp.u)), float(np.max(qp.l - Az)), 0.0)
        if qp.status not in _SOLVED:
            return float("nan"), viol
        ref = f(qp.z_ref)
        return abs(f(z) - ref) / max(1.0, abs(ref)), viol

    def check_triangular(self, qp: CapturedQP) -> bool:
        _, A = self.dense(qp)
        E_D = A[self.eq][:, self.dep]
        return bool(np.allclose(np.triu(E_D, 1), 0.0) and np.allclose(np.diag(E_D), 1.0))


# ---------------------------------------------------------------------- solvers
def _finite_rows(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.isfinite(lo) | np.isfinite(hi)


def _daqp(warm: bool) -> Callable:
    import daqp

    state: dict[str, Any] = {"sense": None}

    def solve(H, g, C, lo, hi):
        keep = _finite_rows(lo, hi)
        Ck, lk, hk = np.ascontiguousarray(C[keep]), np.clip(lo[keep], -1e30, 1e30), np.clip(hi[keep], -1e30, 1e30)
        sense = state["sense"] if warm and state["sense"] is not None and state["sense"].size == Ck.shape[0] else None
        if sense is None:
            sense = np.zeros(Ck.shape[0], dtype=np.int32)
        x, _, flag, info = daqp.solve(H, g, Ck, hk, lk, sense)
        if warm:
            lam = np.asarray(info.get("lam", np.zeros(Ck.shape[0])))
            state["sense"] = np.where(np.abs(lam) > 0, 1, 0).astype(np.int32)
        return np.asarray(x), flag == 1 or flag == 2, int(info.get("iter", 0))

    return solve


def _quadprog() -> Callable:
    import quadprog

    def solve(H, g, C, lo, hi):
        fl, fh = np.isfinite(lo), np.isfinite(hi)
        G = np.vstack([C[fl], -C[fh]])  # quadprog: Gᵀ... expects C x >= b
        b = np.concatenate([lo[fl], -hi[fh]])
        try:
            x = quadprog.solve_qp(H, -g, G.T, b, 0)[0]
            return np.asarray(x), True, 0
        except ValueError:
            return np.full(H.shape[0], np.nan), False, 0

    return solve


def _proxqp_dense() -> Callable:
    from proxsuite import proxqp

    state: dict[str, Any] = {"qp": None}

    def solve(H, g, C, lo, hi):
        keep = _finite_rows(lo, hi)
        Ck = C[keep]
        lk, hk = np.clip(lo[keep], -1e20, 1e20), np.clip(hi[keep], -1e20, 1e20)
        qp = state["qp"]
        if qp is None:
            qp = proxqp.dense.QP(H.shape[0], 0, Ck.shape[0])
            qp.settings.eps_abs = 1e-7
            qp.settings.eps_rel = 0.0
            qp.settings.verbose = False
            qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            qp.init(H, g, None, None, Ck, lk, hk)
            state["qp"] = qp
        else:
            qp.update(H, g, None, None, Ck, lk, hk)
        qp.solve()
        ok = qp.results.info.status == proxqp.QPSolverOutput.PROXQP_SOLVED
        return np.array(qp.results.x), bool(ok), int(qp.results.info.iter)

    return solve


CONDENSED: dict[str, Callable[[], Callable]] = {
    "daqp condensed (cold)": lambda: _daqp(False),
    "daqp condensed (warm active set)": lambda: _daqp(True),
    "quadprog condensed": _quadprog,
    "proxqp dense condensed (warm)": _proxqp_dense,
}


def _sparse_times(name: str, rec: RecordingBackend, qps: list[CapturedQP], settings: dict, cond: Condenser) -> dict:
    """update + solve of a sparse back-end on the captured sequence (warm-started)."""
    import solvers

    be = solvers.get(name, **settings)
    first = qps[0]
    P = rec.P_pattern.copy()
    P.data = first.P_data.copy()
    A = rec.A_pattern.copy()
    A.data = first.A_data.copy()
    be.setup(P, first.q, A, first.l, first.u)
    times, dev, gaps, viols, fails = [], [], [], [], 0
    z_prev = None
    for qp in qps:
        t0 = time.perf_counter_ns()
        be.update(q=qp.q, l=qp.l, u=qp.u, P_data=qp.P_data, A_data=qp.A_data)
        if z_prev is not None:
            be.warm_start(z=z_prev)
        res = be.solve()
        times.append((time.perf_counter_ns() - t0) * 1e-9)
        if res.status.usable:
            z_prev = res.z
            if qp.status in _SOLVED:
                dev.append(float(np.max(np.abs(res.z - qp.z_ref))))
            gap, viol = cond.quality(qp, res.z)
            gaps.append(gap)
            viols.append(viol)
        else:
            fails += 1
    return {"times": np.array(times), "deviation": dev, "gap": gaps, "violation": viols, "failures": fails}


def _condensed_times(make: Callable, cond: Condenser, qps: list[CapturedQP]) -> dict:
    solve = make()
    times, t_cond, dev, gaps, viols, fails, iters = [], [], [], [], [], 0, []
    for qp in qps:
        t0 = time.perf_counter_ns()
        H, g, C, lo, hi, M, mvec = cond.condense(qp)
        t1 = time.perf_counter_ns()
        x, ok, it = solve(H, g, C, lo, hi)
        z = M @ x + mvec
        t2 = time.perf_counter_ns()
        times.append((t2 - t0) * 1e-9)
        t_cond.append((t1 - t0) * 1e-9)
        iters.append(it)
        if ok and np.all(np.isfinite(z)):
            if qp.status in _SOLVED:
                dev.append(float(np.max(np.abs(z - qp.z_ref))))
            gap, viol = cond.quality(qp, z)
            gaps.append(gap)
            viols.append(viol)
        else:
            fails += 1
    return {
        "times": np.array(times),
        "condense_times": np.array(t_cond),
        "deviation": dev,
        "gap": gaps,
        "violation": viols,
        "failures": fails,
        "iterations": iters,
    }


def _summary(d: dict) -> dict:
    out = {
        "time_ms": common.percentiles_ms(d["times"]),
        "failures": d["failures"],
        "max_deviation": max(d["deviation"]) if d["deviation"] else None,
        "median_deviation": float(np.median(d["deviation"])) if d["deviation"] else None,
        "max_objective_gap": float(np.nanmax(d["gap"])) if np.any(np.isfinite(d["gap"])) else None,
        "max_violation": max(d["violation"]) if d["violation"] else None,
    }
    if "condense_times" in d:
        out["condense_ms"] = common.percentiles_ms(d["condense_times"])
        out["iterations_median"] = float(np.median(d["iterations"])) if d["iterations"] else None
    return out


def run(args: argparse.Namespace) -> int:
    """Entry point of ``sqp-tube bench condensed``."""
    import solvers
    from sqp_tube.benchmarks.horizon import parse_horizons

    horizons = parse_horizons(args.horizons)
    sparse = [
        b
        for b in ("osqp", "clarabel", "qpsolvers:daqp", "qpsolvers:quadprog", "qpsolvers:proxqp")
        if b in solvers.available()
    ]
    env = common.environment()
    results = []
    for n in horizons:
        if not args.quiet:
            print(f"condensed: capturing N = {n}", flush=True)
        ctrl, recs = capture(n, args.steps, args.scenario)
        for pname, problem, rec in (("P1", ctrl.p1, recs[0]), ("P2", ctrl.p2, recs[1])):
            qps = rec.captured[rec.start :]  # every QP is timed; quality only against a solved reference
            if not qps:
                continue
            cond = Condenser(problem, rec.P_pattern, rec.A_pattern)
            row: dict[str, Any] = {
                "horizon": n,
                "problem": pname,
                "qps": len(qps),
                "reference_solved": sum(q.status in _SOLVED for q in qps),
                "sparse_size": {"n": cond.n, "m": cond.m},
                "condensed_size": {"n": int(cond.free.size), "m": int(cond.ineq.size)},
                "triangular": cond.check_triangular(qps[0]),
                "variants": {},
            }
            for b in sparse:
                row["variants"][f"{b} (sparse)"] = _summary(_sparse_times(b, rec, qps, ctrl.config.qp_settings(), cond))
            for label, make in CONDENSED.items():
                row["variants"][label] = _summary(_condensed_times(make, cond, qps))
            results.append(row)
    payload = {
        "benchmark": "condensed",
        "steps_captured": args.steps,
        "horizons": horizons,
        "results": results,
        "environment": env,
        "load_after": common.machine_load(),
    }
    out = FilePath(args.out)
    files = [common.write_json(out / "condensed.json", payload)]
    md = _markdown(payload)
    (out / "condensed.md").write_text(md, encoding="utf-8")
    files.append(out / "condensed.md")
    print(md.split("## Provenance")[0])
    print("wrote: " + ", ".join(str(f) for f in files))
    return 0


def _markdown(p: dict) -> str:
    lines = [
        "# Condensed (dense) QPs against the sparse form",
        "",
        f"QPs captured from {p['steps_captured']} closed-loop steps per horizon (paper-w1, Clarabel), each "
        "re-solved by every variant. Times per QP: sparse = back-end update + solve (warm start "
        "where the back-end takes one); condensed = condensing + solve + expansion (dense solver called directly). "
        "'objective gap' = largest |f(z) − f(z_Clarabel)| / max(1, |f(z_Clarabel)|), 'row violation' = largest "
        "violation of l ≤ Az ≤ u, over the QPs; the cold first step (several SQP iterations) is left out.",
        "",
    ]
    for row in p["results"]:
        sz, cz = row["sparse_size"], row["condensed_size"]
        lines += [
            f"## N = {row['horizon']}, {row['problem']} — sparse {sz['n']} variables × {sz['m']} rows, condensed "
            f"{cz['n']} × {cz['m']} ({row['qps']} QPs, {row['reference_solved']} solved by Clarabel)",
            "",
        ]
        best = min(row["variants"].items(), key=lambda kv: kv[1]["time_ms"]["median"] or np.inf)[0]
        rows = []
        for name, v in sorted(row["variants"].items(), key=lambda kv: kv[1]["time_ms"]["median"] or np.inf):
            cond = v.get("condense_ms")
            rows.append(
                [
                    ("**" + name + "**") if name == best else name,
                    fmt(v["time_ms"]["median"]),
                    fmt(v["time_ms"]["p99"]),
                    fmt(cond["median"]) if cond else "—",
                    v["failures"],
                    fmt(v["max_objective_gap"], ".1e"),
                    fmt(v["max_violation"], ".1e"),
                ]
            )
        lines += [
            md_table(
                [
                    "variant",
                    "median ms",
                    "p99 ms",
                    "of which condensing (median)",
                    "failures",
                    "objective gap",
                    "row violation",
                ],
                rows,
            ),
            "",
        ]
    lines += ["## Provenance", "", common.environment_markdown(p["environment"], p["load_after"]), ""]
    return "\n".join(lines)
