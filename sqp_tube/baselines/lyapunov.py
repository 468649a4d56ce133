"""The backstepping auxiliary law and its Lyapunov function (design §12, after Fossen).

Inertial pose ``η = [x, y, ψ]``, body velocity ``ν = [u, v, r]``, ``η̇ = R(ψ) ν``;
desired pose ``η_d = [x_m, y_m, ψ_m]`` from the path's reference. With gains
Λ, K_p, K_d (default ``I3``, design §12)::

    η̃ = η − η_d   (heading wrapped)          η̇_r = η̇_d − Λ η̃          s = η̇ − η̇_r
    v_r = Rᵀ η̇_r                             v̇_r = Rᵀ η̈_r − S(r) v_r     η̈_r = η̈_d − Λ(η̇ − η̇_d)
    τ_aux = M v̇_r + C(ν) v_r + D(ν) v_r − Rᵀ K_p η̃ − Rᵀ K_d s
    V = ½ sᵀ M* s + ½ η̃ᵀ K_p η̃ = ½ σᵀ M σ + ½ η̃ᵀ K_p η̃,   σ = Rᵀ s = ν − v_r,  M* = R M Rᵀ

with ``S(r) = [[0, −r, 0], [r, 0, 0], [0, 0, 0]]`` (``Ṙ = R S(r)``), the skew
``C(ν) = [[0, 0, −M_y v], [0, 0, M_x u], [M_y v, −M_x u, 0]]`` and
``D(ν) = diag(X_u + D_u|u|, Y_v + D_v|v|, N_r + D_r|r|)`` of design §1. Along
``M ν̇ = τ + d − C(ν)ν − D(ν)ν`` (``d`` a known force, MPC3's ``d̂``; zero for LMPC)::

    V̇(x, τ) = σᵀ(τ + d − M v̇_r − C v_r − D v_r + Rᵀ K_p η̃) − σᵀ D σ − η̃ᵀ K_p Λ η̃

(``σᵀCσ = 0``; ``sᵀR(·) = σᵀ(·)``). It is affine in τ with gradient
``∂V̇/∂τ = σ = Rᵀ s``, so the contraction constraint on the first move,
``V̇(x, τ_0) ≤ V̇(x, τ_a)``, is the half-space ``σᵀ τ_0 ≤ σᵀ τ_a`` once the
measured state is fixed: no linearisation is needed in the QP. With
``τ = τ_aux − d``, ``V̇ = −sᵀK_d s − σᵀDσ − η̃ᵀK_pΛη̃ < 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sqp_tube.model import wrap_angle
from sqp_tube.params import AUVParams
from sqp_tube.paths import Reference

__all__ = [
    "BacksteppingTerms",
    "desired_motion",
    "backstepping",
    "lyapunov_derivative",
    "project_contraction",
]


def _rotate(c: np.ndarray, s: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``R(ψ) a`` for a (..., 3) with ``c = cos ψ``, ``s = sin ψ``."""
    out = np.empty(np.broadcast_shapes(a.shape, np.shape(c) + (3,)))
    out[..., 0] = c * a[..., 0] - s * a[..., 1]
    out[..., 1] = s * a[..., 0] + c * a[..., 1]
    out[..., 2] = a[..., 2]
    return out


