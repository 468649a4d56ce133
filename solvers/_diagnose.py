"""Honest status for a failed solve when the solver does not say why.

Used on the failure path only (never in a successful solve).  Two small LPs
with scipy's HiGHS:

1. feasibility of ``A_eq z = b_eq, G z <= h``; infeasible -> PRIMAL_INFEASIBLE;
2. a recession direction ``d`` with ``P d = 0``, ``A_eq d = 0``, ``G d <= 0``,
   ``-1 <= d <= 1`` minimising ``q^T d``; a negative value means the convex QP
   is unbounded along ``d`` -> DUAL_INFEASIBLE.

Anything else (feasible and bounded, or the LPs fail) is NUMERICAL_ERROR.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from solvers.base import QPStatus

__all__ = ["classify_failure"]


def classify_failure(
    P: sp.csc_matrix | np.ndarray,
    q: np.ndarray,
    A_eq: sp.csc_matrix | np.ndarray | None,
    b_eq: np.ndarray | None,
    G: sp.csc_matrix | np.ndarray | None,
    h: np.ndarray | None,
    tol: float = 1e-9,
) -> QPStatus:
    """Classify a QP the solver failed on (see the module docstring).

    Parameters
    ----------
    P : (n, n) full symmetric Hessian, sparse or dense
    q : (n,)
    A_eq, b_eq : equality rows or None
    G, h : inequality rows ``G z <= h`` or None
    tol : float
        Threshold on ``q^T d`` (relative to ``||q||_inf``) for unboundedness.
    """
    n = q.size
    try:
        feas = linprog(
            np.zeros(n), A_ub=G, b_ub=h, A_eq=A_eq, b_eq=b_eq,
            bounds=(None, None), method="highs",
        )
        if feas.status == 2:
            return QPStatus.PRIMAL_INFEASIBLE
        if feas.status != 0:
            return QPStatus.NUMERICAL_ERROR
        P_eq = sp.csr_matrix(P) if sp.issparse(P) else np.asarray(P)
        blocks = [P_eq] if A_eq is None else [P_eq, A_eq]
        rec_eq = sp.vstack([sp.csr_matrix(b) for b in blocks], format="csr")
        rec = linprog(
            q, A_ub=G, b_ub=None if h is None else np.zeros(h.size), A_eq=rec_eq,
            b_eq=np.zeros(rec_eq.shape[0]), bounds=(-1.0, 1.0), method="highs",
        )
    except (ValueError, np.linalg.LinAlgError):
        return QPStatus.NUMERICAL_ERROR
    scale = max(1.0, float(np.max(np.abs(q))) if n else 1.0)
    if rec.status == 0 and rec.fun < -tol * scale:
        return QPStatus.DUAL_INFEASIBLE
    return QPStatus.NUMERICAL_ERROR
