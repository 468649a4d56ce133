"""KKT residuals of a returned solution, to check any back-end's answer."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from solvers._layout import INFINITY
from solvers.base import QPResult, SOCBlocks

__all__ = ["KKTResiduals", "kkt_residuals"]


@dataclass(frozen=True)
class KKTResiduals:
    """Infinity-norm KKT residuals (all 0 at an exact primal-dual optimum).

    Attributes
    ----------
    stationarity : float
        ``||P z + q + A^T y - G^T y_cone||``.
    primal : float
        Violation of ``l <= A z <= u`` and of the cones ``w0 >= ||w1..||``.
    dual : float
        Wrong-sign duals: ``y_i > 0`` with ``u_i`` infinite, ``y_i < 0`` with
        ``l_i`` infinite, and ``y_cone`` outside the (self-dual) cone.
    complementarity : float
        ``max_i y_i^+ |u_i - a_i z| + y_i^- |a_i z - l_i|`` and ``|w_b^T y_b|``
        per cone block.
    """

    stationarity: float
    primal: float
    dual: float
    complementarity: float

    def max(self) -> float:
        """Largest of the four residuals."""
        return max(self.stationarity, self.primal, self.dual, self.complementarity)


def _blocks(sizes: tuple[int, ...]) -> list[slice]:
    out, r0 = [], 0
    for s in sizes:
        out.append(slice(r0, r0 + s))
        r0 += s
    return out


def kkt_residuals(
    P: sp.csc_matrix | sp.csc_array,
    q: np.ndarray,
    A: sp.csc_matrix | sp.csc_array,
    l: np.ndarray,
    u: np.ndarray,
    result: QPResult,
    cones: SOCBlocks | None = None,
) -> KKTResiduals:
    """KKT residuals of ``result`` for the QP ``(P upper, q, A, l, u, cones)``.

    Parameters
    ----------
    P : CSC, upper triangle
    q, A, l, u : the QP data (bounds ``>= 1e20`` in magnitude are infinite)
    result : QPResult
        ``z``, ``y`` and (with cones) ``y_cone`` in the documented conventions.
    cones : SOCBlocks, optional
    """
    z, y = result.z, result.y
    diag = P.diagonal()
    Pz = P @ z + P.T @ z - diag * z
    Az = A @ z
    grad = Pz + q + A.T @ y
    lo_inf = l <= -INFINITY
    up_inf = u >= INFINITY
    viol = np.zeros_like(Az)
    viol = np.maximum(viol, np.where(up_inf, 0.0, Az - u))
    viol = np.maximum(viol, np.where(lo_inf, 0.0, l - Az))
    primal = float(np.max(viol, initial=0.0))
    y_pos, y_neg = np.maximum(y, 0.0), np.maximum(-y, 0.0)
    dual = float(np.max(np.concatenate([y_pos[up_inf], y_neg[lo_inf]]), initial=0.0))
    gap_u = np.where(up_inf, 0.0, np.abs(u - Az))
    gap_l = np.where(lo_inf, 0.0, np.abs(Az - l))
    comp = float(np.max(y_pos * gap_u + y_neg * gap_l, initial=0.0))
    if cones is not None:
        yc = result.y_cone
        if yc is None:
            raise ValueError("result has no y_cone but the problem has cones")
        grad = grad - cones.G.T @ yc
        w = cones.G @ z + cones.g
        for blk in _blocks(cones.sizes):
            wb, yb = w[blk], yc[blk]
            primal = max(primal, float(np.linalg.norm(wb[1:]) - wb[0]))
            dual = max(dual, float(np.linalg.norm(yb[1:]) - yb[0]))
            comp = max(comp, abs(float(wb @ yb)))
    return KKTResiduals(
        stationarity=float(np.max(np.abs(grad), initial=0.0)),
        primal=max(primal, 0.0),
        dual=max(dual, 0.0),
        complementarity=comp,
    )
