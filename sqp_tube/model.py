"""The AUV model, the error coordinates, the error dynamics and the thrust map.

Every function here is a closed-form expression of design §1, §3–5 (paper eqs. 1–18
with the deviations of design §13), and every Jacobian is derived by hand and coded
explicitly. Functions broadcast over leading axes: a state of shape (..., 6)
with reference fields of shape (...) gives results of shape (..., k) and
Jacobians of shape (..., k, j). This is how the discretisation evaluates all
stages of a horizon in one call.

Symbols: vehicle state ``x = [x, y, ψ, u, v, r]``, thrust ``τ = [F_u, F_v, F_r]``,
disturbance ``ω``; error state ``Z = [x_e, y_e, ψ_e, u_e, v_e, r_e]``, error input
``V = [V_u, V_v, V_r]``; ``M = diag(M_x, M_y, M_ψ)``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from sqp_tube.kernels import model as _km
from sqp_tube.kernels import rk4 as _krk4
from sqp_tube.params import AUVParams
from sqp_tube.paths import _REF_FIELDS, Reference

__all__ = [
    "wrap_angle",
    "vehicle_rhs",
    "vehicle_jacobians",
    "error_state",
    "vehicle_state",
    "error_rhs",
    "error_jacobians",
    "thrust_offset",
    "thrust",
    "thrust_offset_jacobian",
    "check_state",
    "reference_table",
]

TWO_PI = 2.0 * math.pi


def wrap_angle(a: ArrayLike) -> np.ndarray:
    """Wrap angle(s) into (−π, π].

    Parameters
    ----------
    a : array_like
        Angle(s) (rad).
    """
    a = np.asarray(a, dtype=float)
    return np.pi - np.mod(np.pi - a, TWO_PI)


def check_state(x: ArrayLike, name: str = "x", size: int = 6) -> np.ndarray:
    """Return ``x`` as a float array of shape (..., size), or raise a ``ValueError``
    naming ``name`` (wrong shape, non-numeric, NaN or inf).

    Parameters
    ----------
    x : array_like
        The value to check.
    name : str, optional
        Argument name used in the error message.
    size : int, optional
        Length of the last axis.
    """
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array of shape ({size},), got {x!r}") from exc
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(
            f"{name} must have shape ({size},) (or (..., {size})), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


# ----------------------------------------------------------------------------- vehicle
def vehicle_rhs(
    x: ArrayLike, tau: ArrayLike, omega: ArrayLike | None = None, params: AUVParams | None = None
) -> np.ndarray:
    """Right-hand side ``ẋ = f(x, τ, ω)`` of the disturbed vehicle (design §1, paper eq. 15).

    Parameters
    ----------
    x : array_like, shape (..., 6)
        Vehicle state ``[x, y, ψ, u, v, r]``.
    tau : array_like, shape (..., 3)
        Thrust ``[F_u, F_v, F_r]``.
    omega : array_like, shape (..., 3), optional
        Additive disturbance (N, N, N m); zero if omitted.
    params : AUVParams, optional
        Vehicle parameters (Falcon defaults if omitted).

    Returns
    -------
    ndarray, shape (..., 6)
    """
    p = params or _DEFAULT
    x = np.asarray(x, dtype=float)
    tau = np.asarray(tau, dtype=float)
    f = tau if omega is None else tau + np.asarray(omega, dtype=float)
    psi, u, v, r = x[..., 2], x[..., 3], x[..., 4], x[..., 5]
    c, s = np.cos(psi), np.sin(psi)
    out = np.empty(np.broadcast_shapes(x.shape, f.shape[:-1] + (6,)))
    out[..., 0] = u * c - v * s
    out[..., 1] = u * s + v * c
    out[..., 2] = r
    out[..., 3] = (f[..., 0] + p.m_y * v * r - (p.x_u + p.d_u * np.abs(u)) * u) / p.m_x
    out[..., 4] = (f[..., 1] - p.m_x * u * r - (p.y_v + p.d_v * np.abs(v)) * v) / p.m_y
    out[..., 5] = (f[..., 2] + (p.m_x - p.m_y) * u * v - (p.n_r + p.d_r * np.abs(r)) * r) / p.m_psi
    return out


def vehicle_jacobians(
    x: ArrayLike, params: AUVParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians ``∂f/∂x`` (…, 6, 6) and ``∂f/∂τ`` (6, 3) of :func:`vehicle_rhs`.

    The additive disturbance does not enter ``∂f/∂x`` (it is an input). The
    damping terms use ``d(s|s|)/ds = 2|s|``.

    Parameters
    ----------
    x : array_like, shape (..., 6)
        Vehicle state ``[x, y, ψ, u, v, r]``.
    params : AUVParams, optional
        Vehicle parameters (default ``AUVParams()``).
    """
    p = params or _DEFAULT
    x = np.asarray(x, dtype=float)
    psi, u, v, r = x[..., 2], x[..., 3], x[..., 4], x[..., 5]
    c, s = np.cos(psi), np.sin(psi)
    A = np.zeros(x.shape[:-1] + (6, 6))
    A[..., 0, 2] = -u * s - v * c
    A[..., 0, 3] = c
    A[..., 0, 4] = -s
    A[..., 1, 2] = u * c - v * s
    A[..., 1, 3] = s
    A[..., 1, 4] = c
    A[..., 2, 5] = 1.0
    A[..., 3, 3] = -(p.x_u + 2.0 * p.d_u * np.abs(u)) / p.m_x
    A[..., 3, 4] = p.m_y * r / p.m_x
    A[..., 3, 5] = p.m_y * v / p.m_x
    A[..., 4, 3] = -p.m_x * r / p.m_y
    A[..., 4, 4] = -(p.y_v + 2.0 * p.d_v * np.abs(v)) / p.m_y
    A[..., 4, 5] = -p.m_x * u / p.m_y
    A[..., 5, 3] = (p.m_x - p.m_y) * v / p.m_psi
    A[..., 5, 4] = (p.m_x - p.m_y) * u / p.m_psi
    A[..., 5, 5] = -(p.n_r + 2.0 * p.d_r * np.abs(r)) / p.m_psi
    B = np.zeros((6, 3))
    B[3, 0], B[4, 1], B[5, 2] = 1.0 / p.m_x, 1.0 / p.m_y, 1.0 / p.m_psi
    return A, B


