"""Problem 1's reach: the shortest N1 whose nominal plan ends in the terminal set (design §8, §9.2).

The tightening bounds N2 (:func:`~sqp_tube.tube.design.longest_horizon`); Problem 1
has its own condition on N1. Its terminal constraint ``‖Z_{N1}‖ ≤ σ`` is soft, so its
QPs always have a solution, but from the run's initial nominal state ``Z_nom(0)``
the set may be out of reach within ``N1 δ`` under the scaled thrust limits
``α F_min ≤ F0 + M V ≤ α F_max``. The solution then violates it (the slack carries
the rest): the nominal plan does not end in the set that Assumptions 2–3 rest on,
and the recursive feasibility of Problem 1 (feasible at t = 0, then the shifted plan
extended by the local law ``V = K Z``) has no start. On such QPs — the L1 slack
active against saturated thrust, multipliers of the order of the slack weight 1e4
— OSQP (ADMM) does not converge: on ``paper-w1`` with ``N1 = N2 = 3`` it ends at its
iteration cap or declares the QP infeasible at every step until the nominal state
has come within reach (19 of the first 20 steps), while Clarabel solves them with
a terminal slack of up to 0.64.

:func:`nominal_reach` finds the shortest N1 from a given ``Z_nom(0)``: for N1 = 1,
2, … it solves Problem 1 — the controller's own :class:`~sqp_tube.nominal.NominalProblem`,
exact cones on Clarabel, the cold start's SQP run to convergence — and takes the
first N1 whose plan lies in its sets (``max(‖Z̄_{N1}‖ − σ, max_k ‖Z̄_k‖ − ς) ≤ tol``).
Every longer N1 reaches too where the local law keeps the terminal set invariant
inside ``α 𝕍`` (the terminal checks of the design): the plan of N1 extended by one
stage of the local law is feasible for N1 + 1. For the Falcon that check fails by a
hair (the sampled growth on ‖Z‖ = σ is 1.005), so a longer N1 is not taken on trust:
:func:`check_reach` solves the N1 it is given, and
:func:`~sqp_tube.tube.horizons.accepted_horizon` confirms its N1 that way. The N1
found is that of the SQP's solution from the local-law roll-out — a local method,
so an upper bound of the true shortest N1, not a certificate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sqp_tube.config import TubeMPCConfig
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path

__all__ = ["NominalReach", "nominal_reach", "check_reach", "REACH_TOL", "REACH_ITERATIONS"]

#: A plan "lies in its sets" when it leaves them by at most this much (the QP accuracy).
REACH_TOL = 1e-6
#: SQP iterations of each solve (the cold start's homotopy takes half; it ends earlier
#: when the SQP step falls below ``sqp_tol``).
REACH_ITERATIONS = 60


@dataclass(frozen=True)
class NominalReach:
    """Where Problem 1's plan ends from ``z0``, per N1 tried.

    Attributes
    ----------
    z0 : ndarray, shape (6,)
        The nominal initial state ``Z_nom(t0)``.
    t0 : float
        The instant Problem 1 is posed at (s).
    horizon : int
        The shortest ``N1 ≤ cap`` whose plan lies in its sets; 0 if none does.
    excess : tuple of float
        ``excess[N − 1]``: ``max(‖Z̄_N‖ − σ, max_k ‖Z̄_k‖ − ς)`` of the converged plan at
        ``N1 = N``, for N = 1 … ``horizon`` (or … ``cap`` if none reaches).
    sigma, alpha, dt : float
        The terminal radius, thrust scale and sampling interval it was computed with.
    cap : int
        The longest N1 tried.
    """

    z0: np.ndarray
    t0: float
    horizon: int
    excess: tuple[float, ...]
    sigma: float
    alpha: float
    dt: float
    cap: int

    def reaches(self, n1: int) -> bool:
        """Whether ``N1 = n1`` is at least the shortest N1 that reaches (:attr:`horizon` > 0);
        that it reaches itself rests on the terminal set's invariance (module doc)."""
        return self.horizon > 0 and n1 >= self.horizon

    def excess_at(self, n1: int) -> float:
        """The plan's excess at ``N1 = n1`` (≤ :data:`REACH_TOL` for every ``n1 ≥`` :attr:`horizon`)."""
        if n1 < 1:
            raise ValueError(f"NominalReach.excess_at: n1 must be ≥ 1, got {n1!r}")
        return self.excess[min(n1, len(self.excess)) - 1]

    def reason(self, n1: int) -> str:
        """Why ``N1 = n1`` does not reach (empty if it does)."""
        if self.reaches(n1):
            return ""
        z = np.asarray(self.z0, float)
        shortest = (f"the shortest horizon that reaches it is n1 = {self.horizon}" if self.horizon
                    else f"no n1 ≤ {self.cap} reaches it")
        return (f"Problem 1 cannot reach its terminal set ‖Z‖ ≤ sigma = {self.sigma:g} within n1 = {n1} "
                f"(n1 δ = {n1 * self.dt:g} s, alpha = {self.alpha:g}) from Z_nom({self.t0:g}) = "
                f"{np.array2string(z, precision=4, separator=', ')} (‖·‖ = {np.linalg.norm(z):.4g}): "
                f"its plan leaves the set by {self.excess_at(n1):.4g}; {shortest}")

    def to_dict(self) -> dict:
        """A JSON-ready summary."""
        return {"z0": [float(v) for v in self.z0], "t0": self.t0, "shortest_n1": self.horizon,
                "excess": [float(v) for v in self.excess], "sigma": self.sigma, "alpha": self.alpha,
                "dt": self.dt, "cap": self.cap}


