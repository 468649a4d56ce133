"""Shared back-end table, tolerances and references for the solver tests (no tests here).

Imported by the ``test_solvers_*`` files as ``helpers.qp`` (see ``tests/conftest.py``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pytest

import solvers
from solvers.base import QPBackend, QPResult
from solvers.problems import QPProblem, catalogue

#: Every back-end the tests know; those not installed are skipped.
ALL_BACKENDS = (
    "osqp",
    "clarabel",
    "qpsolvers:proxqp",
    "qpsolvers:piqp",
    "qpsolvers:daqp",
    "qpsolvers:quadprog",
    "qpsolvers:osqp",
    "qpsolvers:clarabel",
    "qpsolvers:highs",
)

#: Stateful back-ends (own workspace, in-place updates).
NATIVE = ("osqp", "clarabel")


@dataclass(frozen=True)
class Tol:
    """Per-back-end acceptance at its tight settings (relative to the problem scale)."""

    z: float
    obj: float
    kkt: float


#: Tight settings per back-end for the accuracy tests.
TIGHT: dict[str, dict] = {
    "osqp": dict(eps_abs=1e-8, eps_rel=1e-8, max_iter=100_000),
    "clarabel": dict(eps_abs=1e-9, eps_rel=1e-9),
    "qpsolvers:proxqp": dict(eps_abs=1e-9, eps_rel=0.0, max_iter=10_000),
    "qpsolvers:piqp": dict(eps_abs=1e-9, eps_rel=1e-9),
    "qpsolvers:daqp": dict(),
    "qpsolvers:quadprog": dict(),
    # the split G/A form converges slowly in OSQP: looser tolerance, larger cap
    "qpsolvers:osqp": dict(eps_abs=1e-7, eps_rel=1e-7, max_iter=400_000),
    "qpsolvers:clarabel": dict(eps_abs=1e-9, eps_rel=1e-9),
    "qpsolvers:highs": dict(eps_abs=1e-9, eps_rel=1e-9),
}

TOLS: dict[str, Tol] = {
    "osqp": Tol(z=1e-4, obj=1e-6, kkt=1e-5),
    "clarabel": Tol(z=1e-4, obj=1e-7, kkt=1e-6),
    "qpsolvers:proxqp": Tol(z=1e-4, obj=1e-6, kkt=1e-5),
    "qpsolvers:piqp": Tol(z=1e-4, obj=1e-7, kkt=1e-6),
    "qpsolvers:daqp": Tol(z=5e-5, obj=1e-7, kkt=1e-6),
    "qpsolvers:quadprog": Tol(z=5e-5, obj=1e-7, kkt=1e-6),
    "qpsolvers:osqp": Tol(z=1e-3, obj=1e-5, kkt=1e-4),
    "qpsolvers:clarabel": Tol(z=1e-4, obj=1e-7, kkt=1e-6),
    "qpsolvers:highs": Tol(z=1e-4, obj=1e-7, kkt=1e-6),
}

#: Back-ends that need a positive definite P (PSD cases give NUMERICAL_ERROR).
NEEDS_PD = frozenset({"qpsolvers:quadprog"})


def backend_params(names: tuple[str, ...] = ALL_BACKENDS) -> list:
    """``pytest.param`` per back-end, skipped when not installed (self-check failures
    included: the solver tests check each one on the QPs it can take)."""
    have = set(solvers.available(include_failing=True))
    return [
        pytest.param(name, id=name,
                     marks=() if name in have else pytest.mark.skip(reason=f"{name} not installed"))
        for name in names
    ]


def make(name: str, **overrides) -> QPBackend:
    """Back-end ``name`` with its tight settings, updated by ``overrides``."""
    kw = dict(TIGHT.get(name, {}))
    kw.update(overrides)
    return solvers.get(name, **kw)


def solve_case(name: str, case: QPProblem, **overrides) -> QPResult:
    """Set up and solve ``case`` with back-end ``name``."""
    backend = make(name, **overrides)
    backend.setup(*case.data())
    return backend.solve()


@functools.cache
def cases() -> tuple[QPProblem, ...]:
    """The catalogue, built once."""
    return tuple(catalogue())


@functools.cache
def reference(case_name: str) -> QPResult:
    """Reference solution: Clarabel at 1e-10 (checked against scipy separately)."""
    case = next(c for c in cases() if c.name == case_name)
    ref = solvers.get("clarabel", eps_abs=1e-10, eps_rel=1e-10, max_iter=500)
    ref.setup(*case.data())
    res = ref.solve()
    assert res.status.usable, f"reference failed on {case_name}: {res.status}"
    return res


def scale(case: QPProblem) -> float:
    """Problem scale for relative tolerances."""
    return max(1.0, float(np.max(np.abs(case.q))), float(np.max(np.abs(case.P.data),
                                                                 initial=0.0)))


def perturbed_copy(case: QPProblem, seed: int = 1, size: float = 0.05) -> dict[str, np.ndarray]:
    """New numbers for every updatable field of ``case`` keeping its frozen structure.

    ``P_data`` is scaled by a positive factor and its stored zeros get a small
    value where that keeps ``P`` positive definite; ``A_data`` changes
    everywhere (stored zeros included) and the bounds are re-centred so the
    QP stays feasible; infinite bounds and equality rows keep their class.
    """
    rng = np.random.default_rng(seed)
    P_data = case.P.data * (1.0 + size)
    zero = case.P.data == 0
    cols = np.repeat(np.arange(case.n), np.diff(case.P.indptr))
    off = zero & (case.P.indices != cols)
    P_data[off] = 0.02
    A_data = case.A.data + size * rng.standard_normal(case.A.nnz)
    A_new = case.A.copy()
    A_new.data = A_data
    z0 = rng.standard_normal(case.n) * 0.3
    Az0 = A_new @ z0
    l, u = case.l.copy(), case.u.copy()
    fin_l, fin_u = np.abs(l) < 1e20, np.abs(u) < 1e20
    eq = fin_l & fin_u & (l == u)
    width = np.where(fin_l & fin_u, u - l, 1.0)
    l = np.where(fin_l, Az0 - 0.5 * width - 0.1, l)
    u = np.where(fin_u, Az0 + 0.5 * width + 0.1, u)
    l[eq] = u[eq] = Az0[eq]
    out = dict(q=case.q + size * rng.standard_normal(case.n) * np.max(np.abs(case.q)),
               l=l, u=u, P_data=P_data, A_data=A_data)
    if case.cones is not None:
        out["cone_data"] = case.cones.G.data * (1.0 + size)
        out["cone_offset"] = case.cones.g + size
    return out


def apply(case: QPProblem, fields: dict[str, np.ndarray]) -> QPProblem:
    """A new QPProblem with ``fields`` (update keywords) applied."""
    P, A = case.P.copy(), case.A.copy()
    if "P_data" in fields:
        P.data = np.array(fields["P_data"])
    if "A_data" in fields:
        A.data = np.array(fields["A_data"])
    cones = case.cones
    if cones is not None and ("cone_data" in fields or "cone_offset" in fields):
        G = cones.G.copy()
        if "cone_data" in fields:
            G.data = np.array(fields["cone_data"])
        g = fields.get("cone_offset", cones.g)
        cones = solvers.SOCBlocks(G, g, cones.sizes)
    return QPProblem(case.name + "+update", P, fields.get("q", case.q), A,
                     fields.get("l", case.l), fields.get("u", case.u), cones, case.tags)
