"""Figures of the benchmarks (matplotlib, optional: ``pip install sqp_tube[plot]``).

Built like :mod:`sqp_tube.plotting`: the object-oriented API on the Agg
canvas, PNG at 130 dpi; each function returns the path it wrote.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from sqp_tube.plotting import _figure, _save  # the project's figure and PNG conventions

__all__ = ["plot_latency", "plot_phases", "plot_horizon", "plot_soak", "have_matplotlib"]

#: Timing series drawn by :func:`plot_phases`, in this order.
PHASES = ("total", "preparation", "feedback", "p1", "p2", "qp", "python")


def have_matplotlib() -> bool:
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None


def _ms(v: np.ndarray) -> np.ndarray:
    v = 1e3 * np.asarray(v, dtype=float)
    return np.sort(v[np.isfinite(v) & (v > 0)])


def _cdf(ax: Any, v: np.ndarray, label: str, **kw: Any) -> None:
    if v.size:
        ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", lw=1.3, label=label, **kw)


def plot_latency(
    series: Sequence[tuple[str, Mapping[str, np.ndarray]]],
    path: FilePath,
    deadline_s: float,
    title: str,
    targets_ms: Sequence[float] = (),
) -> FilePath:
    """Histogram (left) and empirical CDF (right) of the total step time, one
    colour per run, against δ and the target lines."""
    fig = _figure((11.0, 4.8))
    ax1, ax2 = fig.subplots(1, 2)
    all_ms = np.concatenate([_ms(t["total"]) for _, t in series]) if series else np.zeros(0)
    if all_ms.size:
        bins = np.geomspace(all_ms.min() * 0.95, all_ms.max() * 1.05, 50)
        for label, t in series:
            ax1.hist(_ms(t["total"]), bins=bins, alpha=0.55, label=label)
            _cdf(ax2, _ms(t["total"]), label)
    for ax in (ax1, ax2):
        ax.axvline(1e3 * deadline_s, color="k", ls="--", lw=1.0, label=f"δ = {1e3 * deadline_s:g} ms")
        for x in targets_ms:
            ax.axvline(x, color="tab:red", ls=":", lw=1.0)
        ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_xlabel("controller step, P1 + P2 (ms)")
    ax1.set_ylabel("number of steps")
    ax2.set_ylabel("fraction of steps")
    ax2.set_ylim(0.0, 1.02)
    ax1.legend(fontsize=7, loc="upper right")
    ax2.legend(fontsize=7, loc="lower right")
    ax1.set_title("histogram (red dotted: targets)", fontsize=10)
    ax2.set_title("empirical distribution", fontsize=10)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def plot_phases(label: str, timing: Mapping[str, np.ndarray], path: FilePath, deadline_s: float) -> FilePath:
    """CDF of every phase of one run: step, preparation, feedback, P1, P2, QP, Python."""
    fig = _figure((7.5, 4.8))
    ax = fig.subplots()
    for name in PHASES:
        if name in timing:
            _cdf(ax, _ms(timing[name]), name)
    ax.axvline(1e3 * deadline_s, color="k", ls="--", lw=1.0, label=f"δ = {1e3 * deadline_s:g} ms")
    ax.set_xscale("log")
    ax.set_ylim(0.0, 1.02)
    ax.grid(True, which="both", alpha=0.3)
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("fraction of steps")
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(f"phase times — {label}", fontsize=10)
    return _save(fig, path)


def plot_horizon(rows: Sequence[Mapping[str, Any]], path: FilePath, title: str) -> FilePath:
    """Median (solid) and p99 (dashed) step time against the horizon, per back-end."""
    fig = _figure((7.5, 4.8))
    ax = fig.subplots()
    labels = sorted({r["label_backend"] for r in rows})
    for i, lab in enumerate(labels):
        pts = sorted((r for r in rows if r["label_backend"] == lab), key=lambda r: r["n1"])
        n = [r["n1"] for r in pts]
        color = f"C{i % 10}"
        ax.plot(n, [r["latency_ms"]["total"]["median"] for r in pts], "o-", color=color, label=lab)
        ax.plot(n, [r["latency_ms"]["total"]["p99"] for r in pts], "s--", color=color, alpha=0.6)
    ax.set_xlabel("horizon N1 = N2")
    ax.set_ylabel("controller step (ms)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title + " (solid: median, dashed: p99)", fontsize=10)
    return _save(fig, path)


def plot_soak(
    checkpoints: Mapping[str, np.ndarray], windows: Sequence[Mapping[str, Any]], path: FilePath, title: str
) -> FilePath:
    """Memory (RSS and traced) at the checkpoints (left) and the step-time
    percentiles per window of the run (right)."""
    fig = _figure((11.0, 4.5))
    ax1, ax2 = fig.subplots(1, 2)
    steps = np.asarray(checkpoints["step"])
    ax1.plot(steps, np.asarray(checkpoints["rss_mib"]), label="RSS (MiB)")
    traced = np.asarray(checkpoints.get("traced_mib", []))
    if traced.size and np.any(np.isfinite(traced)):
        ax1b = ax1.twinx()
        ax1b.plot(steps, traced, color="tab:orange", label="tracemalloc current (MiB)")
        ax1b.set_ylabel("traced (MiB)", color="tab:orange")
    ax1.set_xlabel("controller step")
    ax1.set_ylabel("RSS (MiB)")
    ax1.grid(True, alpha=0.3)
    ax1.set_title("memory", fontsize=10)
    mid = [0.5 * (w["start"] + w["stop"]) for w in windows]
    for key, style in (("median", "o-"), ("p99", "s--"), ("p99.9", "^:")):
        ax2.plot(mid, [w["total_ms"][key] for w in windows], style, label=key)
    ax2.set_xlabel("controller step (window centre)")
    ax2.set_ylabel("controller step (ms)")
    ax2.grid(True, alpha=0.3)
    ax2.legend(fontsize=7)
    ax2.set_title("step time per window", fontsize=10)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)
