"""The simulated vehicle: the disturbed AUV model integrated by fixed-step RK4 (design §1).

The plant integrates :func:`sqp_tube.model.vehicle_rhs` in inertial coordinates
over one sampling interval with the thrust held (zero-order hold) and the
disturbance ``ω(t, x)`` evaluated inside every right-hand-side evaluation.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from sqp_tube.disturbances import Disturbance
from sqp_tube.model import check_state, vehicle_rhs
from sqp_tube.params import AUVParams

__all__ = ["Plant"]


class Plant:
    """The disturbed vehicle ``ẋ = f(x, τ, ω(t, x))``, stepped by fixed-step RK4.

    Over an interval ``[t, t + dt]`` the thrust ``τ`` is constant and the
    interval is split into ``substeps`` RK4 steps of ``h = dt / substeps``.
    Substep ``j`` starts at ``s_j = t + j h`` from ``x_j`` and evaluates

        k1 = f(x_j, τ, ω(s_j, x_j))
        k2 = f(x_j + h/2 k1, τ, ω(s_j + h/2, x_j + h/2 k1))
        k3 = f(x_j + h/2 k2, τ, ω(s_j + h/2, x_j + h/2 k2))
        k4 = f(x_j + h k3, τ, ω(s_j + h, x_j + h k3))
        x_{j+1} = x_j + h/6 (k1 + 2 k2 + 2 k3 + k4)

    i.e. the disturbance is called at every RK4 stage, with that stage's time
    and state (``4 · substeps`` calls per interval), so a state-dependent
    disturbance is integrated to the same fourth order as the vehicle. The
    heading ``ψ`` is integrated as is, never wrapped.

    Parameters
    ----------
    params : AUVParams, optional
        Vehicle parameters (Falcon defaults).
    disturbance : Disturbance, optional
        Additive disturbance; none if omitted.
    substeps : int
        RK4 steps per interval, ≥ 1 (default 10, design §1).
    """

    def __init__(
        self,
        params: AUVParams | None = None,
        disturbance: Disturbance | None = None,
        substeps: int = 10,
    ):
        if params is None:
            params = AUVParams()
        if not isinstance(params, AUVParams):
            raise TypeError(f"params must be an AUVParams, got {type(params).__name__}")
        if disturbance is not None and not isinstance(disturbance, Disturbance):
            raise TypeError(
                f"disturbance must be a sqp_tube.disturbances.Disturbance or None, got "
                f"{type(disturbance).__name__} (wrap a function in disturbances.FromCallable)"
            )
        if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.params = params
        self.disturbance = disturbance
        self.substeps = int(substeps)

    def disturbance_at(self, t: float, x: ArrayLike) -> np.ndarray:
        """``ω(t, x)`` (N, N, N m), shape (3,); zeros without a disturbance.

        Parameters
        ----------
        t : float
            Time (s).
        x : array_like, shape (6,)
            Vehicle state.
        """
        if self.disturbance is None:
            return np.zeros(3)
        return self.disturbance(t, np.asarray(x, dtype=float))

    def rhs(self, t: float, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``ẋ = f(x, τ, ω(t, x))``, shape (6,) (no input checks: the hot path).

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray, shape (6,)
            Vehicle state.
        tau : ndarray, shape (3,)
            Thrust.
        """
        omega = None if self.disturbance is None else self.disturbance(t, x)
        return vehicle_rhs(x, tau, omega, self.params)

    def step(self, x: ArrayLike, tau: ArrayLike, t: float, dt: float) -> np.ndarray:
        """Integrate one interval ``[t, t + dt]`` with the thrust ``tau`` held.

        Parameters
        ----------
        x : array_like, shape (6,)
            Vehicle state ``[x, y, ψ, u, v, r]`` at ``t``.
        tau : array_like, shape (3,)
            Thrust ``[F_u, F_v, F_r]`` (not saturated here).
        t : float
            Start time (s), finite.
        dt : float
            Interval length (s), positive.

        Returns
        -------
        ndarray, shape (6,)
            The state at ``t + dt`` (a new array; ``x`` is not modified).

        Raises
        ------
        ValueError
            If ``x`` or ``tau`` has the wrong shape or is not finite, ``t`` is not
            finite or ``dt`` is not positive and finite.
        """
        x = check_state(x, "x")
        tau = check_state(tau, "tau", size=3)
        if x.shape != (6,):
            raise ValueError(f"x must have shape (6,), got shape {x.shape}")
        if tau.shape != (3,):
            raise ValueError(f"tau must have shape (3,), got shape {tau.shape}")
        t, dt = float(t), float(dt)
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t}")
        if not math.isfinite(dt) or dt <= 0.0:
            raise ValueError(f"dt must be positive and finite, got {dt}")
        h = dt / self.substeps
        hh = 0.5 * h
        f = self.rhs
        y = x.copy()
        for j in range(self.substeps):
            s = t + j * h
            k1 = f(s, y, tau)
            k2 = f(s + hh, y + hh * k1, tau)
            k3 = f(s + hh, y + hh * k2, tau)
            k4 = f(s + h, y + h * k3, tau)
            y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return y
