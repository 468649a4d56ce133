"""Linear extended state observer, one per velocity channel (MPC3, design §12).

For the body velocity ``ν = [u, v, r]`` with ``M ν̇ = τ + d − C(ν)ν − D(ν)ν`` the
observer estimates ``ν`` (``z1``) and the lumped disturbance acceleration
``M⁻¹ d`` (``z2``)::

    e = z1 − ν
    ż1 = M⁻¹(τ − C(ν)ν − D(ν)ν) + z2 − β1 e
    ż2 = −β2 e                       β1 = 2 ω_o,  β2 = ω_o²

and ``d̂ = M z2``. For a constant ``d`` and an exact ``ν`` the errors
``e1 = z1 − ν``, ``e2 = z2 − M⁻¹d`` obey ``ë1 + β1 ė1 + β2 e1 = 0`` (a double pole
at ``−ω_o``); from ``z1(0) = ν(0)``, ``z2(0) = 0``::

    e2(t) / e2(0) = (1 + ω_o t) e^{−ω_o t}

without overshoot: within 5 % after ``4.74/ω_o``, within 2 % after ``5.83/ω_o``.

*Sampled implementation.* The controller sees ``ν`` only at the sampling
instants. :meth:`LinearESO.update` integrates the observer over the last interval
``[t_{k−1}, t_k]`` with RK4 (``substeps`` steps), the thrust ``τ_{k−1}`` that was
held over it, and ``ν`` interpolated linearly between the measurements
``ν_{k−1}`` and ``ν_k``; the estimate at ``t_k`` thus uses the measurement of ``t_k``.
"""

from __future__ import annotations

import numpy as np

from sqp_tube.params import AUVParams

__all__ = ["LinearESO", "body_acceleration"]


def body_acceleration(nu: np.ndarray, tau: np.ndarray, params: AUVParams) -> np.ndarray:
    """``M⁻¹(τ − C(ν)ν − D(ν)ν)``: the undisturbed body acceleration (design §1), (..., 3)."""
    p = params
    u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
    out = np.empty(np.broadcast_shapes(nu.shape, np.shape(tau)))
    out[..., 0] = (tau[..., 0] + p.m_y * v * r - (p.x_u + p.d_u * np.abs(u)) * u) / p.m_x
    out[..., 1] = (tau[..., 1] - p.m_x * u * r - (p.y_v + p.d_v * np.abs(v)) * v) / p.m_y
    out[..., 2] = (tau[..., 2] + (p.m_x - p.m_y) * u * v - (p.n_r + p.d_r * np.abs(r)) * r) / p.m_psi
    return out


class LinearESO:
    """Linear ESO of the three velocity channels.

    Parameters
    ----------
    params : AUVParams
    bandwidth : float
        ω_o (rad/s), positive.
    substeps : int
        RK4 steps per sampling interval.

    Attributes
    ----------
    z1 : ndarray, shape (3,)
        Velocity estimate.
    z2 : ndarray, shape (3,)
        Disturbance estimate in acceleration units, ``M⁻¹ d̂``.
    """

    def __init__(self, params: AUVParams, bandwidth: float = 3.0, substeps: int = 10) -> None:
        if not (np.isfinite(bandwidth) and bandwidth > 0.0):
            raise ValueError(f"bandwidth must be positive and finite, got {bandwidth!r}")
        if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        self.params = params
        self.bandwidth = float(bandwidth)
        self.beta1 = 2.0 * self.bandwidth
        self.beta2 = self.bandwidth**2
        self.substeps = int(substeps)
        self._mass = params.mass_matrix_diag
        self.z1 = np.zeros(3)
        self.z2 = np.zeros(3)

    def reset(self, nu0: np.ndarray, d0: np.ndarray | None = None) -> None:
        """Start from ``z1 = ν0`` and ``d̂ = d0`` (zero by default)."""
        self.z1 = np.array(nu0, dtype=float)
        self.z2 = np.zeros(3) if d0 is None else np.asarray(d0, dtype=float) / self._mass

    @property
    def estimate(self) -> np.ndarray:
        """The disturbance estimate ``d̂ = M z2`` (N, N, N m), shape (3,)."""
        return self._mass * self.z2

    def _rhs(self, z1: np.ndarray, z2: np.ndarray, nu: np.ndarray, tau: np.ndarray):
        e = z1 - nu
        return body_acceleration(nu, tau, self.params) + z2 - self.beta1 * e, -self.beta2 * e

    def update(self, nu_prev: np.ndarray, tau_prev: np.ndarray, nu_now: np.ndarray, dt: float) -> None:
        """Integrate over one interval of length ``dt`` (see the module docstring)."""
        h = dt / self.substeps
        z1, z2 = self.z1, self.z2
        dnu = nu_now - nu_prev
        for j in range(self.substeps):
            a = j / self.substeps
            nu0 = nu_prev + a * dnu
            nu_h = nu_prev + (a + 0.5 / self.substeps) * dnu
            nu1 = nu_prev + (a + 1.0 / self.substeps) * dnu
            k1a, k1b = self._rhs(z1, z2, nu0, tau_prev)
            k2a, k2b = self._rhs(z1 + 0.5 * h * k1a, z2 + 0.5 * h * k1b, nu_h, tau_prev)
            k3a, k3b = self._rhs(z1 + 0.5 * h * k2a, z2 + 0.5 * h * k2b, nu_h, tau_prev)
            k4a, k4b = self._rhs(z1 + h * k3a, z2 + h * k3b, nu1, tau_prev)
            z1 = z1 + (h / 6.0) * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
            z2 = z2 + (h / 6.0) * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
        self.z1, self.z2 = z1, z2
