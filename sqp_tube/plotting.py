"""Figures of the paper's §V (Figs. 3–10), of the step latency and of the path, from a
:class:`SimResult` or from a controller's :class:`~sqp_tube.records.History` (your own
loop and plant: it is turned into a result by :meth:`SimResult.from_history`).

* :func:`plot_tracking_errors` — x_e, y_e, ψ_e against time, one line per run (Figs. 3, 7);
* :func:`plot_tube` — the real error state inside the tube around the nominal (Figs. 4, 8);
* :func:`plot_terminal_approach` — the nominal's approach to the terminal set (Figs. 5, 9);
* :func:`plot_thrust` — F_u, F_v, F_r with the actuator limits (Figs. 6, 10);
* :func:`plot_latency` — histogram and distribution of the step time;
* :func:`plot_tracking_errors_comparison` — Figs. 3/7 for several controllers, with a
  zoom on the arrival stage (t ≥ 2 s) where their differences are visible;
* :func:`plot_path` — the x–y plane: reference path, vehicle, nominal and the tube
  around it.

Matplotlib is optional (``pip install sqp_tube[plot]``) and imported only when a
figure is drawn. Figures are built with the object-oriented API on the Agg
canvas (no pyplot, no global backend change) and written as PNG at 130 dpi.
Each function returns the path of the file it wrote.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from sqp_tube.metrics import LATENCY_FIELDS, LATENCY_LABELS, weighted_norm
from sqp_tube.model import vehicle_state
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.records import History
from sqp_tube.simulation import SimResult

#: What the figures take: a result, or the history of a controller run in your own loop.
Run = SimResult | History

__all__ = [
    "DPI",
    "plot_tracking_errors",
    "plot_tube",
    "plot_terminal_approach",
    "plot_thrust",
    "plot_latency",
    "plot_tracking_errors_comparison",
    "plot_path",
    "tube_band_xy",
]

#: Resolution of the PNG files.
DPI = 130
#: End of the paper's approach stage (s), marked on the time plots.
APPROACH_END = 2.0

_ERROR_LABELS = (
    "$x_e$ (m)",
    "$y_e$ (m)",
    r"$\psi_e$ (rad)",
    "$u_e$ (m/s)",
    "$v_e$ (m/s)",
    "$r_e$ (rad/s)",
)
_THRUST_LABELS = ("$F_u$ (N)", "$F_v$ (N)", "$F_r$ (N m)")


def _figure(figsize: tuple[float, float]) -> Any:
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("plotting needs matplotlib: install it with `pip install sqp_tube[plot]`") from exc
    fig = Figure(figsize=figsize, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: str | FilePath) -> FilePath:
    out = FilePath(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)
    return out


def _as_result(run: Run, name: str = "results") -> SimResult:
    if isinstance(run, History):
        return SimResult.from_history(run)
    if not isinstance(run, SimResult):
        raise TypeError(f"{name} must be SimResult or History objects, got {type(run).__name__}")
    return run


def _as_list(results: Run | Sequence[Run]) -> list[SimResult]:
    items = [results] if isinstance(results, SimResult | History) else list(results)
    if not items:
        raise ValueError("results must contain at least one SimResult or History")
    return [_as_result(r) for r in items]


def _labels(results: list[SimResult]) -> list[str]:
    """Legend labels: the controller name, with the back-end when it varies."""
    backends = {r.backend.split("+", 1)[0] for r in results}  # the QP solver; "+soc" may differ
    controllers = [r.controller for r in results]
    if len(backends) > 1 or len(set(controllers)) < len(controllers):
        return [r.label for r in results]
    return controllers


def _scenario_title(results: list[SimResult]) -> str:
    names = sorted({r.scenario for r in results})
    return ", ".join(names)


def _figure_legend(fig: Any, ax: Any) -> None:
    """One legend for the figure, below the panels (it never hides a curve)."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 5), fontsize=9)


def _legend_below(ax: Any, ncols: int = 2) -> None:
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncols=ncols, fontsize=8)


