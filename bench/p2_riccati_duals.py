"""Problem 2 solved by the Riccati and active-set solver: its primal, its multipliers, its closed loop (not a test).

Usage::

    python bench/p2_riccati_duals.py [--scenarios paper-w1,paper-w2] [--holds error_input,thrust]
                                     [--compare-steps 40]

Two measurements behind ``docs/results/hot-path-limits.md`` (tenth session), OSQP with cut +
box norms:

1. **The same QP, four solvers.** Along ``--compare-steps`` steps of paper-w1's closed loop,
   every tenth Problem 2 QP as OSQP solved it (its data with the linearisation's curvature
   term in ``q``) is solved again by OSQP at 1e-10, by Clarabel at 1e-10 and by the Riccati
   solver (:class:`sqp_tube.ocp.active_lq.ActiveSetLQ` on Problem 2's augmented stages).
   Printed: the objectives, ``U_0`` and the largest multiplier difference per block of rows.
2. **The closed loops.** Per scenario and hold: OSQP as shipped; OSQP at 1e-9; the Riccati
   solver in place of OSQP wherever it ends at the QP's optimum, with its own multipliers; and
   the same with the minimum-norm multipliers of the rows at their bounds, signs kept (a small
   QP in the duals per step, solved by Clarabel: an experiment, not a hot path). Printed: the
   closed-loop cost, the RMS of x_e after 2 s, fallbacks, and the largest thrust difference from
   the shipped run (share of the actuator range).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import clarabel  # noqa: E402
import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

import solvers  # noqa: E402
from sqp_tube import TubeMPC, scenarios  # noqa: E402
from sqp_tube.ocp.active_lq import ActiveSetLQ  # noqa: E402
from sqp_tube.plant import Plant  # noqa: E402
from sqp_tube.simulation import simulate  # noqa: E402

#: how close (absolute) a row must be to a bound to count as at it, for the minimum-norm duals
AT_BOUND = 1e-9


def riccati_solver(p2) -> ActiveSetLQ:
    """The Riccati and active-set solver on Problem 2's augmented stages ``[X, S]``, ``[U, γ]``."""
    return ActiveSetLQ(
        p2.ws, np.concatenate([p2.X, p2.S[:, None]], axis=1), np.concatenate([p2.U, p2.gamma[:, None]], axis=1),
        np.concatenate([p2.dyn.rows, p2.sdyn_rows[:, None]], axis=1), p2.init_rows, p2.slacks, p2.slack_rows,
    )  # fmt: skip


def matrices(ws) -> tuple[np.ndarray, np.ndarray]:
    """The workspace's P (full, dense) and A (dense)."""
    P = sp.csc_matrix((ws.P_data, ws.P_pattern.indices, ws.P_pattern.indptr), shape=ws.P_pattern.shape).toarray()
    A = sp.csc_matrix((ws.A_data, ws.A_pattern.indices, ws.A_pattern.indptr), shape=ws.A_pattern.shape).toarray()
    return P + np.triu(P, 1).T, A


def min_norm_duals(p2, w: np.ndarray, q: np.ndarray) -> np.ndarray | None:
    """The multipliers of least norm over the rows at their bounds (dynamics and initial rows
    free) that make ``w`` stationary, with the signs of their sides; None if none found."""
    ws = p2.ws
    P, A = matrices(ws)
    g = -(P @ w + q)
    Aw = A @ w
    free = np.zeros(ws.m, dtype=bool)
    free[np.ravel(p2.dyn.rows)] = free[p2.sdyn_rows] = free[p2.init_rows] = True
    at_u, at_l = np.abs(Aw - ws.u) <= AT_BOUND, np.abs(Aw - ws.l) <= AT_BOUND
    bound = (at_u | at_l) & ~free
    idx = np.flatnonzero(bound | free)
    k = idx.size
    weight = np.where(bound[idx], 2.0, 2e-8)  # (the free rows' multipliers barely weighed)
    up = np.flatnonzero(bound[idx] & at_u[idx] & ~at_l[idx])
    lo = np.flatnonzero(bound[idx] & at_l[idx] & ~at_u[idx])
    eye = sp.eye(k, format="csc")
    A_c = sp.vstack([sp.csc_matrix(A[idx].T), -eye[up], eye[lo]]).tocsc()
    b_c = np.concatenate([g, np.zeros(up.size + lo.size)])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-11
    cones = [clarabel.ZeroConeT(ws.n), clarabel.NonnegativeConeT(up.size + lo.size)]
    sol = clarabel.DefaultSolver(sp.diags(weight).tocsc(), np.zeros(k), A_c, b_c, cones, settings).solve()
    if str(sol.status) != "Solved":
        return None
    y = np.zeros(ws.m)
    y[idx] = np.asarray(sol.x)
    return y if np.abs(A.T @ y - g).max() <= 1e-6 else None


