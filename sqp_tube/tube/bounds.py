"""Certified bounds of the error dynamics' Jacobians over a region (Assumption 1).

The Jacobian of the error dynamics (design §4) is affine in three coordinates,
``p = (x_e, y_e, r̄)`` with ``r̄ = r_e + r_m``::

    A(Z, t) = A0 + x_e E_x + y_e E_y + r̄ E_r.

For a convex function ``φ`` of a matrix that is 1-Lipschitz in the spectral norm
(the induced norm ``‖·‖₂``, the logarithmic norm ``λ_max(sym(·))``), the map
``p ↦ φ(L A(p) L⁻¹)`` is convex, so its maximum over the region — the projection
of the ball ``‖Z‖_Q̄ ≤ ρ`` onto ``(x_e, y_e, r_e)`` (an ellipsoid), shifted along
``r̄`` by ``r_m ∈ [r_lo, r_hi]`` — is attained on the ellipsoid's surface at one of
the two ends of the ``r_m`` range. :func:`sup_over_region` evaluates it on a grid
of that surface (cell centres of the cube's faces, projected onto the sphere:
every point of the sphere lies within ``√2/n`` of a grid point) and adds the
Lipschitz constant of ``φ`` along the grid times that covering radius. The result
is an upper bound, not a sample maximum.

The thrust-hold prediction (design §7) adds ``−B M⁻¹ ∂F0/∂Z`` to the Jacobian, which
is not affine; :func:`thrust_offset_jacobian_bound` bounds ``|∂F0/∂Z|`` entry by
entry over the box that contains the ball (interval arithmetic on the hand-derived
expressions of :func:`sqp_tube.model.thrust_offset_jacobian`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from sqp_tube.params import AUVParams
from sqp_tube.tube.region import Region

__all__ = [
    "AFFINE_COORDINATES",
    "affine_parts",
    "norm_factor",
    "spectral_norm",
    "log_norm",
    "sup_over_region",
    "thrust_offset_jacobian_bound",
    "sphere_grid",
]

#: Indices of ``(x_e, y_e, r_e)`` in Z: the coordinates the Jacobian depends on.
AFFINE_COORDINATES = (0, 1, 5)


def affine_parts() -> tuple[np.ndarray, np.ndarray]:
    """``A0`` (6×6) and ``[E_x, E_y, E_r]`` (3×6×6) of ``A = A0 + x_e E_x + y_e E_y + r̄ E_r``.

    Read off :func:`sqp_tube.model.error_jacobians`: ``A[0,1] = r̄``, ``A[0,3] = −1``,
    ``A[0,5] = y_e``, ``A[1,0] = −r̄``, ``A[1,4] = −1``, ``A[1,5] = −x_e``, ``A[2,5] = −1``.
    """
    a0 = np.zeros((6, 6))
    a0[0, 3] = a0[1, 4] = a0[2, 5] = -1.0
    e = np.zeros((3, 6, 6))
    e[0, 1, 5] = -1.0  # x_e
    e[1, 0, 5] = 1.0  # y_e
    e[2, 0, 1], e[2, 1, 0] = 1.0, -1.0  # r̄
    return a0, e


def norm_factor(Qbar: np.ndarray) -> np.ndarray:
    """``L`` with ``Q̄ = Lᵀ L`` (upper triangular), so that ``‖Z‖_Q̄ = ‖L Z‖₂``."""
    return np.linalg.cholesky(np.asarray(Qbar, float)).T


def spectral_norm(mats: np.ndarray) -> np.ndarray:
    """``‖·‖₂`` of a stack of matrices (..., n, n)."""
    return np.linalg.svd(mats, compute_uv=False)[..., 0]


def log_norm(mats: np.ndarray) -> np.ndarray:
    """Logarithmic norm ``λ_max((A + Aᵀ)/2)`` of a stack of matrices (..., n, n)."""
    return np.linalg.eigvalsh(0.5 * (mats + np.swapaxes(mats, -1, -2)))[..., -1]


def sphere_grid(n: int) -> tuple[np.ndarray, float]:
    """Unit vectors in R³ and their covering radius ``√2/n``.

    The cell centres of an ``n × n`` grid on each face of the cube ``[−1, 1]³``,
    projected radially onto the sphere. Every point of the sphere lies within
    ``√2/n`` of one of them: its radial image on the cube is within half a cell
    diagonal of a cell centre, and projecting onto the unit ball is non-expansive.
    """
    if n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    c = -1.0 + (2.0 * np.arange(n) + 1.0) / n
    a, b = (g.ravel() for g in np.meshgrid(c, c))
    one = np.ones_like(a)
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            pts = np.empty((a.size, 3))
            others = [i for i in range(3) if i != axis]
            pts[:, axis] = sign * one
            pts[:, others[0]], pts[:, others[1]] = a, b
            faces.append(pts)
    pts = np.vstack(faces)
    return pts / np.linalg.norm(pts, axis=1, keepdims=True), math.sqrt(2.0) / n


def sup_over_region(
    phi: Callable[[np.ndarray], np.ndarray],
    base: np.ndarray,
    parts: np.ndarray,
    metric: np.ndarray,
    Qbar: np.ndarray,
    region: Region,
    grid: int = 40,
) -> float:
    """Upper bound of ``φ(T (A0 + x_e E_x + y_e E_y + r̄ E_r) T⁻¹)`` over the region.

    Parameters
    ----------
    phi : callable
        Convex, 1-Lipschitz (in ``‖·‖₂``) function of a stack of matrices, e.g.
        :func:`spectral_norm` or :func:`log_norm`.
    base, parts : ndarray
        ``A0`` (n×n) and ``[E_x, E_y, E_r]`` (3×n×n), e.g. from :func:`affine_parts`
        (a constant term such as ``B K`` may be added to ``A0``).
    metric : ndarray
        ``T`` (n×n, invertible): the bound is in the norm ``‖T ·‖₂``.
    Qbar : ndarray
        Shape of the ball ``‖Z‖_Q̄ ≤ region.radius``.
    region : Region
    grid : int
        Cells per cube-face edge of :func:`sphere_grid`.

    Returns
    -------
    float
        ``max over the grid + ρ ‖a‖₂ ‖G‖₂ √2/grid`` with ``a_i = ‖T E_i T⁻¹‖₂`` and
        ``G G ᵀ`` the ellipsoid's shape (``(Q̄⁻¹)`` restricted to ``x_e, y_e, r_e``).
    """
    t_inv = np.linalg.inv(metric)
    c0 = metric @ base @ t_inv
    cs = np.einsum("ij,kjl,lm->kim", metric, parts, t_inv)
    idx = list(AFFINE_COORDINATES)
    w = np.linalg.inv(np.asarray(Qbar, float))[np.ix_(idx, idx)]
    g = np.linalg.cholesky(w)
    units, cover = sphere_grid(grid)
    p = region.radius * units @ g.T  # points of the ellipsoid's surface, (x_e, y_e, r_e)
    best = -math.inf
    for r_m in region.r_m:
        mats = c0 + r_m * cs[2] + np.einsum("nk,kij->nij", p, cs)
        best = max(best, float(np.max(phi(mats))))
    a = spectral_norm(cs)
    lip = region.radius * float(np.linalg.norm(a)) * float(np.linalg.norm(g, 2))
    return best + lip * cover


def thrust_offset_jacobian_bound(params: AUVParams, Qbar: np.ndarray, region: Region) -> np.ndarray:
    """Entrywise bound of ``|∂F0/∂Z|`` (3×6) over the region.

    Over the box ``|z_i| ≤ ρ sqrt((Q̄⁻¹)_ii)`` (which contains the ball), with
    ``|cos|, |sin| ≤ 1``, ``|ū| ≤ |u_e| + U``, ``|v̄| ≤ |v_e| + U``, ``|r̄| ≤ |r_e| + max|r_m|``,
    ``|∂ū/∂ψ_e|, |∂v̄/∂ψ_e| ≤ U`` where ``U = max sqrt(u_m² + v_m²)`` and
    ``D = max sqrt(u̇_m² + v̇_m²)``, applied term by term to the expressions of
    :func:`sqp_tube.model.thrust_offset_jacobian`.
    """
    p = params
    half = region.radius * np.sqrt(np.diag(np.linalg.inv(np.asarray(Qbar, float))))
    ue, ve, re = half[3], half[4], half[5]
    U, D = region.speed, region.accel
    ub, vb, rb = ue + U, ve + U, re + region.r_m_max
    du_lin = p.x_u + 2.0 * p.d_u * ub
    dv_lin = p.y_v + 2.0 * p.d_v * vb
    dr_lin = p.n_r + 2.0 * p.d_r * rb
    mxy = abs(p.m_x - p.m_y)
    J = np.zeros((3, 6))
    J[0, 2] = p.m_y * rb * U + du_lin * U + p.m_x * (D + U * re)
    J[0, 3] = du_lin
    J[0, 4] = p.m_y * rb
    J[0, 5] = p.m_y * vb + p.m_x * U
    J[1, 2] = p.m_x * rb * U + dv_lin * U + p.m_y * (D + U * re)
    J[1, 3] = p.m_x * rb
    J[1, 4] = dv_lin
    J[1, 5] = p.m_x * ub + p.m_y * U
    J[2, 2] = mxy * (U * vb + ub * U)
    J[2, 3] = mxy * vb
    J[2, 4] = mxy * ub
    J[2, 5] = dr_lin
    return J