def _plain_log_ticks(axis: Any) -> None:
    """Tick labels ``20``, ``50``, ``0.1`` instead of ``2×10¹`` on a log axis."""
    from matplotlib.ticker import FuncFormatter

    fmt = FuncFormatter(lambda v, _pos: f"{v:g}")
    axis.set_major_formatter(fmt)
    axis.set_minor_formatter(FuncFormatter(lambda v, _pos: f"{v:g}" if f"{v:g}"[0] in "25" else ""))


def _mark_approach(ax: Any, t_end: float) -> None:
    if t_end > APPROACH_END:
        ax.axvline(APPROACH_END, color="0.5", lw=0.8, ls=":")


# ------------------------------------------------------------------ Figs. 3 and 7
def plot_tracking_errors(results: Run | Sequence[Run], path: str | FilePath) -> FilePath:
    """Tracking errors ``x_e``, ``y_e``, ``ψ_e`` against time, one line per run
    (paper Figs. 3 and 7). The dotted line marks the end of the approach stage (2 s).

    Parameters
    ----------
    results : SimResult or History, or a sequence of them
        The runs.
    path : path
        PNG file to write.
    """
    items = _as_list(results)
    fig = _figure((8.0, 7.0))
    axes = fig.subplots(3, 1, sharex=True)
    for r, label in zip(items, _labels(items), strict=True):
        t = r.all_times
        for i, ax in enumerate(axes):
            ax.plot(t, r.error_states[:, i], lw=1.4, label=label)
    t_end = max(r.duration for r in items)
    for i, ax in enumerate(axes):
        ax.axhline(0.0, color="k", lw=0.6)
        _mark_approach(ax, t_end)
        ax.set_ylabel(_ERROR_LABELS[i])
        ax.grid(True, alpha=0.4)
    axes[-1].set_xlabel("time $t$ (s)")
    axes[-1].set_xlim(0.0, t_end)
    _figure_legend(fig, axes[0])
    fig.suptitle(f"Tracking errors — {_scenario_title(items)}")
    return _save(fig, path)


# ------------------------------------------------------------------ Figs. 4 and 8
def _band_scale(Qbar: np.ndarray) -> float:
    """``|d_i| ≤ ‖d‖₂ ≤ ‖d‖_Q̄ / sqrt(λ_min(Q̄))``: the per-component half-width of the
    tube ``‖d‖_Q̄ ≤ S`` is ``S / sqrt(λ_min)`` (``S`` itself for ``Q̄ = I``)."""
    return 1.0 / float(np.sqrt(np.min(np.linalg.eigvalsh(Qbar))))


