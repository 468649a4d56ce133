"""CasADi ``SX`` expressions of the tube MPC's model pieces (design §4, §5, §7, §9).

The same equations as :mod:`sqp_tube.model` and :mod:`sqp_tube.discretization`,
written symbolically so that CasADi can differentiate them: the error dynamics,
one RK4 step with the error input held, the thrust offset ``F0`` and the rows
of a norm constraint in the two forms the peers use.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from sqp_tube.params import AUVParams

__all__ = ["NORM_EPS", "NormForm", "error_dynamics", "norm_rows", "quad", "rk4_step", "thrust_offset"]

#: How a norm constraint ``‖d‖_W ≤ ρ`` is written (see :func:`norm_rows`).
NormForm = Literal["squared", "smoothed"]

#: Smoothing of ``‖d‖`` in the ``"smoothed"`` form, ``sqrt(dᵀWd + ε²) − ε`` (error below ε).
NORM_EPS = 1e-6


def error_dynamics(ca: Any, Z: Any, V: Any, r_m: Any) -> Any:
    """Error dynamics ``f_e(Z, V)`` (design §4) for one stage (SX column vectors)."""
    r_bar = Z[5] + r_m
    return ca.vertcat(Z[1] * r_bar - Z[3], -Z[0] * r_bar - Z[4], -Z[5], V[0], V[1], V[2])


def rk4_step(ca: Any, Z: Any, V: Any, r1: Any, r2: Any, r4: Any, h: float) -> Any:
    """One RK4 step with ``V`` held; ``r_m`` at the start, middle and end of the step (design §7)."""
    k1 = error_dynamics(ca, Z, V, r1)
    k2 = error_dynamics(ca, Z + 0.5 * h * k1, V, r2)
    k3 = error_dynamics(ca, Z + 0.5 * h * k2, V, r2)
    k4 = error_dynamics(ca, Z + h * k3, V, r4)
    return Z + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def thrust_offset(ca: Any, Z: Any, ref: list[Any], p: AUVParams) -> Any:
    """``F0(Z, t)`` (design §5, eq. 10); ``ref`` = (u_m, v_m, r_m, du_m, dv_m, dr_m) at t."""
    u_m, v_m, r_m, du_m, dv_m, dr_m = ref
    ce, se = ca.cos(Z[2]), ca.sin(Z[2])
    ub = Z[3] + u_m * ce - v_m * se
    vb = Z[4] + u_m * se + v_m * ce
    rb = Z[5] + r_m
    re = Z[5]
    fu = (
        -p.m_y * vb * rb
        + (p.x_u + p.d_u * ca.fabs(ub)) * ub
        + p.m_x * (du_m * ce + u_m * se * re - dv_m * se + v_m * ce * re)
    )
    fv = (
        p.m_x * ub * rb
        + (p.y_v + p.d_v * ca.fabs(vb)) * vb
        + p.m_y * (du_m * se - u_m * ce * re + dv_m * ce + v_m * se * re)
    )
    fr = -(p.m_x - p.m_y) * ub * vb + (p.n_r + p.d_r * ca.fabs(rb)) * rb + p.m_psi * dr_m
    return ca.vertcat(fu, fv, fr)


def quad(ca: Any, d: Any, W: np.ndarray) -> Any:
    """``dᵀ W d``."""
    return ca.mtimes([d.T, ca.DM(W), d])


def norm_rows(
    ca: Any, d: Any, W: np.ndarray, rho: Any, form: NormForm, rho_positive: bool
) -> tuple[Any, list[float], list[float]]:
    """Rows ``(g, lbg, ubg)`` of ``‖d‖_W ≤ ρ``.

    ``"squared"`` (the converged peers): ``dᵀWd − ρ² ≤ 0`` plus ``ρ ≥ 0`` unless
    ρ is positive by construction — the same feasible set as the cone, and twice
    differentiable everywhere (``sqrt`` is not at ``d = 0``, where the tube's
    ancillary state sits whenever the disturbance is small).

    ``"smoothed"`` (one SQP iteration from a shifted guess):
    ``sqrt(dᵀWd + ε²) − ε ≤ ρ``, whose linearisation is the cut along the
    iterate, plus the box ``|d_i| ≤ w_i ρ`` (``w_i = sqrt((W⁻¹)_ii)``), implied by
    the norm, which keeps the linearised constraint meaningful where ``d ≈ 0``
    (design §9); the squared form linearises into a much weaker cut far from the
    set, and the plain cut is vacuous at ``d = 0``.
    """
    if form == "squared":
        g, lbg, ubg = [quad(ca, d, W) - rho**2], [-np.inf], [0.0]
        if not rho_positive:
            g.append(rho)
            lbg.append(0.0)
            ubg.append(np.inf)
        return ca.vertcat(*g), lbg, ubg
    if form != "smoothed":
        raise ValueError(f"form must be 'squared' or 'smoothed', got {form!r}")
    w = np.sqrt(np.diag(np.linalg.inv(W)))
    g = [ca.sqrt(quad(ca, d, W) + NORM_EPS**2) - NORM_EPS - rho, d - ca.DM(w) * rho, -d - ca.DM(w) * rho]
    n = d.shape[0]
    return ca.vertcat(*g), [-np.inf] * (1 + 2 * n), [0.0] * (1 + 2 * n)
