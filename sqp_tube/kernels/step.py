"""Compiled pieces of the controller's step outside the problems: the thrust that leaves
the controller, and the step record's summary numbers (design §9–10)."""

from __future__ import annotations

import math

from sqp_tube.kernels._jit import jit
from sqp_tube.kernels.rk4 import rk4_error_input_into

__all__ = ["saturated_thrust", "tube_summary", "scaled_max", "quadratic_cost", "plan_set_excess", "extend_by_local_law"]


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


@jit
def plan_set_excess(w, z_idx, sigma, varsigma):
    """``max(‖Z_N‖ − σ, max_k ‖Z_k‖ − ς)`` over k ≥ 1 of the plan ``Z_k = w[z_idx[k]]``
    (negative inside its sets); ``inf`` for a plan that is not finite."""
    worst = -math.inf
    last = 0.0
    for k in range(1, z_idx.shape[0]):
        sq = 0.0
        for i in range(z_idx.shape[1]):
            v = w[z_idx[k, i]]
            sq += v * v
        nrm = math.sqrt(sq)
        if not math.isfinite(nrm):
            return math.inf
        worst = max(worst, nrm)
        last = nrm
    return max(last - sigma, worst - varsigma)


@jit
def extend_by_local_law(z_prev, w, z_idx, v_idx, K, r_half, h, Zb, Vb, Zn, Ad, Bd):
    """The last stage of a shifted plan ``w``: ``V_{N−1} = K Z_N`` and ``Z_N = Φ(Z_N, V_{N−1})``
    (one RK4 step, ``r_half`` its three half-step yaw rates) from the previous plan's
    ``Z_N = z_prev[z_idx]``; written at ``w[v_idx]`` and ``w[z_idx]``. ``Zb``, ``Vb``,
    ``Zn`` (1, 6) / (1, 3) / (1, 6) and the unused sensitivity arrays are work arrays."""
    for i in range(6):
        Zb[0, i] = z_prev[z_idx[i]]
    for a in range(3):
        acc = 0.0
        for j in range(6):
            acc += K[a, j] * Zb[0, j]
        Vb[0, a] = acc
        w[v_idx[a]] = acc
    rk4_error_input_into(Zb, Vb, r_half, h, Zn, Ad, Bd, False)
    for i in range(6):
        w[z_idx[i]] = Zn[0, i]


@jit
def norm_excess(x, v, center, beta, L, a, out):
    """``out[k] = ‖x_k − c_k‖_Q̄ − (a · v_k + β_k)`` (``Q̄ = LᵀL``): the nonlinear value of
    each soft norm constraint (positive: violated)."""
    for k in range(x.shape[0]):
        rhs = beta[k]
        for j in range(a.shape[0]):
            rhs += a[j] * v[k, j]
        out[k] = _qnorm(x[k], center[k], L) - rhs


@jit
def bound_excess_l1(c, lo, hi):
    """``Σ max(c − hi, 0) + max(lo − c, 0)``: the L1 violation of ``lo ≤ c ≤ hi``
    (NaN if a value is NaN, as with numpy)."""
    total = 0.0
    for i in range(c.shape[0]):
        if c[i] != c[i]:
            return math.nan
        if c[i] > hi[i]:
            total += c[i] - hi[i]
        elif c[i] < lo[i]:
            total += lo[i] - c[i]
    return total
