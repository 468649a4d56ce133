"""Closed-loop performance metrics of a simulation, one function per metric.

Every function takes plain arrays (no controller, no simulation object), so
each can be checked on synthetic data with a known answer. :func:`summarize`
gathers them into the flat dictionary that :meth:`SimResult.metrics
<sqp_tube.simulation.SimResult.metrics>` returns and ``metrics.json`` holds.

Conventions: ``times`` are the sampling instants (s); an error state is
``X̃_e = [x_e, y_e, ψ_e, u_e, v_e, r_e]`` (design §3); latency inputs are seconds
and outputs milliseconds; a metric that does not apply (e.g. tube containment
for a controller without a tube) is ``None``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from sqp_tube.health import DEGRADED_SHARE, is_degraded
from sqp_tube.model import thrust_offset
from sqp_tube.params import AUVParams
from sqp_tube.paths import Reference

__all__ = [
    "TRACKED_AXES",
    "THRUST_AXES",
    "LATENCY_FIELDS",
    "LATENCY_LABELS",
    "rms",
    "max_abs",
    "tracking_errors",
    "thrust_peaks",
    "weighted_norm",
    "tube_containment",
    "terminal_entry",
    "applied_error_input",
    "closed_loop_cost",
    "latency_percentiles",
    "percentiles_ms",
    "deadline_misses",
    "largest_slack",
    "status_counts",
    "summarize",
]

#: Error-state components whose tracking errors are reported (indices 0, 1, 2 of X̃_e).
TRACKED_AXES = ("x_e", "y_e", "psi_e")
#: Thrust components ``τ = [F_u, F_v, F_r]``.
THRUST_AXES = ("F_u", "F_v", "F_r")
#: Step-record timing fields whose percentiles are reported.
LATENCY_FIELDS = ("total_s", "thrust_s", "preparation_s", "feedback_s", "p1_qp_wall_s", "p2_qp_wall_s")
#: How the reports and figures name those fields (the field's name without ``_s`` otherwise).
LATENCY_LABELS = {"thrust_s": "call → thrust"}
#: Percentiles reported by :func:`latency_percentiles`: key -> percentile.
LATENCY_PERCENTILES = {"median": 50.0, "p90": 90.0, "p99": 99.0, "p99.9": 99.9, "max": 100.0}


def _none_if_nan(v: float) -> float | None:
    return None if not np.isfinite(v) else float(v)


# ---------------------------------------------------------------------- tracking
def rms(signal: ArrayLike) -> np.ndarray:
    """Root mean square over the first axis: ``sqrt(mean(s², axis=0))``.

    Parameters
    ----------
    signal : array_like, shape (n, ...)
        Samples along the first axis.

    Examples
    --------
    >>> rms([[3.0], [-3.0], [3.0]]).tolist()
    [3.0]
    """
    s = np.asarray(signal, dtype=float)
    if s.shape[0] == 0:
        return np.full(s.shape[1:], np.nan)
    return np.sqrt(np.mean(s * s, axis=0))


def max_abs(signal: ArrayLike) -> np.ndarray:
    """Largest absolute value over the first axis (NaN for an empty signal).

    Parameters
    ----------
    signal : array_like, shape (n, ...)
        Samples along the first axis.
    """
    s = np.asarray(signal, dtype=float)
    if s.shape[0] == 0:
        return np.full(s.shape[1:], np.nan)
    return np.max(np.abs(s), axis=0)


def tracking_errors(times: ArrayLike, error_states: ArrayLike, after: float = 2.0) -> dict[str, float]:
    """RMS and largest ``|·|`` of ``x_e``, ``y_e``, ``ψ_e``, overall and from ``t ≥ after``.

    Parameters
    ----------
    times : array_like, shape (n,)
        Instants of the error states (s).
    error_states : array_like, shape (n, 6)
        ``X̃_e`` at those instants.
    after : float
        Start (s) of the "after" window, i.e. after the approach stage (the paper's
        2 s); instants ``t ≥ after − 1e-9`` count.

    Returns
    -------
    dict
        ``rms_x_e``, ``max_abs_x_e`` (and y_e, psi_e), then the same with the suffix
        ``_after_<after>s`` (e.g. ``rms_x_e_after_2s``); values in m and rad.
    """
    t = np.asarray(times, dtype=float)
    X = np.asarray(error_states, dtype=float)[:, :3]
    if t.shape[0] != X.shape[0]:
        raise ValueError(f"times ({t.shape[0]}) and error_states ({X.shape[0]}) differ in length")
    late = X[t >= after - 1e-9]
    out: dict[str, float] = {}
    suffix = f"_after_{after:g}s"
    for window, data in (("", X), (suffix, late)):
        r, m = rms(data), max_abs(data)
        for i, axis in enumerate(TRACKED_AXES):
            out[f"rms_{axis}{window}"] = _none_if_nan(r[i])
        for i, axis in enumerate(TRACKED_AXES):
            out[f"max_abs_{axis}{window}"] = _none_if_nan(m[i])
    return out


# ------------------------------------------------------------------------ thrust
def thrust_peaks(
    thrust: ArrayLike, tau_min: ArrayLike, tau_max: ArrayLike, rtol: float = 1e-9
) -> dict[str, float | bool]:
    """Largest ``|F|`` per axis and whether every thrust lies in ``[F_min, F_max]``.

    Parameters
    ----------
    thrust : array_like, shape (n, 3)
        Applied thrust ``[F_u, F_v, F_r]`` (N, N, N m).
    tau_min, tau_max : array_like, shape (3,)
        Actuator limits.
    rtol : float
        Tolerance relative to ``max(|limit|, 1)`` (rounding only).

    Returns
    -------
    dict
        ``max_abs_F_u``, ``max_abs_F_v``, ``max_abs_F_r`` and ``thrust_within_limits``.
    """
    F = np.asarray(thrust, dtype=float).reshape(-1, 3)
    lo, hi = np.asarray(tau_min, dtype=float), np.asarray(tau_max, dtype=float)
    tol_lo, tol_hi = rtol * np.maximum(np.abs(lo), 1.0), rtol * np.maximum(np.abs(hi), 1.0)
    peaks = max_abs(F)
    out: dict[str, float | bool] = {f"max_abs_{a}": _none_if_nan(peaks[i]) for i, a in enumerate(THRUST_AXES)}
    out["thrust_within_limits"] = bool(np.all(np.isfinite(F)) and np.all(F >= lo - tol_lo) and np.all(F <= hi + tol_hi))
    return out


# -------------------------------------------------------------------------- tube
def weighted_norm(d: ArrayLike, W: ArrayLike | None = None) -> np.ndarray:
    """``‖d‖_W = sqrt(dᵀ W d)`` along the last axis (``W = I`` if omitted).

    Parameters
    ----------
    d : array_like, shape (..., m)
        Vectors along the last axis.
    W : array_like, shape (m, m), optional
        Positive-definite weight.
    """
    d = np.asarray(d, dtype=float)
    if W is None:
        return np.sqrt(np.sum(d * d, axis=-1))
    Wd = d @ np.asarray(W, dtype=float).T
    return np.sqrt(np.maximum(np.sum(d * Wd, axis=-1), 0.0))


def tube_containment(distances: ArrayLike, tube_sizes: ArrayLike, tol: float = 1e-9) -> dict[str, float | int | None]:
    """Share of instants with the real error state inside the tube (design §9.2).

    Holds at instant ``k`` when ``‖X̃_e(t_k) − Z_nom(t_k)‖_Q̄ ≤ S(t_k) + tol``.

    Parameters
    ----------
    distances : array_like, shape (n,)
        ``‖X̃_e − Z_nom‖_Q̄`` at the sampling instants.
    tube_sizes : array_like, shape (n,)
        ``S(t_k)``; NaN marks a controller without a tube (then all results are None).
    tol : float, optional
        Tolerance on the tube test.

    Returns
    -------
    dict
        ``tube_containment_share`` ∈ [0, 1], ``tube_violations`` (count),
        ``tube_largest_violation`` = ``max(0, max_k (distance_k − S_k))``,
        ``tube_size_max``, ``tube_size_final``.
    """
    d = np.asarray(distances, dtype=float)
    S = np.asarray(tube_sizes, dtype=float)
    if d.shape != S.shape:
        raise ValueError(f"distances {d.shape} and tube_sizes {S.shape} differ in shape")
    keys = (
        "tube_containment_share",
        "tube_violations",
        "tube_largest_violation",
        "tube_size_max",
        "tube_size_final",
    )
    if d.size == 0 or np.all(np.isnan(S)) or np.all(np.isnan(d)):
        return dict.fromkeys(keys)
    inside = d <= S + tol
    excess = d - S
    return {
        "tube_containment_share": float(np.mean(inside)),
        "tube_violations": int(np.sum(~inside)),
        "tube_largest_violation": float(max(0.0, np.nanmax(excess))),
        "tube_size_max": float(np.nanmax(S)),
        "tube_size_final": float(S[-1]),
    }


def terminal_entry(times: ArrayLike, nominal_states: ArrayLike, sigma: float) -> dict[str, float | None]:
    """When the nominal state enters the terminal set ``‖Z_nom‖ ≤ σ`` (paper Figs. 5, 9).

    Parameters
    ----------
    times : array_like, shape (n,)
        Sampling instants (s).
    nominal_states : array_like, shape (n, 6)
        ``Z_nom(t_k)`` (NaN for a controller without a nominal system).
    sigma : float
        Terminal-set radius σ.

    Returns
    -------
    dict
        ``terminal_first_entry_s``: first instant inside (None if never);
        ``terminal_stays_after_s``: first instant from which it stays inside up to
        the end of the run (None if the last instant is outside, or no nominal).
    """
    t = np.asarray(times, dtype=float)
    Z = np.asarray(nominal_states, dtype=float)
    empty = {"terminal_first_entry_s": None, "terminal_stays_after_s": None}
    if t.size == 0 or np.all(np.isnan(Z)):
        return empty
    inside = weighted_norm(Z) <= sigma
    if not np.any(inside):
        return empty
    first = float(t[int(np.argmax(inside))])
    if not inside[-1]:
        return {"terminal_first_entry_s": first, "terminal_stays_after_s": None}
    outside = np.flatnonzero(~inside)
    stays = float(t[0] if outside.size == 0 else t[outside[-1] + 1])
    return {"terminal_first_entry_s": first, "terminal_stays_after_s": stays}


# -------------------------------------------------------------------------- cost
def applied_error_input(
    error_states: ArrayLike, thrust: ArrayLike, reference: Reference, params: AUVParams
) -> np.ndarray:
    """The error input the applied thrust amounts to, ``U_k = M⁻¹ (τ_k − F0(X̃_k, t_k))``.

    Parameters
    ----------
    error_states : array_like, shape (n, 6)
        ``X̃_e(t_k)``.
    thrust : array_like, shape (n, 3)
        ``τ_k``.
    reference : Reference
        The reference at the ``t_k`` (fields of shape (n,)).
    params : AUVParams

    Returns
    -------
    ndarray, shape (n, 3)
    """
    X = np.asarray(error_states, dtype=float)
    F = np.asarray(thrust, dtype=float)
    return (F - thrust_offset(X, reference, params)) / params.mass_matrix_diag


def closed_loop_cost(error_states: ArrayLike, error_inputs: ArrayLike, Q: ArrayLike, R: ArrayLike, dt: float) -> float:
    """``J = Σ_k δ (X̃_kᵀ Q X̃_k + U_kᵀ R U_k)`` over the applied steps.

    Parameters
    ----------
    error_states : array_like, shape (n, 6)
        ``X̃_k`` at the sampling instants of the n applied inputs.
    error_inputs : array_like, shape (n, 3)
        ``U_k`` (see :func:`applied_error_input`).
    Q, R : array_like, (6, 6), (3, 3)
        Weights (the controller's stage weights).
    dt : float
        δ (s).
    """
    X = np.asarray(error_states, dtype=float)
    U = np.asarray(error_inputs, dtype=float)
    if X.shape[0] != U.shape[0]:
        raise ValueError(f"error_states ({X.shape[0]}) and error_inputs ({U.shape[0]}) differ in length")
    sx = np.einsum("ki,ij,kj->k", X, np.asarray(Q, dtype=float), X)
    su = np.einsum("ki,ij,kj->k", U, np.asarray(R, dtype=float), U)
    return float(dt * np.sum(sx + su))


# ----------------------------------------------------------------------- latency
def latency_percentiles(seconds: ArrayLike, skip_first: int = 1) -> dict[str, float | int | None]:
    """Percentiles (median, p90, p99, p99.9, max) of a step timing, in milliseconds.

    The first ``skip_first`` steps are excluded: the first step builds the cold
    start (first linearisation, solver factorisation) and is not representative
    of the real-time loop. ``n`` is the number of steps used, ``excluded_first``
    the number left out.

    Parameters
    ----------
    seconds : array_like, shape (n,)
        A timing per step (s).
    skip_first : int, optional
        Steps left out at the start.
    """
    out = percentiles_ms(np.asarray(seconds, dtype=float)[skip_first:])
    del out["mean"]
    out["excluded_first"] = int(skip_first)
    return out


def percentiles_ms(seconds: ArrayLike) -> dict[str, float | int | None]:
    """Median, p90, p99, p99.9, max and mean of a timing in ms (its finite values), and
    the sample size ``n``; None for each statistic of an empty sample.

    Parameters
    ----------
    seconds : array_like
        Durations (s).

    >>> percentiles_ms([1e-3, 2e-3, 3e-3])["median"]
    2.0
    """
    s = np.asarray(seconds, dtype=float)
    s = s[np.isfinite(s)]
    out: dict[str, float | int | None] = {}
    for key, q in LATENCY_PERCENTILES.items():
        out[key] = float(np.percentile(s, q) * 1e3) if s.size else None
    out["mean"] = float(np.mean(s) * 1e3) if s.size else None
    out["n"] = int(s.size)
    return out


def deadline_misses(seconds: ArrayLike, deadline: float, skip_first: int = 1) -> int:
    """Number of steps whose time exceeds ``deadline`` (s), the first ``skip_first``
    (cold start) excluded. For the total step time the deadline is δ.

    Parameters
    ----------
    seconds : array_like, shape (n,)
        A timing per step (s).
    deadline : float
        The deadline (s).
    skip_first : int, optional
        Steps left out at the start.
    """
    s = np.asarray(seconds, dtype=float)[skip_first:]
    return int(np.sum(s > deadline))


# ------------------------------------------------------------------ slack, status
def largest_slack(max_slack: ArrayLike, max_slack_excl0: ArrayLike) -> dict[str, float | None]:
    """Largest soft-constraint slack over the run: all stages, and stages k ≥ 1 only
    (the k = 0 tube/set slack is fixed by the measurement, not chosen).

    Parameters
    ----------
    max_slack : array_like, shape (n,)
        ``StepRecord.max_slack`` per step (all stages).
    max_slack_excl0 : array_like, shape (n,)
        ``StepRecord.max_slack_excl0`` per step (stages k ≥ 1).
    """
    a, b = np.asarray(max_slack, dtype=float), np.asarray(max_slack_excl0, dtype=float)
    return {
        "max_slack": float(np.max(a)) if a.size else None,
        "max_slack_excl0": float(np.max(b)) if b.size else None,
    }


def status_counts(statuses: Sequence[str]) -> dict[str, int]:
    """How often each QP status occurred (empty statuses, i.e. no such QP, are skipped).

    Parameters
    ----------
    statuses : sequence of str
        One QP status per step (``StepRecord.p1_status`` or ``p2_status``).
    """
    return dict(Counter(str(s) for s in statuses if str(s)))


# --------------------------------------------------------------------- summarize
def summarize(
    *,
    times: ArrayLike,
    error_states: ArrayLike,
    thrust: ArrayLike,
    error_inputs: ArrayLike,
    nominal_states: ArrayLike,
    tube_sizes: ArrayLike,
    tube_distances: ArrayLike,
    columns: Mapping[str, np.ndarray],
    tau_min: ArrayLike,
    tau_max: ArrayLike,
    Q: ArrayLike,
    R: ArrayLike,
    sigma: float,
    dt: float,
    approach_time: float = 2.0,
) -> dict:
    """All metrics of one run as one flat dictionary (JSON-ready).

    Parameters
    ----------
    times : array_like, shape (n + 1,)
        The sampling instants ``t_k = kδ``, k = 0 … n (the last is the final state).
    error_states : array_like, shape (n + 1, 6)
        ``X̃_e(t_k)``.
    thrust, error_inputs : array_like, shape (n, 3)
        Applied ``τ_k`` and ``U_k``.
    nominal_states : array_like, shape (n, 6)
        ``Z_nom(t_k)`` (NaN without a nominal system).
    tube_sizes, tube_distances : array_like, shape (n,)
        ``S(t_k)`` (NaN without a tube) and ``‖X̃_e − Z_nom‖_Q̄``.
    columns : mapping
        Step-record columns (``fallback``, ``saturated``, ``max_slack``,
        ``max_slack_excl0``, ``p1_status``, ``p2_status`` and the timings).
    tau_min, tau_max, Q, R, sigma, dt
        Limits, cost weights, terminal radius σ and δ.
    approach_time : float
        End of the approach stage (s) for the "after" tracking errors.
    """
    t = np.asarray(times, dtype=float)
    X = np.asarray(error_states, dtype=float)
    n = np.asarray(thrust).shape[0]
    out: dict = {"steps": int(n)}
    out.update(tracking_errors(t, X, after=approach_time))
    out.update(thrust_peaks(thrust, tau_min, tau_max))
    out.update(tube_containment(tube_distances, tube_sizes))
    out.update(terminal_entry(t[:n], nominal_states, sigma))
    out["closed_loop_cost"] = closed_loop_cost(X[:n], error_inputs, Q, R, dt)
    out["fallbacks"] = int(np.sum(np.asarray(columns.get("fallback", []), dtype=bool)))
    # a run that fell back on more than DEGRADED_SHARE of its steps did not run its control
    # law: its containment and errors are not the controller's (sqp_tube.health)
    out["fallback_share"] = out["fallbacks"] / n if n else 0.0
    out["degraded"] = is_degraded(out["fallback_share"], DEGRADED_SHARE)
    # Problem 1 solves that failed and were solved again by the cold start's solver
    out["p1_rescues"] = int(np.sum(np.asarray(columns.get("p1_rescued", []), dtype=bool)))
    out["p2_rescues"] = int(np.sum(np.asarray(columns.get("p2_rescued", []), dtype=bool)))
    out["p1_handovers"] = int(np.sum(np.asarray(columns.get("p1_handed_over", []), dtype=bool)))
    # Problem 1 plans solved ahead by initialize() and taken up by the steps
    out["p1_ahead"] = int(np.sum(np.asarray(columns.get("p1_ahead", []), dtype=bool)))
    # Problem 1's QPs solved by the Riccati recursion and active set, without the back-end
    out["p1_lq"] = int(np.sum(np.asarray(columns.get("p1_lq", []), dtype=bool)))
    out["p2_lq"] = int(np.sum(np.asarray(columns.get("p2_lq", []), dtype=bool)))
    # … and those solved by the compiled interior points (exact cones), without it too
    out["p1_ipm"] = int(np.sum(np.asarray(columns.get("p1_ipm", []), dtype=bool)))
    out["p2_ipm"] = int(np.sum(np.asarray(columns.get("p2_ipm", []), dtype=bool)))
    # Problem 1 left the budget to Problem 2 (no QP, its shifted plan; not fallbacks)
    out["p1_yields"] = int(np.sum(np.asarray(columns.get("p1_yielded", []), dtype=bool)))
    out["p2_handovers"] = int(np.sum(np.asarray(columns.get("p2_handed_over", []), dtype=bool)))
    out["tube_resizes"] = int(np.sum(np.asarray(columns.get("tube_resized", []), dtype=bool)))
    out["saturated_steps"] = int(np.sum(np.asarray(columns.get("saturated", []), dtype=bool)))
    out.update(largest_slack(columns.get("max_slack", []), columns.get("max_slack_excl0", [])))
    out["p1_status_counts"] = status_counts(columns.get("p1_status", []))
    out["p2_status_counts"] = status_counts(columns.get("p2_status", []))
    if "total_s" in columns:
        out["deadline_misses"] = deadline_misses(columns["total_s"], dt)
    for name in LATENCY_FIELDS:
        if name in columns:
            out[f"latency_{name[:-2]}_ms"] = latency_percentiles(columns[name])
    return out
