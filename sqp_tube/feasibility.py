"""Configurations that cannot work, refused at construction (design §10).

Each check raises a ``ValueError`` naming the field and the limit; :class:`sqp_tube.TubeMPC`
runs them before its first step, over the time span of the run (its ``duration``):

* :func:`check_sampling_interval` — δ against the fastest mode of the vehicle along the
  path. The controller holds a thrust for δ and predicts one stage of δ with one RK4
  step (design §7). The vehicle's damping makes ``∂f/∂x`` stiff: along the paper's
  sinusoid its eigenvalue of largest magnitude is |λ| = 6.2 s⁻¹ (the heading rate's
  quadratic damping). RK4 is stable on the negative real axis for ``|λ| δ ≤ 2.785``; beyond
  that the predicted motion over one interval has no relation to the vehicle's and the
  QPs of the next steps are infeasible: with δ = 1 s (|λ| δ = 6.2) the paper's run fell
  back on every step. Limit: ``δ ≤ 2.785 / max_t |λ(t)|`` (0.447 s for the paper's path).
* :func:`check_disturbance_margin` — ω̄ against the thrust the path leaves: on the path,
  a disturbance at its bound needs ``F0(0, t) ± ω̄`` inside ``[F_min, F_max]``. The
  margin the tube MPC's design guarantees for any nominal thrust is ``(1 − α) F_max``;
  it is sufficient, not necessary (the paper's ω̄2 exceeds it in sway, 700 > 400 N, and
  the run needs no fallback), so the refusal uses the necessary bound
  ``ω̄_i ≤ min_t min(F_max,i − F0_i(t), F0_i(t) − F_min,i)``.
* :func:`check_time_limit` — ``qp_time_limit`` against one solve of Problem 1's first QP
  (from the local controller's roll-out, the QP the first step starts with) on the chosen
  back-end, measured at construction (0.44 ms on Clarabel, 0.14 ms on OSQP for the paper's
  scenario, against the default limit of 50 ms): a limit shorter than that makes the
  solves ``time_limit`` fallbacks.
"""

from __future__ import annotations

import time

import numpy as np

from sqp_tube.model import thrust_offset, vehicle_jacobians, vehicle_state
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path

__all__ = ["RK4_REAL_STABILITY", "DEFAULT_DURATION", "check_duration", "check_feedforward", "check_disturbance_margin",
           "check_sampling_interval", "check_time_limit",
           "fastest_mode"]

#: RK4's stability interval on the negative real axis: ``|λ δ| ≤ 2.785``.
RK4_REAL_STABILITY = 2.785


def _times(duration: float, n: int | None = None) -> np.ndarray:
    return np.linspace(0.0, duration, n or max(2, int(round(10 * duration)) + 1))


def fastest_mode(path: Path, params: AUVParams, duration: float) -> tuple[float, float]:
    """``(max |λ|, t)``: the eigenvalue of ``∂f/∂x`` of largest magnitude on the reference
    over ``[0, duration]`` (the vehicle exactly on the path), and where it occurs."""
    t = _times(duration)
    x = vehicle_state(np.zeros((t.size, 6)), path.reference(t))
    A, _ = vehicle_jacobians(x, params)
    lam = np.array([np.max(np.abs(np.linalg.eigvals(a))) for a in A])
    k = int(np.argmax(lam))
    return float(lam[k]), float(t[k])


def check_sampling_interval(path: Path, params: AUVParams, dt: float, duration: float, owner: str) -> None:
    """Refuse ``dt`` above ``2.785 / max |λ|`` (module docstring), naming ``{owner}.dt``."""
    lam, t = fastest_mode(path, params, duration)
    limit = RK4_REAL_STABILITY / lam
    if dt > limit:
        raise ValueError(
            f"{owner}.dt = {dt:g} s is too long for the model: the vehicle's fastest mode on this path "
            f"(|λ| = {lam:.3g} 1/s at t = {t:.3g} s) needs dt ≤ {RK4_REAL_STABILITY}/|λ| = {limit:.3g} s "
            "(one RK4 step per interval is unstable beyond it)"
        )