def plot_tube(result: Run, path: str | FilePath) -> FilePath:
    """The real error state inside the tube around the nominal (paper Figs. 4 and 8).

    Six panels show each component ``X̃_e,i(t)`` with the nominal ``Z_nom,i(t)`` and
    the band ``Z_nom,i ± S(t)`` (a bound on the component since ``|d_i| ≤ ‖d‖`` for
    ``Q̄ = I``; for another ``Q̄`` the half-width is ``S / sqrt(λ_min(Q̄))``). The
    bottom panel is the tube test itself: ``‖X̃_e − Z_nom‖_Q̄`` against ``S(t)``,
    with the instants outside the tube marked.

    Parameters
    ----------
    result : SimResult or History
        A run of a tube MPC.
    path : path
        PNG file to write.

    Raises
    ------
    ValueError
        If the run has no tube (a controller without ``S``).
    """
    result = _as_result(result, "result")
    if not result.has_tube:
        raise ValueError(f"run {result.label} on {result.scenario} has no tube to plot")
    t = result.times
    X = result.error_states[: result.n_steps]
    Z = result.nominal_states
    S = result.tube_sizes
    half = S * _band_scale(result.Qbar)
    fig = _figure((10.0, 9.5))
    grid = fig.add_gridspec(4, 2, height_ratios=(1, 1, 1, 1.2))
    for i in range(6):
        ax = fig.add_subplot(grid[i // 2, i % 2])
        ax.fill_between(
            t,
            Z[:, i] - half,
            Z[:, i] + half,
            color="tab:blue",
            alpha=0.18,
            lw=0,
            label="tube $Z_{nom,i} \\pm S$",
        )
        ax.plot(t, Z[:, i], color="tab:blue", lw=1.2, ls="--", label="nominal $Z_{nom,i}$")
        ax.plot(t, X[:, i], color="tab:red", lw=1.3, label=r"real $\tilde X_{e,i}$")
        ax.set_ylabel(_ERROR_LABELS[i])
        ax.grid(True, alpha=0.4)
        ax.set_xlim(t[0], t[-1])
        if i >= 4:
            ax.set_xlabel("time $t$ (s)")
        if i == 0:
            ax.legend(loc="upper right", fontsize=8)
    ax = fig.add_subplot(grid[3, :])
    d = weighted_norm(X - Z, result.Qbar)
    ax.fill_between(t, 0.0, S, color="tab:blue", alpha=0.18, lw=0, label="tube size $S(t)$")
    ax.plot(t, S, color="tab:blue", lw=1.2)
    ax.plot(t, d, color="tab:red", lw=1.3, label=r"$\|\tilde X_e - Z_{nom}\|_{\bar Q}$")
    out = d > S + 1e-9
    if np.any(out):
        ax.plot(t[out], d[out], "x", color="k", ms=4, label=f"outside the tube ({int(out.sum())})")
    share = 1.0 - float(np.mean(out))
    ax.set_title(f"tube containment: {100 * share:.1f} % of instants", fontsize=10)
    ax.set_xlabel("time $t$ (s)")
    ax.set_ylabel("distance to nominal (–)")
    ax.set_xlim(t[0], t[-1])
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"Real error state and tube around the nominal — {result.scenario}, {result.label}")
    return _save(fig, path)


# ------------------------------------------------------------------ Figs. 5 and 9
def plot_terminal_approach(result: Run, path: str | FilePath) -> FilePath:
    """Approach of the terminal set (paper Figs. 5 and 9).

    Left: ``‖Z_nom(t)‖`` and ``‖X̃_e(t)‖`` (log scale) against the terminal radius σ,
    with the first entry of the nominal marked. Right: the ``x_e``–``y_e`` phase
    plane with the nominal and the real trajectory and the section of the terminal
    set ``‖Z‖ ≤ σ`` (a disc of radius σ).

    Parameters
    ----------
    result : SimResult or History
        The run.
    path : path
        PNG file to write.
    """
    result = _as_result(result, "result")
    t = result.times
    X = result.error_states[: result.n_steps]
    Z = result.nominal_states
    sigma = result.sigma
    has_nominal = bool(np.any(np.isfinite(Z)))
    fig = _figure((11.0, 5.6))
    ax1, ax2 = fig.subplots(1, 2, width_ratios=(1.3, 1))
    floor = 1e-6
    if has_nominal:
        ax1.semilogy(
            t,
            np.maximum(weighted_norm(Z), floor),
            color="tab:blue",
            lw=1.4,
            label=r"nominal $\|Z_{nom}\|$",
        )
    ax1.semilogy(
        t,
        np.maximum(weighted_norm(X), floor),
        color="tab:red",
        lw=1.3,
        label=r"real $\|\tilde X_e\|$",
    )
    ax1.axhline(sigma, color="k", ls="--", lw=1.0, label=f"terminal radius $\\sigma$ = {sigma:g}")
    if has_nominal:
        inside = weighted_norm(Z) <= sigma
        if np.any(inside):
            t_in = float(t[int(np.argmax(inside))])
            ax1.axvline(t_in, color="tab:green", ls=":", lw=1.2, label=f"nominal enters at {t_in:.1f} s")
    ax1.set_xlabel("time $t$ (s)")
    ax1.set_ylabel("norm of the error state (–)")
    ax1.set_xlim(t[0], t[-1])
    ax1.grid(True, which="both", alpha=0.3)
    _legend_below(ax1)
    ax1.set_title("approach stage and arrival stage", fontsize=10)

    theta = np.linspace(0.0, 2.0 * np.pi, 200)
    ax2.fill(
        sigma * np.cos(theta),
        sigma * np.sin(theta),
        color="tab:green",
        alpha=0.15,
        label=r"terminal set $\|Z\| \leq \sigma$",
    )
    ax2.plot(sigma * np.cos(theta), sigma * np.sin(theta), color="tab:green", lw=1.0)
    ax2.plot(X[:, 0], X[:, 1], color="tab:red", lw=1.1, label="real")
    if has_nominal:
        ax2.plot(Z[:, 0], Z[:, 1], color="tab:blue", lw=1.4, ls="--", label="nominal")
    ax2.plot(X[0, 0], X[0, 1], "o", color="k", ms=5, label="start $X_e(0)$")
    ax2.set_xlabel("$x_e$ (m)")
    ax2.set_ylabel("$y_e$ (m)")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.grid(True, alpha=0.4)
    _legend_below(ax2)
    ax2.set_title("phase plane $x_e$–$y_e$", fontsize=10)
    fig.suptitle(f"Approach of the terminal set — {result.scenario}, {result.label}")
    return _save(fig, path)


# ----------------------------------------------------------------- Figs. 6 and 10
def plot_thrust(results: Run | Sequence[Run], params: AUVParams | None, path: str | FilePath) -> FilePath:
    """Applied thrust ``F_u``, ``F_v``, ``F_r`` (held over each interval) with the
    actuator limits as dashed lines (paper Figs. 6 and 10).

    Parameters
    ----------
    results : SimResult or History, or a sequence of them
        The runs.
    params : AUVParams or None
        Gives the limits; ``None`` takes them from the first result.
    path : path
        PNG file to write.
    """
    items = _as_list(results)
    lo = items[0].tau_min if params is None else params.tau_min
    hi = items[0].tau_max if params is None else params.tau_max
    fig = _figure((8.0, 7.0))
    axes = fig.subplots(3, 1, sharex=True)
    for r, label in zip(items, _labels(items), strict=True):
        # the held thrust as a staircase to the end of the last interval
        t = np.append(r.times, r.duration)
        F = np.vstack([r.thrust, r.thrust[-1:]])
        for i, ax in enumerate(axes):
            ax.step(t, F[:, i], where="post", lw=1.2, label=label)
    t_end = max(r.duration for r in items)
    for i, ax in enumerate(axes):
        ax.axhline(hi[i], color="k", ls="--", lw=1.0, label="limits" if i == 0 else None)
        ax.axhline(lo[i], color="k", ls="--", lw=1.0)
        span = hi[i] - lo[i]
        ax.set_ylim(lo[i] - 0.08 * span, hi[i] + 0.08 * span)
        ax.set_ylabel(_THRUST_LABELS[i])
        ax.grid(True, alpha=0.4)
    axes[-1].set_xlabel("time $t$ (s)")
    axes[-1].set_xlim(0.0, t_end)
    _figure_legend(fig, axes[0])
    fig.suptitle(f"Control signals — {_scenario_title(items)}")
    return _save(fig, path)


# --------------------------------------------------------------------- latency
def plot_latency(result: Run, path: str | FilePath, skip_first: int = 1) -> FilePath:
    """Step-time distribution: histogram of the total step time (left) and the
    empirical distribution of each timing field (right, log scale), against the
    sampling interval δ. The first ``skip_first`` steps (cold start) are left out.

    Parameters
    ----------
    result : SimResult or History
        The run.
    path : path
        PNG file to write.
    skip_first : int, optional
        Steps left out at the start.
    """
    result = _as_result(result, "result")
    fig = _figure((11.0, 5.2))
    ax1, ax2 = fig.subplots(1, 2)
    deadline_ms = 1e3 * result.dt
    total = 1e3 * np.asarray(result.columns["total_s"], dtype=float)[skip_first:]
    total = total[np.isfinite(total) & (total > 0)]
    if total.size:
        bins = np.geomspace(total.min() * 0.99, total.max() * 1.01, 40)
        ax1.hist(total, bins=bins, color="tab:blue", alpha=0.8)
        ax1.set_xscale("log")
        _plain_log_ticks(ax1.xaxis)
        med, p99 = np.percentile(total, [50, 99])
        ax1.axvline(med, color="tab:green", lw=1.2, label=f"median {med:.2f} ms")
        ax1.axvline(p99, color="tab:orange", lw=1.2, label=f"p99 {p99:.2f} ms")
    ax1.axvline(deadline_ms, color="k", ls="--", lw=1.0, label=f"δ = {deadline_ms:g} ms")
    ax1.set_xlabel("total step time (ms)")
    ax1.set_ylabel("number of steps")
    ax1.grid(True, which="both", alpha=0.3)
    _legend_below(ax1, ncols=3)
    ax1.set_title("histogram of the step time", fontsize=10)
    for name in LATENCY_FIELDS:
        if name not in result.columns:
            continue
        v = 1e3 * np.asarray(result.columns[name], dtype=float)[skip_first:]
        v = np.sort(v[np.isfinite(v) & (v > 0)])
        if v.size:
            label = LATENCY_LABELS.get(name, name[:-2])
            ax2.step(v, np.arange(1, v.size + 1) / v.size, where="post", lw=1.2, label=label)
    ax2.axvline(deadline_ms, color="k", ls="--", lw=1.0, label=f"δ = {deadline_ms:g} ms")
    ax2.set_xscale("log")
    _plain_log_ticks(ax2.xaxis)
    ax2.set_ylim(0.0, 1.02)
    ax2.set_xlabel("time (ms)")
    ax2.set_ylabel("fraction of steps")
    ax2.grid(True, which="both", alpha=0.3)
    _legend_below(ax2, ncols=3)
    ax2.set_title("distribution of the phase times", fontsize=10)
    fig.suptitle(
        f"Step latency — {result.scenario}, {result.label} "
        f"({total.size} steps, first {skip_first} excluded: cold start)"
    )
    return _save(fig, path)


# ------------------------------------------------------- controller comparison (Figs. 3, 7)
def plot_tracking_errors_comparison(
    results: Run | Sequence[Run], path: str | FilePath, after: float = APPROACH_END
) -> FilePath:
    """Tracking errors ``x_e``, ``y_e``, ``ψ_e`` of several controllers on one time axis
    (paper Figs. 3 and 7): the whole run on the left, the arrival stage ``t ≥ after``
    on the right with its own scale (after the approach the errors of all
    controllers are small against the initial 0.8 m and would overlap).

    Parameters
    ----------
    results : SimResult or History, or a sequence of them
        The runs.
    path : path
        PNG file to write.
    after : float, optional
        Start of the zoomed arrival stage (s).
    """
    items = _as_list(results)
    fig = _figure((11.0, 7.0))
    axes = fig.subplots(3, 2, sharex="col", width_ratios=(1.0, 1.6))
    t_end = max(r.duration for r in items)
    for r, label in zip(items, _labels(items), strict=True):
        t = r.all_times
        late = t >= after - 1e-9
        # the tube MPC drawn on top, dashed wider: MPC2's curves can lie right under it
        style = {"lw": 2.2, "ls": "--", "zorder": 5} if r.controller == "tube" else {"lw": 1.2}
        for i in range(3):
            axes[i, 0].plot(t, r.error_states[:, i], label=label, **style)
            axes[i, 1].plot(t[late], r.error_states[late, i], label=label, **style)
    for i in range(3):
        for j in range(2):
            ax = axes[i, j]
            ax.axhline(0.0, color="k", lw=0.6)
            ax.grid(True, alpha=0.4)
        _mark_approach(axes[i, 0], t_end)
        axes[i, 0].set_ylabel(_ERROR_LABELS[i])
    axes[0, 0].set_title("whole run", fontsize=10)
    axes[0, 1].set_title(f"arrival stage, $t \\geq$ {after:g} s", fontsize=10)
    axes[-1, 0].set_xlabel("time $t$ (s)")
    axes[-1, 1].set_xlabel("time $t$ (s)")
    axes[-1, 0].set_xlim(0.0, t_end)
    if t_end > after:
        axes[-1, 1].set_xlim(after, t_end)
    _figure_legend(fig, axes[0, 0])
    fig.suptitle(f"Tracking errors of the controllers — {_scenario_title(items)}")
    return _save(fig, path)


# ----------------------------------------------------------------------- x–y plane
def tube_band_xy(result: SimResult, reference: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nominal positions and the tube around them in the x–y plane.

    The position part of ``X̃_e − Z_nom`` is the vehicle's offset from the
    nominal vehicle rotated by ``ψ`` (the error coordinates rotate, they do not
    stretch), so the tube ``‖X̃_e − Z_nom‖_Q̄ ≤ S`` keeps the vehicle within
    ``r = S / sqrt(λ_min(Q̄))`` of the nominal position.

    Parameters
    ----------
    result : SimResult
        A run with a nominal and a tube.
    reference : Path
        The path the run tracked.

    Returns
    -------
    nominal_xy : ndarray, shape (n, 2)
        Positions of the nominal vehicle ``vehicle_state(Z_nom(t_k), ref(t_k))``.
    left, right : ndarray, shape (n, 2)
        The band's edges: the nominal positions moved by ``±r`` along the normal
        of the nominal trajectory.
    """
    nominal = vehicle_state(result.nominal_states, reference.reference(result.times))[:, :2]
    radius = result.tube_sizes * _band_scale(result.Qbar)
    tangent = np.gradient(nominal, axis=0)
    length = np.hypot(tangent[:, 0], tangent[:, 1])
    length[length == 0] = 1.0
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]]) / length[:, None]
    return nominal, nominal + radius[:, None] * normal, nominal - radius[:, None] * normal


def plot_path(
    results: Run | Sequence[Run], path: str | FilePath, *, reference: Path | None = None
) -> FilePath:
    """The x–y plane: the reference path, each vehicle and, for a tube MPC, the
    nominal vehicle with the tube around it (:func:`tube_band_xy`).

    Parameters
    ----------
    results : SimResult or History, or a sequence of them
        The runs (on the same path). A :class:`History` needs ``reference`` to
        place the vehicle.
    path : path
        PNG file to write.
    reference : Path, optional
        The reference path; needed for a History, and for a SimResult to draw the
        path itself and the tube (a SimResult without it shows the vehicles only).

    Raises
    ------
    ValueError
        If a History is given without ``reference``.
    """
    items = [results] if isinstance(results, SimResult | History) else list(results)
    if any(isinstance(r, History) for r in items) and reference is None:
        raise ValueError("plot_path needs reference= (the tracked Path) to place a History's vehicle")
    runs = [
        SimResult.from_history(r, reference) if isinstance(r, History) else _as_result(r) for r in items
    ]
    if not runs:
        raise ValueError("results must contain at least one SimResult or History")
    fig = _figure((8.0, 6.5))
    ax = fig.add_subplot()
    t_end = max(r.duration for r in runs)
    if reference is not None:
        ref = reference.reference(np.linspace(0.0, t_end, max(int(t_end / 0.02), 2) + 1))
        ax.plot(ref.x_m, ref.y_m, color="k", lw=1.0, ls="--", label="reference path")
    colours = ("tab:red", "tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:olive")
    for k, (r, label) in enumerate(zip(runs, _labels(runs), strict=True)):
        label = f" ({label})" if label.strip(" ()") else ""
        colour = colours[k % len(colours)]
        if reference is not None and r.has_tube and np.all(np.isfinite(r.nominal_states)):
            nominal, left, right = tube_band_xy(r, reference)
            ax.fill(
                np.concatenate([left[:, 0], right[::-1, 0]]),
                np.concatenate([left[:, 1], right[::-1, 1]]),
                color="tab:blue",
                alpha=0.15,
                lw=0,
                label=f"tube around the nominal{label}",
            )
            ax.plot(nominal[:, 0], nominal[:, 1], color="tab:blue", lw=1.0, ls=":", label=f"nominal{label}")
        ax.plot(r.states[:, 0], r.states[:, 1], color=colour, lw=1.4, label=f"vehicle{label}")
        ax.plot(r.states[0, 0], r.states[0, 1], "o", color=colour, ms=5)
    ax.set_xlabel("$x$ (m)")
    ax.set_ylabel("$y$ (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.4)
    _legend_below(ax)
    fig.suptitle(f"Path in the x–y plane — {_scenario_title(runs)}")
    return _save(fig, path)
