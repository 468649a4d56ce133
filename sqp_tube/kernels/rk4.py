"""RK4 of the error dynamics with exact sensitivities, compiled (design §7).

:func:`rk4_error_input_into` — the paper's prediction, the error input ``V`` held
over each stage; :func:`rk4_thrust_hold_into` — the vehicle's zero-order hold of the
thrust ``τ_k = F0(X_k, t_k) + M U_k``. Both propagate ``∂X/∂[X_k, V_k]`` (6 × 9)
through the four RK4 stages from the hand-derived Jacobians, i.e. the exact
derivative of the discrete map, and write ``X_{k+1}``, ``Ad_k``, ``Bd_k`` of all
stages into preallocated arrays. The operation order is that of the formulas in
:mod:`sqp_tube.discretization`'s docstrings.
"""

from __future__ import annotations

import numpy as np

from sqp_tube.kernels._jit import jit
from sqp_tube.kernels.model import R_M, kinematics_row, thrust_offset_jacobian_row, thrust_offset_row

__all__ = ["error_jacobian_rows", "rk4_error_input_into", "rk4_thrust_hold_into"]


@jit
def _jac_times(Y, i, r_m, D, out):
    """``out = A(Y[i], r_m) @ D`` (6 × 9) for the error dynamics' ``A = ∂f_e/∂Z``
    (rows 3–5 of A are zero)."""
    r_bar = Y[i, 5] + r_m
    for c in range(9):
        out[0, c] = r_bar * D[1, c] - D[3, c] + Y[i, 1] * D[5, c]
        out[1, c] = -r_bar * D[0, c] - D[4, c] - Y[i, 0] * D[5, c]
        out[2, c] = -D[5, c]
        out[3, c] = 0.0
        out[4, c] = 0.0
        out[5, c] = 0.0


@jit
def error_jacobian_rows(Z, r_m, A):
    """``A[k] = ∂f_e/∂Z`` at ``(Z[k], r_m[k])``: :func:`_jac_times` of the identity."""
    seed = np.zeros((6, 9))
    out = np.empty((6, 9))
    for i in range(6):
        seed[i, i] = 1.0
    for k in range(Z.shape[0]):
        _jac_times(Z, k, r_m[k], seed, out)
        for i in range(6):
            for c in range(6):
                A[k, i, c] = out[i, c]


@jit
def rk4_error_input_into(Z, V, r_half, h, Zn, Ad, Bd, sensitivities):
    """One RK4 step of length ``h`` per stage with ``V`` held; ``r_m`` of stage k at
    ``r_half[2k], r_half[2k+1], r_half[2k+2]`` (start, middle, end).

    ``k1 = f(Z, r1)``, ``k2 = f(Z + h/2 k1, r2)``, ``k3 = f(Z + h/2 k2, r2)``,
    ``k4 = f(Z + h k3, r4)``, ``Z⁺ = Z + h/6 (k1 + 2k2 + 2k3 + k4)``; the
    sensitivities ``d_i = A_i (I + c_i d_{i−1}) + [0 | B]`` alike.
    """
    n = Z.shape[0]
    hh = 0.5 * h
    h6 = h / 6.0
    K = np.empty((4, 6))
    Y = np.empty((3, 6))  # the RK4 stage states Z2, Z3, Z4
    dK = np.empty((4, 6, 9))
    S = np.empty((6, 9))  # seed + c d_{i-1}
    for k in range(n):
        r1, r2, r4 = r_half[2 * k], r_half[2 * k + 1], r_half[2 * k + 2]
        kinematics_row(Z, k, V, k, r1, K, 0)
        for i in range(6):
            Y[0, i] = Z[k, i] + hh * K[0, i]
        kinematics_row(Y, 0, V, k, r2, K, 1)
        for i in range(6):
            Y[1, i] = Z[k, i] + hh * K[1, i]
        kinematics_row(Y, 1, V, k, r2, K, 2)
        for i in range(6):
            Y[2, i] = Z[k, i] + h * K[2, i]
        kinematics_row(Y, 2, V, k, r4, K, 3)
        for i in range(6):
            Zn[k, i] = Z[k, i] + h6 * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])
        if not sensitivities:
            continue
        # stage 1 from the seed [I | 0]
        for i in range(6):
            for c in range(9):
                S[i, c] = 1.0 if i == c else 0.0
        _jac_times(Z, k, r1, S, dK[0])
        dK[0, 3, 6] += 1.0
        dK[0, 4, 7] += 1.0
        dK[0, 5, 8] += 1.0
        for st in range(1, 4):
            c_ = hh if st < 3 else h
            for i in range(6):
                for c in range(9):
                    S[i, c] = (1.0 if i == c else 0.0) + c_ * dK[st - 1, i, c]
            _jac_times(Y, st - 1, r2 if st < 3 else r4, S, dK[st])
            dK[st, 3, 6] += 1.0
            dK[st, 4, 7] += 1.0
            dK[st, 5, 8] += 1.0
        for i in range(6):
            for c in range(9):
                acc = dK[0, i, c] + 2.0 * dK[1, i, c] + 2.0 * dK[2, i, c] + dK[3, i, c]
                val = (1.0 if i == c else 0.0) + h6 * acc
                if c < 6:
                    Ad[k, i, c] = val
                else:
                    Bd[k, i, c - 6] = val