def _plan_excess(params: AUVParams, path: Path, config: TubeMPCConfig, z0: np.ndarray, t0: float,
                 n1: int, iterations: int) -> float:
    """Set excess of Problem 1's converged plan at ``N1 = n1`` from ``z0`` (exact cones, Clarabel)."""
    from sqp_tube.nominal import NominalProblem
    from sqp_tube.steptime import HorizonReference

    cfg = config.replace(n1=n1, n2=min(config.n2, n1), norm_mode="soc", qp_time_limit=None, step_budget=None)
    prob = NominalProblem(params, cfg, "clarabel")
    ref = HorizonReference.evaluate(path, t0, cfg.dt, n1)
    prob.setup(ref)
    # a writable copy: a read-only z0 (a scenario's frozen initial error) would compile the
    # linearisation kernel a second time, for a second argument type
    w, y = prob.prepare(ref, np.array(z0, dtype=float), True)
    info = prob.solve_cold(w, y, iterations)
    if info is None or not info.usable or prob.z is None:
        return float("inf")
    return prob.set_excess(prob.z)


def nominal_reach(params: AUVParams, path: Path, config: TubeMPCConfig, z0, *, t0: float = 0.0,
                  cap: int = 40, tol: float = REACH_TOL, iterations: int = REACH_ITERATIONS) -> NominalReach:
    """The shortest N1 ≤ ``cap`` from which Problem 1's plan reaches its terminal set (module doc).

    Parameters
    ----------
    params : AUVParams
    path : Path
    config : TubeMPCConfig
        σ, ς, α, δ, the weights and the local gain of Problem 1 (its ``n1`` is not used).
    z0 : array_like, shape (6,)
        ``Z_nom(t0)``: the error state of the run's first measurement.
    t0 : float
        The instant of ``z0`` (s).
    cap : int
        The longest N1 tried.
    tol : float
        The excess below which a plan lies in its sets.
    iterations : int
        SQP iterations of each solve.
    """
    z0 = np.asarray(z0, dtype=float).reshape(-1)
    if z0.shape != (6,) or not np.all(np.isfinite(z0)):
        raise ValueError(f"nominal_reach: z0 must be 6 finite numbers, got {z0!r}")
    if isinstance(cap, bool) or not isinstance(cap, int) or cap < 1:
        raise ValueError(f"nominal_reach: cap must be a positive integer, got {cap!r}")
    excess: list[float] = []
    horizon = 0
    for n1 in range(1, cap + 1):
        excess.append(_plan_excess(params, path, config, z0, float(t0), n1, iterations))
        if excess[-1] <= tol:
            horizon = n1
            break
    return NominalReach(z0=z0.copy(), t0=float(t0), horizon=horizon, excess=tuple(excess), sigma=config.sigma,
                        alpha=config.alpha, dt=config.dt, cap=cap)


def check_reach(config: TubeMPCConfig, params: AUVParams, path: Path, z0, *, t0: float = 0.0,
                cap: int = 40) -> float:
    """Raise ``ValueError`` if Problem 1 cannot reach its terminal set from ``z0`` within ``config.n1``.

    Returns the excess of the plan at ``config.n1`` (≤ :data:`REACH_TOL`) when it reaches:
    only ``config.n1`` is solved then. Otherwise the search runs from N1 = 1 for the
    shortest N1 that reaches, and the message names the fields (n1, sigma, alpha), the
    excess of the plan at n1 and that shortest n1.
    """
    z0 = np.asarray(z0, dtype=float).reshape(-1)
    if z0.shape != (6,) or not np.all(np.isfinite(z0)):
        raise ValueError(f"check_reach: z0 must be 6 finite numbers, got {z0!r}")
    at_n1 = _plan_excess(params, path, config, z0, float(t0), config.n1, REACH_ITERATIONS)
    if at_n1 <= REACH_TOL:
        return at_n1
    reach = nominal_reach(params, path, config, z0, t0=t0, cap=max(cap, config.n1))
    raise ValueError("TubeMPCConfig: " + reach.reason(config.n1))