def _rotate_t(c: np.ndarray, s: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``R(ψ)ᵀ a``."""
    return _rotate(c, -s, a)


def desired_motion(ref: Reference) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``η_d``, ``η̇_d = R(ψ_m) ν_m`` and ``η̈_d = R(ψ_m)(ν̇_m + S(r_m) ν_m)``, each (..., 3).

    ``ν_m = [u_m, v_m, r_m]`` and its derivative come from the reference (design §2).
    """
    c, s = np.cos(ref.psi_m), np.sin(ref.psi_m)
    shape = np.shape(ref.u_m) + (3,)
    eta = np.empty(shape)
    eta[..., 0], eta[..., 1], eta[..., 2] = ref.x_m, ref.y_m, ref.psi_m
    nu = np.empty(shape)
    nu[..., 0], nu[..., 1], nu[..., 2] = ref.u_m, ref.v_m, ref.r_m
    acc = np.empty(shape)
    acc[..., 0] = ref.du_m - ref.r_m * ref.v_m
    acc[..., 1] = ref.dv_m + ref.r_m * ref.u_m
    acc[..., 2] = ref.dr_m
    return eta, _rotate(c, s, nu), _rotate(c, s, acc)


def _coriolis_times(nu: np.ndarray, a: np.ndarray, p: AUVParams) -> np.ndarray:
    """``C(ν) a`` with the skew ``C`` of design §1."""
    u, v = nu[..., 0], nu[..., 1]
    out = np.empty(np.broadcast_shapes(nu.shape, a.shape))
    out[..., 0] = -p.m_y * v * a[..., 2]
    out[..., 1] = p.m_x * u * a[..., 2]
    out[..., 2] = p.m_y * v * a[..., 0] - p.m_x * u * a[..., 1]
    return out


def _damping(nu: np.ndarray, p: AUVParams) -> np.ndarray:
    """Diagonal of ``D(ν)``, (..., 3)."""
    return p.linear_damping + p.quadratic_damping * np.abs(nu)


@dataclass(slots=True)
class BacksteppingTerms:
    """The backstepping quantities at one state and time (arrays (..., 3) unless noted).

    Attributes
    ----------
    eta_tilde : ``η̃ = η − η_d`` (heading wrapped into (−π, π]).
    s : ``s = η̇ − η̇_r`` (inertial).
    sigma : ``σ = Rᵀ s = ν − v_r``; also ``∂V̇/∂τ``.
    tau_aux : the auxiliary law ``τ_aux`` (unsaturated, without ``d``).
    vdot_offset : ``V̇(x, τ) − σᵀ τ`` for ``d = 0``, shape (...).
    V : the Lyapunov function, shape (...).
    """

    eta_tilde: np.ndarray
    s: np.ndarray
    sigma: np.ndarray
    tau_aux: np.ndarray
    vdot_offset: np.ndarray
    V: np.ndarray


def backstepping(
    x: np.ndarray,
    ref: Reference,
    params: AUVParams,
    Lambda: np.ndarray,
    K_p: np.ndarray,
    K_d: np.ndarray,
) -> BacksteppingTerms:
    """Auxiliary law, Lyapunov function and ``V̇`` data at vehicle state(s) ``x`` (..., 6).

    See the module docstring for the equations; ``ref`` is the reference at the
    same time(s).
    """
    p = params
    x = np.asarray(x, dtype=float)
    c, s_ = np.cos(x[..., 2]), np.sin(x[..., 2])
    nu = x[..., 3:6]
    eta_d, deta_d, ddeta_d = desired_motion(ref)
    eta_t = np.empty(np.broadcast_shapes(x.shape[:-1] + (3,), eta_d.shape))
    eta_t[..., :2] = x[..., :2] - eta_d[..., :2]
    eta_t[..., 2] = wrap_angle(x[..., 2] - eta_d[..., 2])
    deta = _rotate(c, s_, nu)
    deta_r = deta_d - eta_t @ Lambda.T
    dd_eta_r = ddeta_d - (deta - deta_d) @ Lambda.T
    s = deta - deta_r
    v_r = _rotate_t(c, s_, deta_r)
    r = nu[..., 2]
    dv_r = _rotate_t(c, s_, dd_eta_r)
    dv_r[..., 0] += r * v_r[..., 1]  # − S(r) v_r = [r v_r,2, −r v_r,1, 0]
    dv_r[..., 1] -= r * v_r[..., 0]
    mass = p.mass_matrix_diag
    dmp = _damping(nu, p)
    model_part = mass * dv_r + _coriolis_times(nu, v_r, p) + dmp * v_r  # M v̇_r + C v_r + D v_r
    kp_eta = _rotate_t(c, s_, eta_t @ K_p.T)  # Rᵀ K_p η̃
    tau_aux = model_part - kp_eta - _rotate_t(c, s_, s @ K_d.T)
    sigma = _rotate_t(c, s_, s)
    vdot_offset = (
        np.sum(sigma * (kp_eta - model_part), axis=-1)
        - np.sum(dmp * sigma * sigma, axis=-1)
        - np.sum(eta_t * (eta_t @ (K_p @ Lambda).T), axis=-1)
    )
    V = 0.5 * np.sum(mass * sigma * sigma, axis=-1) + 0.5 * np.sum(eta_t * (eta_t @ K_p.T), axis=-1)
    return BacksteppingTerms(eta_t, s, sigma, tau_aux, vdot_offset, V)


def lyapunov_derivative(terms: BacksteppingTerms, tau: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
    """``V̇(x, τ)`` along ``M ν̇ = τ + d − Cν − Dν`` (``d`` defaults to zero)."""
    force = np.asarray(tau, dtype=float) if d is None else np.asarray(tau, dtype=float) + d
    return np.sum(terms.sigma * force, axis=-1) + terms.vdot_offset


def project_contraction(tau: np.ndarray, g: np.ndarray, bound: float, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Euclidean projection of ``tau`` (3,) onto ``{lo ≤ τ ≤ hi, gᵀτ ≤ bound}``.

    The caller guarantees the set is non-empty (``bound ≥ min_box gᵀτ``; the
    saturated auxiliary law is in it). KKT: ``τ(λ) = clip(tau − λ g, lo, hi)``
    with the smallest ``λ ≥ 0`` such that ``gᵀτ(λ) ≤ bound``; ``gᵀτ(λ)`` is
    piecewise linear and non-increasing in λ, so λ is found exactly from its
    breakpoints (at most six).
    """
    t0 = np.clip(tau, lo, hi)
    if float(g @ t0) <= bound:
        return t0
    nz = g != 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        bp = np.concatenate([(tau[nz] - lo[nz]) / g[nz], (tau[nz] - hi[nz]) / g[nz]])
    bp = np.unique(np.concatenate([[0.0], bp[bp > 0.0]]))
    phi = np.array([float(g @ np.clip(tau - lam * g, lo, hi)) for lam in bp])
    j = int(np.argmax(phi <= bound)) if np.any(phi <= bound) else len(bp) - 1
    if j == 0:
        return t0
    l0, l1, f0, f1 = bp[j - 1], bp[j], phi[j - 1], phi[j]
    lam = l1 if f0 == f1 else l0 + (f0 - bound) * (l1 - l0) / (f0 - f1)
    return np.clip(tau - lam * g, lo, hi)
