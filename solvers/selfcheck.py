"""A back-end's self-check on a QP with the structure of this project's MPC QPs.

:func:`self_check` solves :func:`solvers.problems.mpc_qp` with an unweighted
terminal state (``terminal_weight=0``): dynamics equalities, boxes, soft rows with
L1-penalised slacks and a positive *semi*definite Hessian, as in the tube MPC's
Problem 2. A back-end passes if it reports a usable status and a finite, feasible
solution. :func:`solvers.available` lists only back-ends that pass (:func:`solvers.self_check`).

``qpsolvers:quadprog`` fails it: quadprog's Goldfarb–Idnani dual method factors
``P`` and needs it positive definite (qpsolvers raises "matrix P is not positive
definite"); Problem 2's Hessian has zero rows (the terminal state and tube size
carry no quadratic weight), so every Problem 2 QP is a ``numerical_error``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from solvers.base import QPBackend
from solvers.problems import mpc_qp

__all__ = ["FEASIBILITY_TOL", "check_backend"]

#: Primal feasibility the self-check asks for (absolute, on rows of order 1; 10× the
#: solve tolerance 1e-4, which is relative to the data).
FEASIBILITY_TOL = 1e-3


def check_backend(make: Callable[..., QPBackend]) -> str | None:
    """``None`` if the back-end built by ``make(**settings)`` solves the self-check QP,
    else why not (:func:`solvers.self_check` caches this per name)."""
    qp = mpc_qp(seed=0, terminal_weight=0.0)
    try:
        backend = make(eps_abs=1e-4, eps_rel=1e-4, max_iter=20_000, time_limit=None)
        backend.setup(*qp.data())
        res = backend.solve()
    except Exception as exc:  # a back-end that cannot even take the QP fails the check
        return f"{type(exc).__name__}: {exc}"
    if not res.status.usable:
        return f"status {res.status.value} on an MPC-structured QP with a semidefinite Hessian"
    if not np.all(np.isfinite(res.z)):
        return "non-finite solution"
    Az = qp.A @ res.z
    primal = float(np.max(np.maximum(Az - qp.u, qp.l - Az), initial=0.0))
    if primal > FEASIBILITY_TOL:
        return f"infeasible solution (primal residual {primal:.2g})"
    return None