@jit
def _thrust_hold_rhs(Y, i, R, j, P, m_inv, W, F0, Vs, K, o):
    """``K[o] = f(Y[i], W, t_j)``: kinematics with the error input ``W − M⁻¹ F0(Y[i], t_j)``."""
    thrust_offset_row(Y, i, R, j, P, F0, 0)
    for a in range(3):
        Vs[0, a] = W[a] - F0[0, a] * m_inv[a]
    kinematics_row(Y, i, Vs, 0, R[R_M, j], K, o)


@jit
def _thrust_hold_jac_times(Y, i, r_m, mJ, D, out):
    """``out = ∂f/∂X @ D + ∂f/∂W @ E`` with ``∂f/∂X = A − [0; M⁻¹ ∂F0/∂X]``,
    ``∂f/∂W = [0; I3]``, ``E = [0 | I3]``; ``mJ = M⁻¹ ∂F0/∂X`` (3, 6)."""
    r_bar = Y[i, 5] + r_m
    for c in range(9):
        out[0, c] = r_bar * D[1, c] - D[3, c] + Y[i, 1] * D[5, c]
        out[1, c] = -r_bar * D[0, c] - D[4, c] - Y[i, 0] * D[5, c]
        out[2, c] = -D[5, c]
        for a in range(3):
            acc = 0.0
            for b in range(6):
                acc += mJ[a, b] * D[b, c]
            e = 1.0 if c == 6 + a else 0.0
            out[3 + a, c] = e - acc


@jit
def rk4_thrust_hold_into(X, U, R, h, P, m_inv, substeps, Xn, Ad, Bd, sensitivities):
    """RK4 per stage with the *thrust* held (design §7), ``substeps`` RK4 steps per stage.

    ``R`` holds the reference on the RK4 grid ``t0 + j h/(2m)``, ``j = 0 … 2Nm``
    (``m = substeps``). Over stage k, ``W = M⁻¹ τ_k = M⁻¹ F0(X_k, t_k) + U_k`` is held
    and ``Ẋ = [kinematics(X, r_m); W − M⁻¹ F0(X, t)]``. Sensitivities are propagated
    in ``W`` (``∂f/∂W = [0; I3]``) and chained through ``τ_k``:
    ``Ad = ∂X⁺/∂X_k|_W + Bd · M⁻¹∂F0/∂X(X_k, t_k)``, ``Bd = ∂X⁺/∂W``.
    """
    n, m = X.shape[0], substeps
    hs = h / m
    hh = 0.5 * hs
    h6 = hs / 6.0
    W = np.empty(3)
    F0 = np.empty((1, 3))
    Vs = np.empty((1, 3))
    Jt = np.empty((1, 3, 6))
    mJk = np.empty((3, 6))
    mJ = np.empty((3, 6))
    Yc = np.empty((1, 6))  # current substep start
    Ys = np.empty((1, 6))  # RK4 stage state
    K = np.empty((4, 6))
    D = np.empty((6, 9))
    Ds = np.empty((6, 9))
    dK = np.empty((4, 6, 9))
    for k in range(n):
        j0 = 2 * m * k
        thrust_offset_row(X, k, R, j0, P, F0, 0)
        for a in range(3):
            W[a] = F0[0, a] * m_inv[a] + U[k, a]
        if sensitivities:
            thrust_offset_jacobian_row(X, k, R, j0, P, Jt, 0)
            for a in range(3):
                for b in range(6):
                    mJk[a, b] = Jt[0, a, b] * m_inv[a]
            for a in range(6):
                for c in range(9):
                    D[a, c] = 1.0 if a == c else 0.0
        for a in range(6):
            Yc[0, a] = X[k, a]
        for i in range(m):
            js = j0 + 2 * i
            for a in range(6):
                Ys[0, a] = Yc[0, a]
            if sensitivities:
                for a in range(6):
                    for c in range(9):
                        Ds[a, c] = D[a, c]
            for st in range(4):
                j = js if st == 0 else (js + 1 if st < 3 else js + 2)
                _thrust_hold_rhs(Ys, 0, R, j, P, m_inv, W, F0, Vs, K, st)
                if sensitivities:
                    if i == 0 and st == 0:
                        for a in range(3):
                            for b in range(6):
                                mJ[a, b] = mJk[a, b]
                    else:
                        thrust_offset_jacobian_row(Ys, 0, R, j, P, Jt, 0)
                        for a in range(3):
                            for b in range(6):
                                mJ[a, b] = Jt[0, a, b] * m_inv[a]
                    _thrust_hold_jac_times(Ys, 0, R[R_M, j], mJ, Ds, dK[st])
                if st < 3:
                    c_ = hh if st < 2 else hs
                    for a in range(6):
                        Ys[0, a] = Yc[0, a] + c_ * K[st, a]
                    if sensitivities:
                        for a in range(6):
                            for c in range(9):
                                Ds[a, c] = D[a, c] + c_ * dK[st, a, c]
            for a in range(6):
                Yc[0, a] = Yc[0, a] + h6 * (K[0, a] + 2.0 * K[1, a] + 2.0 * K[2, a] + K[3, a])
            if sensitivities:
                for a in range(6):
                    for c in range(9):
                        D[a, c] = D[a, c] + h6 * (dK[0, a, c] + 2.0 * dK[1, a, c] + 2.0 * dK[2, a, c] + dK[3, a, c])
        for a in range(6):
            Xn[k, a] = Yc[0, a]
        if sensitivities:
            for a in range(6):
                for c in range(3):
                    Bd[k, a, c] = D[a, 6 + c]
                for b in range(6):
                    acc = 0.0
                    for c in range(3):
                        acc += D[a, 6 + c] * mJk[c, b]
                    Ad[k, a, b] = D[a, b] + acc
