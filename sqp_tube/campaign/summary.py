"""Summary statistics of a campaign, per controller (and back-end).

From the result rows (:func:`sqp_tube.campaign.run.execute`), per
``(controller, backend)``:

* runs, failed runs (``status = "error"``);
* RMS position error ``rms_position_m`` (over the run) and after the approach
  stage (``rms_position_after_2s_m``), and ``rms_psi_e``: mean and 95th percentile
  over the runs;
* constraint satisfaction: the share of runs whose every thrust lies within the
  actuator limits (true by construction — the controllers saturate — and
  reported as a check);
* tube containment: mean share of instants inside the tube, and the share of runs
  inside at every instant (``None`` for controllers without a tube);
* fallbacks: total steps and share of runs with any; runs *degraded* (fallbacks on more
  than :data:`sqp_tube.health.DEGRADED_SHARE` of their steps);
* latency of the whole step: mean of the per-run medians, 95th percentile of the
  per-run p99, largest step.

With several controllers, :func:`paired_comparison` compares each against a
reference controller on the same draws (the share of draws where the reference
has the smaller RMS error).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "RMS_METRIC",
    "group_key",
    "summarize_runs",
    "paired_comparison",
    "summary_table",
    "paired_table",
    "per_scenario_table",
]

#: The headline error metric: RMS of the position error ‖(x_e, y_e)‖ over the run (m).
RMS_METRIC = "rms_position_m"


def group_key(row: dict) -> str:
    """``"controller"`` or ``"controller/backend"`` label of a row's group."""
    return f"{row['controller']}/{row['backend']}"


def _values(rows: Sequence[dict], key: str) -> np.ndarray:
    vals = [row.get(key) for row in rows]
    return np.array([float(v) for v in vals if v is not None and v != ""], dtype=float)


def _mean(a: np.ndarray) -> float | None:
    return float(np.mean(a)) if a.size else None


def _p95(a: np.ndarray) -> float | None:
    return float(np.percentile(a, 95.0)) if a.size else None


def _bool(v: Any) -> bool:
    return v is True or (isinstance(v, str) and v.lower() == "true")


def summarize_runs(rows: Sequence[dict]) -> dict[str, dict[str, Any]]:
    """Statistics per group (:func:`group_key`), groups in first-appearance order."""
    groups: dict[str, list[dict]] = {}
    for row in sorted(rows, key=lambda r: int(r["run_id"])):
        groups.setdefault(group_key(row), []).append(row)
    out: dict[str, dict[str, Any]] = {}
    for key, members in groups.items():
        ok = [r for r in members if r.get("status") == "ok"]
        s: dict[str, Any] = {
            "controller": members[0]["controller"],
            "backend": members[0]["backend"],
            "runs": len(members),
            "failed_runs": len(members) - len(ok),
        }
        for metric in (RMS_METRIC, "rms_position_after_2s_m", "rms_psi_e"):
            a = _values(ok, metric)
            s[f"{metric}_mean"], s[f"{metric}_p95"] = _mean(a), _p95(a)
        s["thrust_within_limits_share"] = (
            float(np.mean([_bool(r.get("thrust_within_limits")) for r in ok])) if ok else None
        )
        share = _values(ok, "tube_containment_share")
        s["tube_containment_mean"] = _mean(share)
        s["tube_containment_min"] = float(np.min(share)) if share.size else None
        s["tube_fully_contained_runs_share"] = float(np.mean(share >= 1.0)) if share.size else None
        falls = _values(ok, "fallbacks")
        s["fallback_steps"] = int(np.sum(falls)) if falls.size else 0
        s["runs_with_fallback_share"] = float(np.mean(falls > 0)) if falls.size else None
        # runs that fell back on > DEGRADED_SHARE of their steps (sqp_tube.health): their
        # containment and errors are not the controller's
        s["degraded_runs"] = int(sum(_bool(r.get("degraded")) for r in ok))
        s["latency_median_ms_mean"] = _mean(_values(ok, "latency_total_ms_median"))
        s["latency_p99_ms_p95"] = _p95(_values(ok, "latency_total_ms_p99"))
        mx = _values(ok, "latency_total_ms_max")
        s["latency_max_ms"] = float(np.max(mx)) if mx.size else None
        s["deadline_misses"] = int(np.sum(_values(ok, "deadline_misses")))
        out[key] = s
    return out


