"""RK4 discretisation of the error dynamics with exact sensitivities (design §7).

One RK4 step of length ``h = δ`` per shooting stage, the error input ``V`` held
(the paper's prediction, ``prediction_hold="error_input"``). The discrete map
``Z_{k+1} = Φ_k(Z_k, V_k)`` and its exact derivatives ``Ad_k = ∂Φ_k/∂Z_k``,
``Bd_k = ∂Φ_k/∂V_k`` are propagated through the four RK4 stages from the
hand-derived ``A, B`` of :func:`sqp_tube.model.error_jacobians`. All stages of a
horizon are evaluated at once (arrays of shape (N, ...)), so the SQP makes one
call per step.

The reference enters the error dynamics only through ``r_m``; it is passed on
the half-step grid ``t_0 + j h/2``, ``j = 0 … 2N`` (shape (2N+1,)).

:func:`rk4_thrust_hold` is the vehicle's own hold (``prediction_hold="thrust"``,
design §7): the thrust ``τ_k = F0(X_k, t_k) + M U_k`` is held over the stage and the
error acceleration is ``M⁻¹(τ_k − F0(X(t), t))``, so the whole reference (not
only ``r_m``) is needed at the RK4 stage times.
"""

from __future__ import annotations

import numpy as np

from sqp_tube.model import thrust_offset, thrust_offset_jacobian
from sqp_tube.params import AUVParams
from sqp_tube.paths import _REF_FIELDS, Reference

__all__ = ["rk4_error_input", "rk4_thrust_hold", "half_step_times"]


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


# ---------------------------------------------------------------- thrust held (design §7)
def _stage_reference(ref_half: Reference, start: int, step: int, n: int) -> Reference:
    """Entries ``start, start + step, …`` (``n`` of them) of every reference field (views)."""
    sl = slice(start, start + step * (n - 1) + 1, step)
    return Reference(*(np.asarray(getattr(ref_half, f))[sl] for f in _REF_FIELDS))


def _thrust_hold_jac_times(
    X: np.ndarray, r_m: np.ndarray, mJ: np.ndarray, D: np.ndarray, E: np.ndarray
) -> np.ndarray:
    """``∂f/∂X @ D + ∂f/∂W @ E`` for ``∂f/∂X = A(X, r_m) − [0; M⁻¹ ∂F0/∂X]``, ``∂f/∂W = [0; I3]``.

    ``D`` (N, 6, p) is ``∂X/∂[X_k, W]`` at the RK4 stage, ``E`` (3, p) the constant
    ``∂W/∂[X_k, W] = [0 | I3]``; ``mJ = M⁻¹ ∂F0/∂X`` (N, 3, 6).
    """
    out = np.empty_like(D)
    r_bar = (X[:, 5] + r_m)[:, None]
    out[:, 0] = r_bar * D[:, 1] - D[:, 3] + X[:, 1, None] * D[:, 5]  # rows 0–2: A @ D
    out[:, 1] = -r_bar * D[:, 0] - D[:, 4] - X[:, 0, None] * D[:, 5]
    out[:, 2] = -D[:, 5]
    np.subtract(E, mJ @ D, out=out[:, 3:])
    return out


_W_COLUMNS = np.hstack([np.zeros((3, 6)), np.eye(3)])  # ∂W/∂[X_k, W]
_W_COLUMNS.setflags(write=False)


