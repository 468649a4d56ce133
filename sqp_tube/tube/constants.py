"""Lipschitz constants of Assumption 1 (paper eqs. 25–28) in the Q̄-norm, and their checks.

``L_x`` bounds ``‖∂f/∂Z‖_Q̄ = ‖L (∂f/∂Z) L⁻¹‖₂`` (``Q̄ = LᵀL``) over a :class:`Region`,
for the prediction model the tube's Problem 2 uses:

* ``prediction_hold="error_input"`` (the paper's): ``f(Z, V)`` of design §4 with V
  held, ``∂f/∂Z = A(Z, t)``;
* ``prediction_hold="thrust"``: ``f(Z, M⁻¹(τ − F0(Z, t)))`` with τ held, whose
  Jacobian is ``A(Z, t) − B M⁻¹ ∂F0/∂Z`` (design §7).

The disturbance enters both as ``B M⁻¹ ω`` (the thrust map does not involve ω).
``L_ω`` is the constant for which ``L_ω ‖ω̄‖₂`` bounds ``‖B M⁻¹ ω‖_Q̄`` over the box
``|ω_i| ≤ ω̄_i`` (its maximum, at a vertex of the box, divided by ``‖ω̄‖₂``), which
is how ``μ_k = L_ω ‖ω̄‖₂ kδ e^{L_x kδ}`` uses it.

Under the error-input hold the vehicle does not hold V but the thrust (design §7);
that mismatch is not part of Assumption 1 and these constants do not cover it.
"""

from __future__ import annotations

import itertools

import numpy as np

from sqp_tube.model import ERROR_INPUT_MATRIX, error_jacobians, thrust_offset_jacobian
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.tube.bounds import (
    affine_parts,
    norm_factor,
    spectral_norm,
    sup_over_region,
    thrust_offset_jacobian_bound,
)
from sqp_tube.tube.region import Region

__all__ = [
    "disturbance_map",
    "lipschitz_state",
    "lipschitz_disturbance",
    "disturbance_effect",
    "sample_region",
    "sampled_state_gain",
]


def disturbance_map(params: AUVParams) -> np.ndarray:
    """``B M⁻¹`` (6×3): how a force disturbance ω enters the error dynamics."""
    return ERROR_INPUT_MATRIX / params.mass_matrix_diag


def lipschitz_state(
    params: AUVParams, Qbar: np.ndarray, region: Region, prediction_hold: str = "error_input", grid: int = 40
) -> float:
    """Certified ``L_x``: an upper bound of ``‖∂f/∂Z‖_Q̄`` over ``region``.

    Error-input hold: :func:`~sqp_tube.tube.bounds.sup_over_region` of the affine
    Jacobian. Thrust hold: the smaller of two valid bounds, (i) that bound plus
    ``‖ |L| B M⁻¹ Ĵ |L⁻¹| ‖₂`` and (ii) ``‖ |L| (Â + B M⁻¹ Ĵ) |L⁻¹| ‖₂``, where ``Ĵ``
    and ``Â`` bound ``|∂F0/∂Z|`` and ``|A|`` entry by entry (the spectral norm is
    monotone on non-negative matrices and ``|L X L⁻¹| ≤ |L| |X| |L⁻¹|``).
    """
    if prediction_hold not in ("error_input", "thrust"):
        raise ValueError(f"prediction_hold must be 'error_input' or 'thrust', got {prediction_hold!r}")
    L = norm_factor(Qbar)
    a0, parts = affine_parts()
    bound_a = sup_over_region(spectral_norm, a0, parts, L, Qbar, region, grid)
    if prediction_hold == "error_input":
        return bound_a
    abs_l, abs_li = np.abs(L), np.abs(np.linalg.inv(L))
    hold = np.abs(disturbance_map(params)) @ thrust_offset_jacobian_bound(params, Qbar, region)
    half = region.radius * np.sqrt(np.diag(np.linalg.inv(np.asarray(Qbar, float))))
    a_abs = np.abs(a0)
    a_abs[0, 1] = a_abs[1, 0] = half[5] + region.r_m_max
    a_abs[0, 5], a_abs[1, 5] = half[1], half[0]
    split = bound_a + float(np.linalg.norm(abs_l @ hold @ abs_li, 2))
    joint = float(np.linalg.norm(abs_l @ (a_abs + hold) @ abs_li, 2))
    return min(split, joint)


def disturbance_effect(params: AUVParams, metric: np.ndarray, omega_bar: np.ndarray) -> float:
    """``max ‖T B M⁻¹ ω‖₂`` over the box ``|ω_i| ≤ ω̄_i`` (a convex function: at a vertex)."""
    omega_bar = np.asarray(omega_bar, float)
    d = metric @ disturbance_map(params)
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
    return float(np.max(np.linalg.norm((signs * omega_bar) @ d.T, axis=1)))


def lipschitz_disturbance(params: AUVParams, Qbar: np.ndarray, omega_bar: np.ndarray) -> float:
    """``L_ω`` with ``L_ω ‖ω̄‖₂ = max ‖B M⁻¹ ω‖_Q̄`` over ``|ω| ≤ ω̄``; for ``ω̄ = 0`` the
    operator norm ``‖L B M⁻¹‖₂`` (the bound for any ω)."""
    L = norm_factor(Qbar)
    norm = float(np.linalg.norm(omega_bar))
    if norm == 0.0:
        return float(np.linalg.norm(L @ disturbance_map(params), 2))
    return disturbance_effect(params, L, omega_bar) / norm


# --------------------------------------------------------------------------- sampling
def sample_region(
    path: Path, Qbar: np.ndarray, region: Region, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, object]:
    """``n`` random error states of the ball and random times of the run.

    Half of the states are uniform in the ball ``‖Z‖_Q̄ ≤ ρ``, half on its surface
    (where the maxima of convex functions lie). Returns ``(Z (n, 6), reference at
    the n times)``.
    """
    L = norm_factor(Qbar)
    d = rng.standard_normal((n, 6))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    scale = np.ones(n)
    half = n // 2
    scale[:half] = rng.random(half) ** (1.0 / 6.0)
    y = region.radius * scale[:, None] * d
    Z = np.linalg.solve(L, y.T).T
    t = rng.uniform(*region.t_range, size=n)
    return Z, path.reference(t)


def sampled_state_gain(
    params: AUVParams, Z: np.ndarray, ref, Qbar: np.ndarray, prediction_hold: str = "error_input"
) -> np.ndarray:
    """``‖∂f/∂Z‖_Q̄`` at each sample, from the model's hand-derived Jacobians."""
    L = norm_factor(Qbar)
    A, _ = error_jacobians(Z, r_m=ref.r_m)
    if prediction_hold == "thrust":
        A = A - disturbance_map(params) @ thrust_offset_jacobian(Z, ref, params)
    return spectral_norm(L @ A @ np.linalg.inv(L))
