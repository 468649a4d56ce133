"""Checks of a QP solution with second-order cones against a problem's own workspace."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def workspace_A_G(ws) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """``(A, G)`` of the workspace ``ws`` with its current values (``A_data``, ``G_data``)."""
    A = sp.csc_matrix((ws.A_data, ws.A_pattern.indices, ws.A_pattern.indptr), shape=ws.A_pattern.shape)
    G = sp.csc_matrix((ws.G_data, ws.G_pattern.indices, ws.G_pattern.indptr), shape=ws.G_pattern.shape)
    return A, G


def assert_cones_kkt(ws, G, z: np.ndarray, y_cone: np.ndarray, comp_tol: float) -> None:
    """Each cone of ``ws`` (``G z + g`` and its multipliers ``y_cone``): the primal and the dual
    part in the cone (to 1e-7) and complementary (``|wᵀy| < comp_tol``)."""
    wc = G @ z + ws.g
    off = 0
    for size in ws.cone_sizes:
        primal, dual = wc[off : off + size], y_cone[off : off + size]
        assert np.linalg.norm(primal[1:]) <= primal[0] + 1e-7
        assert np.linalg.norm(dual[1:]) <= dual[0] + 1e-7
        assert abs(primal @ dual) < comp_tol
        off += size