def paired_comparison(rows: Sequence[dict], reference: str = "tube", metric: str = RMS_METRIC) -> dict[str, dict]:
    """Per other group, on the draws both ran successfully: the number of draws, the
    share where ``reference`` has the smaller ``metric``, and the mean difference
    ``other − reference``. The reference group is the first whose controller is
    ``reference`` (empty result if there is none)."""
    by_group: dict[str, dict[int, float]] = {}
    for r in rows:
        v = r.get(metric)
        if r.get("status") == "ok" and v is not None and v != "":
            by_group.setdefault(group_key(r), {})[int(r["draw"])] = float(v)
    ref_key = next((k for k in by_group if k.split("/", 1)[0] == reference), None)
    if ref_key is None:
        return {}
    ref = by_group[ref_key]
    out: dict[str, dict] = {}
    for key, vals in by_group.items():
        if key == ref_key:
            continue
        common = sorted(set(ref) & set(vals))
        if not common:
            continue
        diff = np.array([vals[d] - ref[d] for d in common])
        out[key] = {
            "reference": ref_key,
            "draws": len(common),
            "reference_better_share": float(np.mean(diff > 0.0)),
            "mean_difference": float(np.mean(diff)),
        }
    return out


def _f(v: Any, spec: str = ".4f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return format(v, spec)


def _pct(v: Any) -> str:
    return "n/a" if v is None else f"{100.0 * v:.1f} %"


def summary_table(summary: dict[str, dict[str, Any]]) -> str:
    """The per-controller statistics as a Markdown table."""
    header = (
        "| controller | back-end | runs | failed | RMS pos. error mean (m) | RMS pos. error p95 (m) "
        "| RMS after 2 s mean / p95 (m) | RMS ψ_e mean (rad) | thrust within limits | tube containment mean "
        "| runs fully in tube | fallback steps | degraded runs | step time median (ms) | step p99 p95 (ms) "
        "| step max (ms) | steps over δ |"
    )
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for s in summary.values():
        lines.append(
            "| "
            + " | ".join(
                [
                    str(s["controller"]),
                    str(s["backend"]),
                    str(s["runs"]),
                    str(s["failed_runs"]),
                    _f(s[f"{RMS_METRIC}_mean"]),
                    _f(s[f"{RMS_METRIC}_p95"]),
                    f"{_f(s['rms_position_after_2s_m_mean'])} / {_f(s['rms_position_after_2s_m_p95'])}",
                    _f(s["rms_psi_e_mean"]),
                    _pct(s["thrust_within_limits_share"]),
                    _pct(s["tube_containment_mean"]),
                    _pct(s["tube_fully_contained_runs_share"]),
                    str(s["fallback_steps"]),
                    str(s["degraded_runs"]) if s["degraded_runs"] == 0 else f"**{s['degraded_runs']}**",
                    _f(s["latency_median_ms_mean"], ".2f"),
                    _f(s["latency_p99_ms_p95"], ".2f"),
                    _f(s["latency_max_ms"], ".2f"),
                    str(s["deadline_misses"]),
                ]
            )
            + " |"
        )
    return "\n".join(lines)


def paired_table(paired: dict[str, dict]) -> str:
    """:func:`paired_comparison` as a Markdown table ('' if empty)."""
    if not paired:
        return ""
    ref = next(iter(paired.values()))["reference"]
    lines = [
        f"| controller | draws | {ref} has the smaller RMS error | mean RMS difference vs {ref} (m) |",
        "|---|---|---|---|",
    ]
    for key, p in paired.items():
        lines.append(
            f"| {key} | {p['draws']} | {_pct(p['reference_better_share'])} | {_f(p['mean_difference'], '+.4f')} |"
        )
    return "\n".join(lines)


def per_scenario_table(rows: Sequence[dict], metric: str = RMS_METRIC) -> str:
    """Mean ``metric`` per scenario (rows) and group (columns), with the number of runs."""
    cells: dict[str, dict[str, list[float]]] = {}
    groups: dict[str, None] = {}
    for r in sorted(rows, key=lambda r: int(r["run_id"])):
        v = r.get(metric)
        groups[group_key(r)] = None
        if r.get("status") == "ok" and v is not None and v != "":
            cells.setdefault(str(r["scenario"]), {}).setdefault(group_key(r), []).append(float(v))
    if not cells:
        return ""
    lines = ["| scenario | " + " | ".join(groups) + " |", "|---|" + "---|" * len(groups)]
    for scenario, by_group in cells.items():
        vals = [by_group.get(g, []) for g in groups]
        lines.append(
            f"| {scenario} | " + " | ".join(f"{np.mean(v):.4f} (n={len(v)})" if v else "n/a" for v in vals) + " |"
        )
    return "\n".join(lines)