# ------------------------------------------------------------------ error coordinates
def reference_table(ref: Reference, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """The fields of ``ref`` as a (9, n) table (the kernels' layout), broadcast to ``shape``.

    ``n = prod(shape)``; ``shape`` defaults to the fields' own broadcast shape.

    Parameters
    ----------
    ref : Reference
        The reference.
    shape : tuple of int, optional
        Broadcast shape of the times.
    """
    fields = [np.asarray(getattr(ref, f), dtype=float) for f in _REF_FIELDS]
    if shape is None:
        shape = np.broadcast_shapes(*(f.shape for f in fields))
    n = int(np.prod(shape))
    R = np.empty((9, n))
    for i, f in enumerate(fields):
        R[i] = np.broadcast_to(f, shape).ravel()
    return R


def _rows(a: np.ndarray, shape: tuple[int, ...], width: int) -> np.ndarray:
    """``a`` (..., width) broadcast to ``shape + (width,)`` as a C-contiguous (n, width) array,
    always a writable copy: a read-only view (``broadcast_to`` without broadcasting) would be
    a second argument type, and numba compiles each kernel once per type."""
    return np.array(np.broadcast_to(a, shape + (width,)).reshape(-1, width), dtype=float, order="C")


def _flat(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``a`` broadcast to ``shape`` as a writable C-contiguous 1-D copy (:func:`_rows` of width 1)."""
    return _rows(np.asarray(a)[..., None], shape, 1).ravel()


def _on_rows(kernel, Z: ArrayLike, ref: Reference, tail: tuple[int, ...], *extra) -> np.ndarray:
    """``kernel(rows of Z, reference table, *extra, out)`` over the broadcast of ``Z``'s leading
    axes with the reference's, the result reshaped to ``shape + tail``."""
    Z = np.asarray(Z, dtype=float)
    shape = np.broadcast_shapes(Z.shape[:-1], np.shape(ref.u_m))
    out = np.empty((int(np.prod(shape)),) + tail)
    kernel(_rows(Z, shape, 6), reference_table(ref, shape), *extra, out)
    return out.reshape(shape + tail)


def error_state(x: ArrayLike, ref: Reference) -> np.ndarray:
    """Error state ``Z`` of vehicle state ``x`` against ``ref`` (design §3, paper eqs. 5, 7).

    ``[x_e, y_e] = Rᵀ(ψ) [x_m − x, y_m − y]``, ``ψ_e = wrap(ψ_m − ψ)`` in (−π, π] whatever
    branch ``ψ`` is reported on, ``u_e = u − u_m cψ_e + v_m sψ_e``,
    ``v_e = v − u_m sψ_e − v_m cψ_e``, ``r_e = r − r_m``
    (compiled: :func:`sqp_tube.kernels.model.error_state_row`).

    Parameters
    ----------
    x : array_like, shape (..., 6)
        Vehicle state ``[x, y, ψ, u, v, r]``.
    ref : Reference
        The reference at the same time(s).
    """
    return _on_rows(_km.error_state_rows, x, ref, (6,))


def vehicle_state(Z: ArrayLike, ref: Reference) -> np.ndarray:
    """Vehicle state from error state ``Z`` and ``ref``: the inverse of :func:`error_state`.

    The heading is returned as ``ψ = ψ_m − ψ_e``, i.e. on the branch nearest the
    (continuous) reference heading; the round trip is exact, with ``ψ`` equal
    modulo 2π.

    Parameters
    ----------
    Z : array_like, shape (..., 6)
        Error state ``[x_e, y_e, ψ_e, u_e, v_e, r_e]``.
    ref : Reference
        The reference at the same time(s).
    """
    return _on_rows(_km.vehicle_state_rows, Z, ref, (6,))


# ------------------------------------------------------------------- error dynamics
def error_rhs(
    Z: ArrayLike,
    V: ArrayLike,
    ref: Reference | None = None,
    *,
    r_m: ArrayLike | None = None,
    omega: ArrayLike | None = None,
    params: AUVParams | None = None,
) -> np.ndarray:
    """Error dynamics ``Ż = f_e(Z, V)`` (design §4, paper eqs. 11, 16).

    ``ẋ_e = −u_e + y_e (r_e + r_m)``, ``ẏ_e = −v_e − x_e (r_e + r_m)``, ``ψ̇_e = −r_e``,
    ``[u̇_e, v̇_e, ṙ_e] = V (+ M⁻¹ ω)`` (compiled: :func:`sqp_tube.kernels.model.kinematics_row`).

    Parameters
    ----------
    Z : array_like, shape (..., 6)
    V : array_like, shape (..., 3)
    ref : Reference, optional
        Supplies ``r_m``; or pass ``r_m`` directly (the only reference quantity used).
    omega : array_like, shape (..., 3), optional
        Disturbance in force units; requires ``params`` for ``M`` (defaults otherwise).
    r_m : array_like, optional
        Reference yaw rate, instead of ``ref``.
    params : AUVParams, optional
        Vehicle parameters (default ``AUVParams()``).
    """
    Z = np.asarray(Z, dtype=float)
    V = np.asarray(V, dtype=float)
    rm = np.asarray(ref.r_m if r_m is None else r_m, dtype=float)
    shape = np.broadcast_shapes(Z.shape[:-1], V.shape[:-1], rm.shape)
    out = np.empty((int(np.prod(shape)), 6))
    _km.kinematics_rows(_rows(Z, shape, 6), _rows(V, shape, 3), _flat(rm, shape), out)
    out = out.reshape(shape + (6,))
    if omega is not None:
        p = params or _DEFAULT
        out[..., 3:] += np.asarray(omega, dtype=float) / p.mass_matrix_diag
    return out


def error_jacobians(
    Z: ArrayLike, ref: Reference | None = None, *, r_m: ArrayLike | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Hand-derived Jacobians ``A = ∂f_e/∂Z`` (…, 6, 6) and ``B = ∂f_e/∂V`` (6, 3).

    Nonzeros of ``A``: ``A[0,1] = r_e + r_m``, ``A[0,3] = −1``, ``A[0,5] = y_e``,
    ``A[1,0] = −(r_e + r_m)``, ``A[1,4] = −1``, ``A[1,5] = −x_e``, ``A[2,5] = −1``;
    ``B = [0; I3]`` (compiled: the RK4 kernels' ``A @ D`` applied to the identity).

    Parameters
    ----------
    Z : array_like, shape (..., 6)
        Error state ``[x_e, y_e, ψ_e, u_e, v_e, r_e]``.
    ref : Reference, optional
        Supplies ``r_m``; or pass ``r_m``.
    r_m : array_like, optional
        Reference yaw rate.
    """
    Z = np.asarray(Z, dtype=float)
    rm = np.asarray(ref.r_m if r_m is None else r_m, dtype=float)
    shape = np.broadcast_shapes(Z.shape[:-1], rm.shape)
    A = np.empty((int(np.prod(shape)), 6, 6))
    _krk4.error_jacobian_rows(_rows(Z, shape, 6), _flat(rm, shape), A)
    return A.reshape(shape + (6, 6)), ERROR_INPUT_MATRIX.copy()


ERROR_INPUT_MATRIX = np.vstack([np.zeros((3, 3)), np.eye(3)])
ERROR_INPUT_MATRIX.setflags(write=False)


# ------------------------------------------------------------------------ thrust map
def thrust_offset(Z: ArrayLike, ref: Reference, params: AUVParams | None = None) -> np.ndarray:
    """``F0(Z, t)``: the thrust that makes the error accelerations zero (design §5, eq. 10).

    ``F(Z, t, V) = F0(Z, t) + M V`` makes the undisturbed plant's error
    accelerations equal ``V``. With ``ū, v̄, r̄`` the vehicle's own velocities::

        F0_u = −M_y v̄ r̄ + (X_u + D_u|ū|) ū + M_x (u̇_m cψ_e + u_m sψ_e r_e − v̇_m sψ_e + v_m cψ_e r_e)
        F0_v =  M_x ū r̄ + (Y_v + D_v|v̄|) v̄ + M_y (u̇_m sψ_e − u_m cψ_e r_e + v̇_m cψ_e + v_m sψ_e r_e)
        F0_r = −(M_x − M_y) ū v̄ + (N_r + D_r|r̄|) r̄ + M_ψ ṙ_m

    (compiled: :func:`sqp_tube.kernels.model.thrust_offset_row`).

    Parameters
    ----------
    Z : array_like, shape (..., 6)
        Error state ``[x_e, y_e, ψ_e, u_e, v_e, r_e]``.
    ref : Reference
        The reference at the same time(s).
    params : AUVParams, optional
        Vehicle parameters (default ``AUVParams()``).

    Returns
    -------
    ndarray, shape (..., 3)
    """
    return _on_rows(_km.thrust_offset_rows, Z, ref, (3,), (params or _DEFAULT).kernel_vector)


def thrust(
    Z: ArrayLike, V: ArrayLike, ref: Reference, params: AUVParams | None = None
) -> np.ndarray:
    """Thrust ``F(Z, t, V) = F0(Z, t) + M V`` (paper eq. 10), shape (..., 3).

    Parameters
    ----------
    Z : array_like, shape (..., 6)
        Error state ``[x_e, y_e, ψ_e, u_e, v_e, r_e]``.
    V : array_like, shape (..., 3)
        Error input.
    ref : Reference
        The reference at the same time(s).
    params : AUVParams, optional
        Vehicle parameters (default ``AUVParams()``).
    """
    p = params or _DEFAULT
    return thrust_offset(Z, ref, p) + p.mass_matrix_diag * np.asarray(V, dtype=float)


def thrust_offset_jacobian(
    Z: ArrayLike, ref: Reference, params: AUVParams | None = None
) -> np.ndarray:
    """Hand-derived ``∂F0/∂Z``, shape (..., 3, 6); columns ``x_e, y_e`` are zero.

    With ``∂ū/∂ψ_e = −u_m sψ_e − v_m cψ_e``, ``∂v̄/∂ψ_e = u_m cψ_e − v_m sψ_e`` and
    ``d(s|s|)/ds = 2|s|`` (compiled: :func:`sqp_tube.kernels.model.thrust_offset_jacobian_row`).

    Parameters
    ----------
    Z : array_like, shape (..., 6)
        Error state ``[x_e, y_e, ψ_e, u_e, v_e, r_e]``.
    ref : Reference
        The reference at the same time(s).
    params : AUVParams, optional
        Vehicle parameters (default ``AUVParams()``).
    """
    return _on_rows(_km.thrust_offset_jacobian_rows, Z, ref, (3, 6), (params or _DEFAULT).kernel_vector)


_DEFAULT = AUVParams()
