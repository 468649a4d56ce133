"""RK4 discretisation of the error dynamics with exact sensitivities (SPEC §7).

One RK4 step of length ``h = δ`` per shooting stage, the error input ``V`` held
(the paper's prediction, ``prediction_hold="error_input"``). The discrete map
``Z_{k+1} = Φ_k(Z_k, V_k)`` and its exact derivatives ``Ad_k = ∂Φ_k/∂Z_k``,
``Bd_k = ∂Φ_k/∂V_k`` are propagated through the four RK4 stages from the
hand-derived ``A, B`` of :func:`sqp_tube.model.error_jacobians`. All stages of a
horizon are evaluated at once (arrays of shape (N, ...)), so the SQP makes one
call per step.

The reference enters the error dynamics only through ``r_m``; it is passed on
the half-step grid ``t_0 + j h/2``, ``j = 0 … 2N`` (shape (2N+1,)).
"""

from __future__ import annotations

import numpy as np

__all__ = ["rk4_error_input", "half_step_times"]


def half_step_times(t0: float, h: float, n_stages: int) -> np.ndarray:
    """The RK4 stage times ``t0 + j h/2``, ``j = 0 … 2 n_stages``, shape (2N+1,)."""
    return t0 + 0.5 * h * np.arange(2 * n_stages + 1)


def _kinematics(Z: np.ndarray, V: np.ndarray, r_m: np.ndarray) -> np.ndarray:
    """``f_e(Z, V)`` for Z (N, 6), V (N, 3), r_m (N,)."""
    out = np.empty_like(Z)
    r_bar = Z[:, 5] + r_m
    out[:, 0] = Z[:, 1] * r_bar - Z[:, 3]
    out[:, 1] = -Z[:, 0] * r_bar - Z[:, 4]
    out[:, 2] = -Z[:, 5]
    out[:, 3:] = V
    return out


def _jac_times(Z: np.ndarray, r_m: np.ndarray, D: np.ndarray) -> np.ndarray:
    """``A(Z, r_m) @ D`` for a stack of matrices D (N, 6, p) without forming A.

    Rows 3–5 of A are zero; rows 0–2 have the nonzeros listed in
    :func:`sqp_tube.model.error_jacobians`.
    """
    out = np.zeros_like(D)
    r_bar = (Z[:, 5] + r_m)[:, None]
    out[:, 0] = r_bar * D[:, 1] - D[:, 3] + Z[:, 1, None] * D[:, 5]
    out[:, 1] = -r_bar * D[:, 0] - D[:, 4] - Z[:, 0, None] * D[:, 5]
    out[:, 2] = -D[:, 5]
    return out


def rk4_error_input(
    Z: np.ndarray, V: np.ndarray, r_m_half: np.ndarray, h: float, sensitivities: bool = True
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """One RK4 step per stage with ``V`` held, and its exact sensitivities.

    Parameters
    ----------
    Z : ndarray, shape (N, 6)
        Error state at the start of each stage.
    V : ndarray, shape (N, 3)
        Error input held over each stage.
    r_m_half : ndarray, shape (2N+1,)
        Reference yaw rate on the half-step grid (see :func:`half_step_times`).
    h : float
        Step length δ.
    sensitivities : bool
        Also return ``Ad`` (N, 6, 6) and ``Bd`` (N, 6, 3); else ``None``.

    Returns
    -------
    Z_next, Ad, Bd
    """
    n = Z.shape[0]
    r1 = r_m_half[0 : 2 * n : 2]
    r2 = r_m_half[1 : 2 * n : 2]
    r4 = r_m_half[2 : 2 * n + 1 : 2]
    hh = 0.5 * h
    k1 = _kinematics(Z, V, r1)
    Z2 = Z + hh * k1
    k2 = _kinematics(Z2, V, r2)
    Z3 = Z + hh * k2
    k3 = _kinematics(Z3, V, r2)
    Z4 = Z + h * k3
    k4 = _kinematics(Z4, V, r4)
    Z_next = Z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if not sensitivities:
        return Z_next, None, None
    # Sensitivity of the stage derivatives with respect to [Z, V] (N, 6, 9).
    # dk_i = A_i (I + c_i dk_{i-1}) + [0 | B] with B = [0; I3] acting on the V columns.
    seed = np.zeros((n, 6, 9))
    seed[:, np.arange(6), np.arange(6)] = 1.0  # ∂Z/∂[Z, V] at the stage start
    B_part = np.zeros((n, 6, 9))
    B_part[:, 3, 6] = B_part[:, 4, 7] = B_part[:, 5, 8] = 1.0
    d1 = _jac_times(Z, r1, seed) + B_part
    d2 = _jac_times(Z2, r2, seed + hh * d1) + B_part
    d3 = _jac_times(Z3, r2, seed + hh * d2) + B_part
    d4 = _jac_times(Z4, r4, seed + h * d3) + B_part
    D = seed + (h / 6.0) * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
    return Z_next, D[:, :, :6], D[:, :, 6:]
