"""Model formulas as compiled scalar kernels (design §1, §3–5; paper eqs. 5–18).

Conventions shared by every kernel of this package:

* a *reference table* ``R`` is a float array of shape (9, T): the fields of
  :class:`sqp_tube.paths.Reference` in the order of ``_REF_FIELDS``
  (``x_m, y_m, ψ_m, u_m, v_m, r_m, u̇_m, v̇_m, ṙ_m``) at T times; a kernel takes a
  column index ``j`` into it;
* a *parameter vector* ``P`` is ``AUVParams.kernel_vector``:
  ``[M_x, M_y, M_ψ, X_u, Y_v, N_r, D_u, D_v, D_r]``;
* states are rows ``Z[k]`` of (n, 6) arrays, outputs are written into
  preallocated arrays at a row index.
"""

from __future__ import annotations

import math

import numpy as np

from sqp_tube.kernels._jit import jit

__all__ = [
    "thrust_offset_row",
    "thrust_offset_jacobian_row",
    "kinematics_row",
    "error_state_row",
    "vehicle_state_row",
    "thrust_offset_rows",
    "thrust_offset_jacobian_rows",
    "error_state_rows",
    "vehicle_state_rows",
    "kinematics_rows",
]

# rows of a reference table
X_M, Y_M, PSI_M, U_M, V_M, R_M, DU_M, DV_M, DR_M = range(9)


@jit
def thrust_offset_row(Z, k, R, j, P, out, o):
    """``out[o] = F0(Z[k], t_j)`` (eq. 10): the thrust that makes the error accelerations zero.

    ``F0_u = −M_y v̄ r̄ + (X_u + D_u|ū|) ū + M_x (u̇_m cψ_e + u_m sψ_e r_e − v̇_m sψ_e + v_m cψ_e r_e)``,
    ``F0_v = M_x ū r̄ + (Y_v + D_v|v̄|) v̄ + M_y (u̇_m sψ_e − u_m cψ_e r_e + v̇_m cψ_e + v_m sψ_e r_e)``,
    ``F0_r = −(M_x − M_y) ū v̄ + (N_r + D_r|r̄|) r̄ + M_ψ ṙ_m``, with the vehicle's own
    ``ū = u_e + u_m cψ_e − v_m sψ_e``, ``v̄ = v_e + u_m sψ_e + v_m cψ_e``, ``r̄ = r_e + r_m``.
    """
    mx, my, mpsi, xu, yv, nr, du, dv, dr = P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8]
    um, vm, rm = R[U_M, j], R[V_M, j], R[R_M, j]
    dum, dvm, drm = R[DU_M, j], R[DV_M, j], R[DR_M, j]
    ce, se = math.cos(Z[k, 2]), math.sin(Z[k, 2])
    re = Z[k, 5]
    ub = Z[k, 3] + um * ce - vm * se
    vb = Z[k, 4] + um * se + vm * ce
    rb = re + rm
    out[o, 0] = -my * vb * rb + (xu + du * abs(ub)) * ub + mx * (dum * ce + um * se * re - dvm * se + vm * ce * re)
    out[o, 1] = mx * ub * rb + (yv + dv * abs(vb)) * vb + my * (dum * se - um * ce * re + dvm * ce + vm * se * re)
    out[o, 2] = -(mx - my) * ub * vb + (nr + dr * abs(rb)) * rb + mpsi * drm


@jit
def thrust_offset_jacobian_row(Z, k, R, j, P, J, o):
    """``J[o] = ∂F0/∂Z`` at ``(Z[k], t_j)`` (3, 6); the ``x_e, y_e`` columns are zero.

    With ``∂ū/∂ψ_e = −u_m sψ_e − v_m cψ_e``, ``∂v̄/∂ψ_e = u_m cψ_e − v_m sψ_e`` and
    ``d(s|s|)/ds = 2|s|``.
    """
    mx, my, xu, yv, nr, du, dv, dr = P[0], P[1], P[3], P[4], P[5], P[6], P[7], P[8]
    um, vm, rm = R[U_M, j], R[V_M, j], R[R_M, j]
    dum, dvm = R[DU_M, j], R[DV_M, j]
    ce, se = math.cos(Z[k, 2]), math.sin(Z[k, 2])
    re = Z[k, 5]
    ub = Z[k, 3] + um * ce - vm * se
    vb = Z[k, 4] + um * se + vm * ce
    rb = re + rm
    dub = -um * se - vm * ce
    dvb = um * ce - vm * se
    du_lin = xu + 2.0 * du * abs(ub)
    dv_lin = yv + 2.0 * dv * abs(vb)
    dr_lin = nr + 2.0 * dr * abs(rb)
    mxy = mx - my
    for i in range(3):
        J[o, i, 0] = 0.0
        J[o, i, 1] = 0.0
    J[o, 0, 2] = -my * rb * dvb + du_lin * dub + mx * (-dum * se + um * ce * re - dvm * ce - vm * se * re)
    J[o, 0, 3] = du_lin
    J[o, 0, 4] = -my * rb
    J[o, 0, 5] = -my * vb + mx * (um * se + vm * ce)
    J[o, 1, 2] = mx * rb * dub + dv_lin * dvb + my * (dum * ce + um * se * re - dvm * se + vm * ce * re)
    J[o, 1, 3] = mx * rb
    J[o, 1, 4] = dv_lin
    J[o, 1, 5] = mx * ub + my * (-um * ce + vm * se)
    J[o, 2, 2] = -mxy * (dub * vb + ub * dvb)
    J[o, 2, 3] = -mxy * vb
    J[o, 2, 4] = -mxy * ub
    J[o, 2, 5] = dr_lin