def rk4_thrust_hold(
    X: np.ndarray,
    U: np.ndarray,
    ref_half: Reference,
    h: float,
    params: AUVParams,
    sensitivities: bool = True,
    substeps: int = 1,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """RK4 per stage with the *thrust* held, as the vehicle does, and its exact sensitivities.

    Over stage ``k`` the error dynamics are integrated with the error input
    ``V(t) = M⁻¹(τ_k − F0(X(t), t))``, ``τ_k = F0(X_k, t_k) + M U_k`` (design §7), i.e.
    the right-hand side ``f(X, τ, t) = [kinematics(X, r_m(t)); M⁻¹(τ − F0(X, t))]``
    with the reference at each RK4 stage time. Without disturbance this is the
    undisturbed vehicle under zero-order-hold thrust, written in error coordinates.

    Sensitivities (hand-derived, exact derivatives of the discrete map):
    ``∂f/∂X = A(X, t) − [0; M⁻¹ ∂F0/∂X(X, t)]`` at every RK4 stage,
    ``∂f/∂τ = [0; M⁻¹]``, and the chain through ``τ_k``:
    ``Ad = ∂Φ/∂X_k|_τ + ∂Φ/∂τ · ∂F0/∂X(X_k, t_k)``, ``Bd = ∂Φ/∂τ · M``.
    They are propagated in the scaled thrust ``W = M⁻¹ τ`` (so ``∂f/∂W = [0; I3]``,
    ``Bd = ∂Φ/∂W``).

    Parameters
    ----------
    X : ndarray, shape (N, 6)
        Error state at the start of each stage.
    U : ndarray, shape (N, 3)
        Error input at the start of each stage (it fixes the held thrust τ_k).
    ref_half : Reference
        The full reference (all fields) on the RK4 stage grid ``t0 + j h/(2 m)``,
        ``j = 0 … 2 N m`` (fields of shape (2Nm+1,), ``m = substeps``); for ``m = 1``
        this is :attr:`sqp_tube.steptime.HorizonReference.half`.
    h : float
        Stage length δ.
    params : AUVParams
        Vehicle parameters (``M`` and the damping of ``F0``).
    sensitivities : bool
        Also return ``Ad`` (N, 6, 6) and ``Bd`` (N, 6, 3); else ``None``.
    substeps : int
        RK4 steps ``m`` per stage (thrust held over all of them), ≥ 1.

    Returns
    -------
    X_next, Ad, Bd
    """
    n, m = X.shape[0], int(substeps)
    m_inv = 1.0 / params.mass_matrix_diag
    hs = h / m
    hh = 0.5 * hs
    ref_k = _stage_reference(ref_half, 0, 2 * m, n)  # at the stage start t_k
    W = thrust_offset(X, ref_k, params) * m_inv + U  # M⁻¹ τ_k
    D = None
    if sensitivities:
        mJ_k = thrust_offset_jacobian(X, ref_k, params) * m_inv[:, None]
        E = _W_COLUMNS
        D = np.zeros((n, 6, 9))  # ∂X/∂[X_k, W]
        D[:, np.arange(6), np.arange(6)] = 1.0
    Y = X
    for i in range(m):  # substeps (m is small; the N stages are batched)
        start, mid, end = (_stage_reference(ref_half, 2 * i + c, 2 * m, n) for c in (0, 1, 2))
        Ys, Ds, ks, dks = Y, D if sensitivities else None, [], []
        for j, (ref, c) in enumerate(((start, hh), (mid, hh), (mid, hs), (end, None))):
            F0 = thrust_offset(Ys, ref, params)
            ks.append(_kinematics(Ys, W - F0 * m_inv, ref.r_m))
            if sensitivities:
                if i == 0 and j == 0:  # at (X_k, t_k): the Jacobian of τ_k
                    mJ = mJ_k
                else:
                    mJ = thrust_offset_jacobian(Ys, ref, params) * m_inv[:, None]
                dks.append(_thrust_hold_jac_times(Ys, ref.r_m, mJ, Ds, E))
            if c is not None:  # the next RK4 stage's state (and sensitivity)
                Ys = Y + c * ks[-1]
                if sensitivities:
                    Ds = D + c * dks[-1]
        Y = Y + (hs / 6.0) * (ks[0] + 2.0 * ks[1] + 2.0 * ks[2] + ks[3])
        if sensitivities:
            D = D + (hs / 6.0) * (dks[0] + 2.0 * dks[1] + 2.0 * dks[2] + dks[3])
    if not sensitivities:
        return Y, None, None
    Bd = D[:, :, 6:]
    Ad = D[:, :, :6] + Bd @ mJ_k
    return Y, Ad, Bd.copy()
