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

from sqp_tube.kernels.rk4 import rk4_error_input_into, rk4_thrust_hold_into
from sqp_tube.model import reference_table
from sqp_tube.params import AUVParams
from sqp_tube.paths import Reference

__all__ = ["rk4_error_input", "rk4_thrust_hold", "half_step_times"]


def half_step_times(t0: float, h: float, n_stages: int) -> np.ndarray:
    """The RK4 stage times ``t0 + j h/2``, ``j = 0 … 2 n_stages``, shape (2N+1,)."""
    return t0 + 0.5 * h * np.arange(2 * n_stages + 1)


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
    Z = np.ascontiguousarray(Z, dtype=float)
    V = np.ascontiguousarray(V, dtype=float)
    Z_next, Ad, Bd = _outputs(Z.shape[0], sensitivities)
    rk4_error_input_into(Z, V, np.ascontiguousarray(r_m_half, dtype=float), float(h), Z_next, Ad, Bd, sensitivities)
    if not sensitivities:
        return Z_next, None, None
    return Z_next, Ad, Bd


_NO_SENS6 = np.empty((0, 6, 6))
_NO_SENS3 = np.empty((0, 6, 3))


def _outputs(n: int, sensitivities: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The next states (n, 6) and, if asked, ``Ad`` (n, 6, 6) and ``Bd`` (n, 6, 3) to fill."""
    if not sensitivities:
        return np.empty((n, 6)), _NO_SENS6, _NO_SENS3
    return np.empty((n, 6)), np.empty((n, 6, 6)), np.empty((n, 6, 3))


# ---------------------------------------------------------------- thrust held (design §7)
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
    X = np.ascontiguousarray(X, dtype=float)
    U = np.ascontiguousarray(U, dtype=float)
    X_next, Ad, Bd = _outputs(X.shape[0], sensitivities)
    R = reference_table(ref_half)
    m_inv = 1.0 / params.mass_matrix_diag
    rk4_thrust_hold_into(
        X, U, R, float(h), params.kernel_vector, m_inv, int(substeps), X_next, Ad, Bd, sensitivities
    )
    if not sensitivities:
        return X_next, None, None
    return X_next, Ad, Bd