@jit
def kinematics_row(Z, k, V, kv, r_m, out, o):
    """``out[o] = f_e(Z[k], V[kv])`` (eq. 11): ``ẋ_e = −u_e + y_e (r_e + r_m)``,
    ``ẏ_e = −v_e − x_e (r_e + r_m)``, ``ψ̇_e = −r_e``, ``[u̇_e, v̇_e, ṙ_e] = V``."""
    r_bar = Z[k, 5] + r_m
    out[o, 0] = Z[k, 1] * r_bar - Z[k, 3]
    out[o, 1] = -Z[k, 0] * r_bar - Z[k, 4]
    out[o, 2] = -Z[k, 5]
    out[o, 3] = V[kv, 0]
    out[o, 4] = V[kv, 1]
    out[o, 5] = V[kv, 2]


@jit
def wrap(a):
    """``a`` wrapped into (−π, π]: ``π − mod(π − a, 2π)`` (numpy's ``mod`` semantics)."""
    two_pi = 2.0 * math.pi
    b = math.pi - a
    return math.pi - np.mod(b, two_pi)


@jit
def error_state_row(x, k, R, j, out, o):
    """``out[o] = Z`` of the vehicle state ``x[k]`` against the reference at ``t_j`` (eqs. 5, 7)."""
    c, s = math.cos(x[k, 2]), math.sin(x[k, 2])
    dx = R[X_M, j] - x[k, 0]
    dy = R[Y_M, j] - x[k, 1]
    psi_e = wrap(R[PSI_M, j] - x[k, 2])
    ce, se = math.cos(psi_e), math.sin(psi_e)
    um, vm = R[U_M, j], R[V_M, j]
    out[o, 0] = c * dx + s * dy
    out[o, 1] = -s * dx + c * dy
    out[o, 2] = psi_e
    out[o, 3] = x[k, 3] - um * ce + vm * se
    out[o, 4] = x[k, 4] - um * se - vm * ce
    out[o, 5] = x[k, 5] - R[R_M, j]


@jit
def vehicle_state_row(Z, k, R, j, out, o):
    """``out[o]`` = the vehicle state of error state ``Z[k]`` at ``t_j`` (inverse of eqs. 5, 7)."""
    psi = R[PSI_M, j] - Z[k, 2]
    c, s = math.cos(psi), math.sin(psi)
    ce, se = math.cos(Z[k, 2]), math.sin(Z[k, 2])
    xe, ye = Z[k, 0], Z[k, 1]
    um, vm = R[U_M, j], R[V_M, j]
    out[o, 0] = R[X_M, j] - (c * xe - s * ye)
    out[o, 1] = R[Y_M, j] - (s * xe + c * ye)
    out[o, 2] = psi
    out[o, 3] = Z[k, 3] + um * ce - vm * se
    out[o, 4] = Z[k, 4] + um * se + vm * ce
    out[o, 5] = Z[k, 5] + R[R_M, j]


# -- row loops, for the vectorised numpy API of sqp_tube.model ----------------------------
@jit
def thrust_offset_rows(Z, R, P, out):
    for k in range(Z.shape[0]):
        thrust_offset_row(Z, k, R, k, P, out, k)


@jit
def thrust_offset_jacobian_rows(Z, R, P, J):
    for k in range(Z.shape[0]):
        thrust_offset_jacobian_row(Z, k, R, k, P, J, k)


@jit
def error_state_rows(x, R, out):
    for k in range(x.shape[0]):
        error_state_row(x, k, R, k, out, k)


@jit
def vehicle_state_rows(Z, R, out):
    for k in range(Z.shape[0]):
        vehicle_state_row(Z, k, R, k, out, k)


@jit
def kinematics_rows(Z, V, r_m, out):
    for k in range(Z.shape[0]):
        kinematics_row(Z, k, V, k, r_m[k], out, k)