def attach(ctrl: TubeMPC, min_norm: bool) -> dict:
    """Problem 2's QPs to the Riccati solver first (the back-end where it does not end at
    the optimum), its multipliers replaced by :func:`min_norm_duals` if ``min_norm``."""
    p2 = ctrl.p2
    lq = riccati_solver(p2)
    counts = {"qps": 0, "left_to_osqp": 0, "own_duals_kept": 0}
    inner = lq.solve

    def solve(q):
        info = inner(q)
        counts["qps"] += 1
        if info is None:
            counts["left_to_osqp"] += 1
        elif min_norm:
            y = min_norm_duals(p2, info.z, q)
            if y is None:
                counts["own_duals_kept"] += 1
            else:
                info.y[:] = y
        return info

    lq.solve = solve
    p2.lq = lq
    return counts


def compare_qps(steps: int) -> None:
    """Measurement 1 (module docstring)."""
    sc = scenarios.get("paper-w1")
    cfg = sc.controller_config().replace(norm_mode="linearized", qp_time_limit=None)
    ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
    p2, ws = ctrl.p2, ctrl.p2.ws
    lq = riccati_solver(p2)
    caught = []
    inner = ws.solve

    def spy(*a, **k):
        info = inner(*a, **k)
        q = ws.q + (p2._q_curv if p2._q_curv_active else 0.0)
        caught.append((ws.P_data.copy(), ws.A_data.copy(), ws.l.copy(), ws.u.copy(), q, info.z.copy()))
        return info

    ws.solve = spy
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    for k in range(steps):
        tau = ctrl.step(k * sc.dt, x)
        x = plant.step(x, tau, k * sc.dt, sc.dt)
    blocks = {"tube cut": p2.tube.cut_rows, "tube box": p2.tube.box_rows, "terminal": p2.term_rows}
    for P_data, A_data, l, u, q, z_loop in caught[10::10]:
        ws.P_data[:], ws.A_data[:], ws.l[:], ws.u[:] = P_data, A_data, l, u
        P, A = matrices(ws)
        Ps, As = sp.triu(sp.csc_matrix(P)).tocsc(), sp.csc_matrix(A)
        tight = {"eps_abs": 1e-10, "eps_rel": 1e-10}
        o = solvers.get("osqp", **tight, max_iter=200_000, options={"polishing": True})
        o.setup(Ps, q, As, l, u)
        c = solvers.get("clarabel", **tight, max_iter=500)
        c.setup(Ps, q, As, l, u)
        r, rc, info = o.solve(), c.solve(), lq.solve(q)
        results = {"OSQP as run": z_loop, "OSQP 1e-10": r.z, "Clarabel 1e-10": rc.z}
        if info is not None:
            results["Riccati"] = info.z
        for name, z in results.items():
            obj = 0.5 * z @ P @ z + q @ z
            print(f"  {name:15s} objective {obj:.8f}  U_0 {np.round(z[p2.U[0]], 4)}")
        if info is not None:
            for block, rows in blocks.items():
                rows = np.ravel(rows)
                d_osqp, d_clarabel = np.abs(info.y[rows] - r.y[rows]).max(), np.abs(info.y[rows] - rc.y[rows]).max()
                print(f"    multipliers, {block}: Riccati − OSQP 1e-10 {d_osqp:.4f}, − Clarabel {d_clarabel:.4f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="paper-w1,paper-w2")
    ap.add_argument("--holds", default="error_input,thrust")
    ap.add_argument("--compare-steps", type=int, default=40)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")  # (the scenarios' own warnings: first plans outside their sets)
    print("1. the same Problem 2 QPs (paper-w1), four solvers")
    compare_qps(args.compare_steps)
    print("2. closed loops")
    for name in args.scenarios.split(","):
        sc = scenarios.get(name)
        for hold in args.holds.split(","):
            thrust0 = None
            for variant in ("OSQP", "OSQP 1e-9", "Riccati", "Riccati, min-norm duals"):
                cfg = sc.controller_config().replace(norm_mode="linearized", prediction_hold=hold, qp_time_limit=None)
                if variant == "OSQP 1e-9":
                    cfg = cfg.replace(qp_eps_abs=1e-9, qp_eps_rel=1e-9)
                ctrl = TubeMPC(sc.path, config=cfg, backend="osqp")
                counts = attach(ctrl, variant.endswith("duals")) if variant.startswith("Riccati") else {}
                res = simulate(ctrl, sc)
                m = res.metrics()
                thrust = np.asarray(res.thrust)
                thrust0 = thrust if thrust0 is None else thrust0
                span = ctrl.params.tau_max - ctrl.params.tau_min
                print(f"  {name} {hold:11s} {variant:24s} cost {m['closed_loop_cost']:.5f}  RMS x_e after 2 s "
                      f"{m['rms_x_e_after_2s']:.5f}  fallbacks {m['fallbacks']}  thrust from OSQP's "
                      f"{np.max(np.abs(thrust - thrust0) / span):.1e} of the range  {counts}", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
