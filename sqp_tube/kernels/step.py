"""Compiled pieces of the controller's step outside the problems: the thrust that leaves
the controller, and the step record's summary numbers (design §9–10)."""

from __future__ import annotations

import math

from sqp_tube.kernels._jit import jit

__all__ = ["saturated_thrust", "tube_summary", "scaled_max", "quadratic_cost"]


@jit
def saturated_thrust(F0, mass, u0, lo, hi, safe, tau, tau_sat):
    """``τ = F0 + M U_0`` (eq. 10 with U) and ``clip(τ, F_min, F_max)``; a non-finite ``τ``
    is replaced by the last safe thrust ``safe`` (clipped, NaN → 0). Returns
    ``(saturated, finite)``: whether clipping moved ``τ`` by more than 1e-6 relative, and
    whether ``τ`` was finite."""
    finite = True
    for a in range(3):
        t = F0[a] + mass[a] * u0[a]
        tau[a] = t
        tau_sat[a] = min(max(t, lo[a]), hi[a])
        if not math.isfinite(tau_sat[a]):
            finite = False
    if not finite:
        for a in range(3):
            s = safe[a]
            if math.isnan(s):
                s = 0.0
            tau_sat[a] = min(max(s, lo[a]), hi[a])
    saturated = False
    for a in range(3):
        if abs(tau_sat[a] - tau[a]) > 1e-6 * (1.0 + abs(tau[a])):
            saturated = True
    return saturated, finite


@jit
def _qnorm(a, b, L):
    """``‖a − b‖_Q̄`` with ``Q̄ = LᵀL``."""
    sq = 0.0
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += (a[j] - b[j]) * L[i, j]
        sq += acc * acc
    return math.sqrt(sq)


@jit
def tube_summary(x_err, z_nom, z_set, L):
    """``(‖X̃_e − Z_nom‖_Q̄, ‖X̃_e − Z̄_{N2}‖_Q̄, ‖Z_nom‖)``: the tube distance and the
    stage-0 distances of 𝕏_e and of Problem 1's state set."""
    nz = 0.0
    for i in range(6):
        nz += z_nom[i] * z_nom[i]
    return _qnorm(x_err, z_nom, L), _qnorm(x_err, z_set, L), math.sqrt(nz)


@jit
def scaled_max(w, idx, kappa):
    """``max_i w[idx_i] / κ`` (the largest unscaled slack)."""
    m = -math.inf
    for i in range(idx.shape[0]):
        v = w[idx[i]] / kappa
        if v > m:
            m = v
    return m


@jit
def quadratic_cost(P_data, rows, cols, offdiag, q, w):
    """``½ wᵀPw + qᵀw`` from the upper triangle of ``P`` in CSC ``.data`` order."""
    s = 0.0
    for e in range(P_data.shape[0]):
        s += P_data[e] * w[rows[e]] * w[cols[e]] * (1.0 + offdiag[e])
    lin = 0.0
    for i in range(w.shape[0]):
        lin += q[i] * w[i]
    return 0.5 * s + lin
