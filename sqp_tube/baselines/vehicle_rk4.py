"""RK4 discretisation of the vehicle model with exact sensitivities (LMPC family).

The LMPC predicts with the vehicle model in inertial coordinates (design §1,
§12): ``x_{k+1} = Φ(x_k, τ_k)`` with the thrust held over the interval (the
zero-order hold the plant applies) and, for MPC3, an estimated disturbance
``d̂`` added to the thrust and held as well. ``Φ`` is ``substeps`` classical RK4
steps; its derivatives ``Ad = ∂Φ/∂x`` and ``Bd = ∂Φ/∂τ`` are propagated through
every RK4 stage from the hand-derived ``A = ∂f/∂x``, ``B = ∂f/∂τ`` of
:func:`sqp_tube.model.vehicle_jacobians` (the exact derivative of the discrete
map, no finite differences). All stages of a horizon are evaluated at once,
arrays of shape (N, …), like :func:`sqp_tube.discretization.rk4_error_input`.

Stage recursion, with ``D = ∂y/∂[x_0, τ]`` (N, 6, 9) of the current iterate ``y``:

    dk_1 = A(y) D + [0 | B]
    dk_i = A(y + c_i h k_{i−1}) (D + c_i h dk_{i−1}) + [0 | B],   c = (½, ½, 1)
    D   ← D + h/6 (dk_1 + 2 dk_2 + 2 dk_3 + dk_4)

(``d̂`` enters like τ, so ``∂Φ/∂d̂ = Bd``.)
"""

from __future__ import annotations

import numpy as np

from sqp_tube.model import vehicle_jacobians, vehicle_rhs
from sqp_tube.params import AUVParams

__all__ = ["rk4_vehicle"]


def rk4_vehicle(
    x: np.ndarray,
    tau: np.ndarray,
    h: float,
    params: AUVParams,
    omega: np.ndarray | None = None,
    substeps: int = 1,
    sensitivities: bool = True,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """One interval of ``substeps`` RK4 steps per stage, thrust (and ``omega``) held.

    Parameters
    ----------
    x : ndarray, shape (N, 6)
        Vehicle state ``[x, y, ψ, u, v, r]`` at the start of each stage.
    tau : ndarray, shape (N, 3)
        Thrust held over each stage.
    h : float
        Interval length δ (s).
    params : AUVParams
    omega : ndarray, shape (3,) or (N, 3), optional
        Additive force held over the interval (MPC3's estimate ``d̂``).
    substeps : int
        RK4 steps per interval.
    sensitivities : bool
        Also return ``Ad`` (N, 6, 6) and ``Bd`` (N, 6, 3); else ``None``.

    Returns
    -------
    x_next, Ad, Bd
    """
    force = tau if omega is None else tau + omega
    hs = h / substeps
    hh = 0.5 * hs
    y = np.array(x, dtype=float)
    n = y.shape[0]
    if sensitivities:
        D = np.zeros((n, 6, 9))
        D[:, np.arange(6), np.arange(6)] = 1.0
        B_part = np.zeros((6, 9))
        B_part[:, 6:] = vehicle_jacobians(y[:1], params)[1]
    for _ in range(substeps):
        k1 = vehicle_rhs(y, force, None, params)
        y2 = y + hh * k1
        k2 = vehicle_rhs(y2, force, None, params)
        y3 = y + hh * k2
        k3 = vehicle_rhs(y3, force, None, params)
        y4 = y + hs * k3
        k4 = vehicle_rhs(y4, force, None, params)
        if sensitivities:
            d1 = vehicle_jacobians(y, params)[0] @ D + B_part
            d2 = vehicle_jacobians(y2, params)[0] @ (D + hh * d1) + B_part
            d3 = vehicle_jacobians(y3, params)[0] @ (D + hh * d2) + B_part
            d4 = vehicle_jacobians(y4, params)[0] @ (D + hs * d3) + B_part
            D = D + (hs / 6.0) * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
        y = y + (hs / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if not sensitivities:
        return y, None, None
    return y, D[:, :, :6], D[:, :, 6:]
