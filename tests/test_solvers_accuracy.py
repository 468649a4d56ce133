"""Acceptance 1: every back-end solves the catalogue to the reference (z, objective, KKT)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from helpers.qp import (
    NEEDS_PD,
    TOLS,
    backend_params,
    cases,
    make,
    reference,
    scale,
    solve_case,
)
from scipy.optimize import LinearConstraint, linprog, minimize

from solvers.base import QPStatus
from solvers.kkt import kkt_residuals
from solvers.problems import QPProblem

CASES = cases()
CASE_IDS = [c.name for c in CASES]


def test_catalogue_has_enough_cases_per_backend():
    linear = [c for c in CASES if c.cones is None]
    assert len(linear) >= 20
    assert len(CASES) - len(linear) >= 4
    tags = set().union(*(c.tags for c in CASES))
    assert {"random", "mpc", "degenerate", "psd", "lp", "soc"} <= tags


@pytest.mark.parametrize("name", backend_params())
@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_backend_matches_reference(name: str, case: QPProblem):
    backend = make(name)
    if case.cones is not None and not backend.supports_cones:
        pytest.skip(f"{name} has no cones")
    backend.setup(*case.data())
    res = backend.solve()
    if name in NEEDS_PD and "psd" in case.tags:
        # documented limitation: quadprog needs P positive definite
        assert res.status is QPStatus.NUMERICAL_ERROR
        return
    assert res.status.usable, res.status
    ref = reference(case.name)
    tol, s = TOLS[name], scale(case)
    assert res.z.shape == (case.n,) and res.y.shape == (case.m,)
    assert np.all(np.isfinite(res.z))
    z_scale = max(1.0, float(np.max(np.abs(ref.z))))
    assert np.max(np.abs(res.z - ref.z)) <= tol.z * z_scale
    assert abs(res.objective - ref.objective) <= tol.obj * s * max(1.0, abs(ref.objective)) + \
        tol.z * s * z_scale
    kkt = kkt_residuals(case.P, case.q, case.A, case.l, case.u, res, case.cones)
    assert kkt.stationarity <= tol.kkt * s
    assert kkt.primal <= tol.kkt * s
    assert kkt.dual <= tol.kkt * s
    assert kkt.complementarity <= tol.kkt * s
    if case.cones is not None:
        assert res.y_cone is not None and res.y_cone.shape == (case.cones.k,)
    else:
        assert res.y_cone is None
    assert res.solve_time_s >= 0.0 and res.wall_time_s > 0.0


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_reference_kkt(case: QPProblem):
    """The reference itself is a primal-dual optimum to ~1e-8 (KKT from its duals)."""
    ref = reference(case.name)
    kkt = kkt_residuals(case.P, case.q, case.A, case.l, case.u, ref, case.cones)
    assert kkt.max() <= 1e-7 * scale(case)


def _bounds_rows(case: QPProblem):
    fin_l, fin_u = np.abs(case.l) < 1e20, np.abs(case.u) < 1e20
    return case.A.toarray(), fin_l, fin_u


def _hessian(case: QPProblem) -> np.ndarray:
    Pu = case.P.toarray()
    return Pu + Pu.T - np.diag(np.diag(Pu))


def _linprog(case: QPProblem) -> np.ndarray:
    A, fin_l, fin_u = _bounds_rows(case)
    res = linprog(case.q, A_ub=np.vstack([A[fin_u], -A[fin_l]]),
                  b_ub=np.concatenate([case.u[fin_u], -case.l[fin_l]]),
                  bounds=(None, None), method="highs")
    assert res.status == 0
    return res.x


def _slsqp(case: QPProblem) -> np.ndarray:
    A, fin_l, fin_u = _bounds_rows(case)
    H = _hessian(case)
    cons = [
        {"type": "ineq", "fun": lambda z: case.u[fin_u] - A[fin_u] @ z,
         "jac": lambda z: -A[fin_u]},
        {"type": "ineq", "fun": lambda z: A[fin_l] @ z - case.l[fin_l],
         "jac": lambda z: A[fin_l]},
    ]
    if case.cones is not None:  # w0 >= 0 and w0^2 >= ||w_rest||^2 per block
        G, g, r0 = case.cones.G.toarray(), case.cones.g, 0
        for size in case.cones.sizes:
            Gb, gb = G[r0:r0 + size], g[r0:r0 + size]
            cons.append({"type": "ineq", "fun": lambda z, Gb=Gb, gb=gb: Gb[0] @ z + gb[0],
                         "jac": lambda z, Gb=Gb: Gb[0]})
            cons.append({
                "type": "ineq",
                "fun": lambda z, Gb=Gb, gb=gb: (Gb[0] @ z + gb[0]) ** 2
                - np.sum((Gb[1:] @ z + gb[1:]) ** 2),
                "jac": lambda z, Gb=Gb, gb=gb: 2 * (Gb[0] @ z + gb[0]) * Gb[0]
                - 2 * (Gb[1:] @ z + gb[1:]) @ Gb[1:],
            })
            r0 += size
    res = minimize(lambda z: 0.5 * z @ H @ z + case.q @ z, np.zeros(case.n),
                   jac=lambda z: H @ z + case.q, constraints=cons, method="SLSQP",
                   options={"ftol": 1e-14, "maxiter": 1000})
    return res.x


def _trust_constr(case: QPProblem) -> np.ndarray:
    A, fin_l, fin_u = _bounds_rows(case)
    H = _hessian(case)
    lin = LinearConstraint(A, np.where(fin_l, case.l, -np.inf), np.where(fin_u, case.u, np.inf))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = minimize(lambda z: 0.5 * z @ H @ z + case.q @ z, np.zeros(case.n),
                       jac=lambda z: H @ z + case.q, hess=lambda z: H, constraints=[lin],
                       method="trust-constr",
                       options={"gtol": 1e-12, "xtol": 1e-14, "barrier_tol": 1e-12,
                                "maxiter": 5000})
    return res.x


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_reference_against_scipy(case: QPProblem):
    """Clarabel's reference agrees with an independent scipy solve.

    LPs: HiGHS.  QPs: SLSQP (exact gradients); where SLSQP stalls short of the
    optimum (it does on some MPC cases), trust-constr.  SOC cases: SLSQP only.
    """
    ref = reference(case.name)
    tol = 1e-5 * max(1.0, float(np.max(np.abs(ref.z))))
    if "lp" in case.tags:
        candidates = [_linprog]
    elif case.cones is not None:
        candidates = [_slsqp]
    else:
        candidates = [_slsqp, _trust_constr]
    errors = []
    for solve in candidates:
        err = float(np.max(np.abs(ref.z - solve(case))))
        errors.append(err)
        if err <= tol:
            break
    assert errors[-1] <= tol, errors


@pytest.mark.parametrize("name", backend_params(("osqp", "clarabel")))
def test_default_settings_solve_mpc(name: str):
    """At the MPC defaults (eps 1e-5) the native back-ends still give a usable answer."""
    case = next(c for c in CASES if "mpc" in c.tags)
    res = solve_case(name, case, eps_abs=1e-5, eps_rel=1e-5, max_iter=4000)
    assert res.status.usable
    ref = reference(case.name)
    assert np.max(np.abs(res.z - ref.z)) <= 1e-2