def check_disturbance_margin(path: Path, params: AUVParams, omega_bar: np.ndarray, duration: float,
                             owner: str) -> None:
    """Refuse a disturbance bound larger than the thrust the path's feed-forward leaves
    (module docstring), naming ``{owner}.omega_bar`` and the limit."""
    t = _times(duration)
    F0 = thrust_offset(np.zeros((t.size, 6)), path.reference(t), params)
    room = np.minimum(params.tau_max - F0, F0 - params.tau_min).min(axis=0)
    bad = np.flatnonzero(np.asarray(omega_bar) > room)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{owner}.omega_bar[{i}] = {omega_bar[i]:g} exceeds what the thrust limits leave beyond the path's "
            f"own feed-forward thrust on axis {'uvr'[i]}: at most {room[i]:.4g} over [0, {duration:g}] s "
            "(no thrust can reject a disturbance at that bound)"
        )


def check_time_limit(problem, start: np.ndarray, time_limit: float, backend: str, owner: str) -> float:
    """Time the first QP of ``problem`` (set up, its back-end built without a time limit)
    from the primal guess ``start``, twice (the shorter counts); refuse ``time_limit`` below
    it. Returns the measured time (s)."""
    best = np.inf
    for _ in range(2):
        problem.ws.warm_start(start, None)
        t0 = time.perf_counter_ns()
        info = problem.ws.solve()
        best = min(best, (time.perf_counter_ns() - t0) * 1e-9)
    if info.usable and time_limit < best:
        raise ValueError(
            f"{owner}.qp_time_limit = {time_limit:g} s is shorter than one solve of the controller's first QP "
            f"on {backend} ({best * 1e3:.3g} ms, measured at construction): every solve would stop at the limit"
        )
    return float(best)


#: Time span (s) over which the constructor checks the path when no ``duration`` is given.
DEFAULT_DURATION = 60.0


def check_duration(duration) -> float:
    """``duration`` (None: :data:`DEFAULT_DURATION`) as a positive finite float; a
    ValueError naming ``duration`` otherwise.

    Parameters
    ----------
    duration : float or None
        Time span of the run (s).
    """
    if duration is None:
        return DEFAULT_DURATION
    if isinstance(duration, bool) or not isinstance(duration, int | float | np.integer | np.floating):
        raise ValueError(f"duration must be a number of seconds or None, got {duration!r}")
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be positive and finite, got {duration!r}")
    return float(duration)


def check_feedforward(
    path: Path, params: AUVParams, alpha: float, horizon: float = DEFAULT_DURATION, n: int | None = None
) -> None:
    """Reject thrust limits that cannot hold the path's own feed-forward thrust.

    ``F0(0, t)`` is the thrust that keeps a vehicle exactly on the reference;
    if it leaves ``α [F_min, F_max]`` somewhere in ``[0, horizon]`` (``n`` instants,
    default every 0.1 s), Problem 1 cannot track the path. A path that cannot be
    evaluated there is a ValueError naming the first time it fails.
    """
    times = np.linspace(0.0, horizon, n or max(2, int(round(10 * horizon)) + 1))
    try:
        ref = path.reference(times)
    except ValueError as exc:
        bad = next((float(ti) for ti in times if not _evaluates(path, ti)), float(times[-1]))
        raise ValueError(
            f"the path cannot be evaluated at t = {bad:.6g} s (checked over [0, {horizon:g}] s; pass "
            f"duration= for a shorter run): {exc}"
        ) from exc
    F = thrust_offset(np.zeros((times.size, 6)), ref, params)
    lo, hi = alpha * params.tau_min, alpha * params.tau_max
    bad = (F < lo) | (F > hi)
    if np.any(bad):
        k, axis = np.argwhere(bad)[0]
        raise ValueError(
            f"thrust limits cannot hold the path's own feed-forward thrust: "
            f"F0[{'uvr'[axis]}] = {F[k, axis]:.1f} at t = {times[k]:.2f} s is outside "
            f"alpha*[F_min, F_max] = [{lo[axis]:.1f}, {hi[axis]:.1f}] (alpha = {alpha})"
        )


def _evaluates(path: Path, t: float) -> bool:
    try:
        path.reference(np.array([t]))
    except ValueError:
        return False
    return True
