"""Figures of a campaign: distributions over the runs, one series per controller.

* :func:`plot_rms_error` — RMS position error: box plots and empirical CDFs;
* :func:`plot_tube_containment` — share of instants inside the tube (controllers
  with a tube);
* :func:`plot_latency` — per-run median and p99 of the step time, with δ.

Matplotlib (``pip install sqp_tube[plot]``) is imported only here, with the
object-oriented API on the Agg canvas (no pyplot, no global state).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from sqp_tube.campaign.summary import RMS_METRIC, group_key
from sqp_tube.plotting import _figure, _save  # the project's figure and PNG conventions

__all__ = ["plot_rms_error", "plot_tube_containment", "plot_latency", "plot_all"]

def _series(rows: Sequence[dict], key: str) -> dict[str, np.ndarray]:
    out: dict[str, list[float]] = {}
    for r in sorted(rows, key=lambda r: int(r["run_id"])):
        if r.get("status") != "ok":
            continue
        v = r.get(key)
        out.setdefault(group_key(r), [])
        if v is not None and v != "":
            out[group_key(r)].append(float(v))
    return {k: np.array(v) for k, v in out.items()}


def _boxes(ax: Any, data: dict[str, np.ndarray]) -> None:
    labels = [k for k, v in data.items() if v.size]
    ax.boxplot([data[k] for k in labels], tick_labels=labels, showfliers=True, whis=(5, 95))
    ax.tick_params(axis="x", labelrotation=20)
    ax.grid(True, axis="y", alpha=0.3)


def plot_rms_error(rows: Sequence[dict], path: str | FilePath, metric: str = RMS_METRIC) -> FilePath:
    """Box plots (whiskers at the 5th/95th percentiles) and empirical CDFs of ``metric``."""
    data = _series(rows, metric)
    fig = _figure((10.0, 4.0))
    ax1, ax2 = fig.subplots(1, 2)
    _boxes(ax1, data)
    ax1.set_ylabel(f"{metric} (m)")
    ax1.set_title("RMS position error per run")
    for k, v in data.items():
        if v.size:
            x = np.sort(v)
            ax2.step(x, np.arange(1, x.size + 1) / x.size, where="post", label=f"{k} (n={x.size})")
    ax2.set_xlabel(f"{metric} (m)")
    ax2.set_ylabel("share of runs ≤ x")
    ax2.set_title("Empirical CDF")
    ax2.grid(True, alpha=0.3)
    ax2.legend(fontsize="small")
    return _save(fig, FilePath(path))


def plot_tube_containment(rows: Sequence[dict], path: str | FilePath) -> FilePath:
    """Histogram of the per-run tube containment share (controllers with a tube)."""
    data = {k: v for k, v in _series(rows, "tube_containment_share").items() if v.size}
    fig = _figure((6.5, 4.0))
    ax = fig.subplots()
    bins = np.linspace(0.0, 1.0, 21)
    for k, v in data.items():
        ax.hist(v, bins=bins, histtype="step", linewidth=1.5, label=f"{k} (mean {100 * v.mean():.1f} %)")
    without = sorted({group_key(r) for r in rows if r.get("status") == "ok"} - set(data))
    title = "Tube containment per run"
    if without:
        title += f"\n(no tube: {', '.join(without)})"
    ax.set_title(title, fontsize="medium")
    ax.set_xlabel("share of instants with ‖X̃_e − Z_nom‖_Q̄ ≤ S")
    ax.set_ylabel("runs")
    ax.grid(True, alpha=0.3)
    if data:
        ax.legend(fontsize="small", loc="upper left")
    return _save(fig, FilePath(path))


def plot_latency(rows: Sequence[dict], path: str | FilePath, dt: float | None = None) -> FilePath:
    """Box plots of the per-run median and p99 of the total step time (ms, log scale)."""
    fig = _figure((10.0, 4.0))
    axes = fig.subplots(1, 2, sharey=True)
    for ax, (q, title) in zip(
        axes, (("median", "median step time per run"), ("p99", "p99 step time per run")), strict=True
    ):
        _boxes(ax, _series(rows, f"latency_total_ms_{q}"))
        ax.set_yscale("log")
        ax.set_title(title)
        if dt is not None:
            ax.axhline(1e3 * dt, color="tab:red", linestyle="--", linewidth=1.0, label=f"δ = {1e3 * dt:g} ms")
            ax.legend(fontsize="small")
    axes[0].set_ylabel("step time (ms)")
    return _save(fig, FilePath(path))


def plot_all(rows: Sequence[dict], directory: str | FilePath, dt: float | None = None) -> list[FilePath]:
    """The three figures into ``directory``; returns their paths."""
    d = FilePath(directory)
    return [
        plot_rms_error(rows, d / "rms_error_distribution.png"),
        plot_tube_containment(rows, d / "tube_containment_distribution.png"),
        plot_latency(rows, d / "latency_distribution.png", dt=dt),
    ]
