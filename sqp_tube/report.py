"""A Markdown report of closed-loop runs: metrics tables, figures, provenance.

:func:`write_report` writes ``report.md`` with, per scenario, a table of the
metrics of every run on it (one column per controller/back-end), the latency
percentiles, the figures of that scenario, any extra sections, and the
machine, library versions, git commit and date (:mod:`sqp_tube.provenance`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from sqp_tube import provenance
from sqp_tube.markdown import fmt, markdown_table
from sqp_tube.metrics import LATENCY_FIELDS, LATENCY_LABELS, LATENCY_PERCENTILES
from sqp_tube.simulation import SimResult

__all__ = [
    "METRIC_ROWS",
    "metrics_table",
    "latency_table",
    "write_report",
    "COMPARISON_COLUMNS",
    "comparison_table",
    "comparison_note",
    "comparison_section",
    "prediction_hold_section",
]


def _num(v: Any, digits: int = 4) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def _pct(v: Any) -> str:
    return "—" if v is None else f"{100.0 * v:.1f} %"


def _counts(v: Any) -> str:
    if not v:
        return "—"
    return ", ".join(f"{k} {n}" for k, n in sorted(v.items(), key=lambda kv: -kv[1]))


#: Rows of the metrics table: (label, metric key, formatter).
METRIC_ROWS: tuple[tuple[str, str, Callable[[Any], str]], ...] = (
    ("RMS x_e (m)", "rms_x_e", _num),
    ("RMS y_e (m)", "rms_y_e", _num),
    ("RMS ψ_e (rad)", "rms_psi_e", _num),
    ("RMS x_e, t ≥ 2 s (m)", "rms_x_e_after_2s", _num),
    ("RMS y_e, t ≥ 2 s (m)", "rms_y_e_after_2s", _num),
    ("RMS ψ_e, t ≥ 2 s (rad)", "rms_psi_e_after_2s", _num),
    ("max \\|x_e\\|, t ≥ 2 s (m)", "max_abs_x_e_after_2s", _num),
    ("max \\|y_e\\|, t ≥ 2 s (m)", "max_abs_y_e_after_2s", _num),
    ("max \\|ψ_e\\|, t ≥ 2 s (rad)", "max_abs_psi_e_after_2s", _num),
    ("max \\|F_u\\| (N)", "max_abs_F_u", _num),
    ("max \\|F_v\\| (N)", "max_abs_F_v", _num),
    ("max \\|F_r\\| (N m)", "max_abs_F_r", _num),
    ("thrust within limits", "thrust_within_limits", _num),
    ("tube containment (share of instants)", "tube_containment_share", _pct),
    ("instants outside the tube", "tube_violations", _num),
    ("largest tube violation", "tube_largest_violation", _num),
    ("largest tube size S", "tube_size_max", _num),
    ("final tube size S", "tube_size_final", _num),
    ("nominal first in ‖Z‖ ≤ σ (s)", "terminal_first_entry_s", _num),
    ("nominal stays in ‖Z‖ ≤ σ from (s)", "terminal_stays_after_s", _num),
    ("closed-loop cost Σ δ(XᵀQX + UᵀRU)", "closed_loop_cost", _num),
    ("fallback steps", "fallbacks", _num),
    ("degraded (fallbacks on > 5 % of steps: not the controller's figures)", "degraded",
     lambda v: "—" if v is None else ("**yes**" if v else "no")),
    ("Problem 1 rescued by the cold-start solver (steps)", "p1_rescues", _num),
    ("Problem 2 rescued with exact cones (steps)", "p2_rescues", _num),
    ("Problem 1 solved ahead by initialize() (steps)", "p1_ahead", _num),
    ("Problem 1's QP solved by the Riccati recursion, without the back-end (steps)", "p1_lq", _num),
    ("Problem 2's QP solved by the Riccati recursion, without the back-end (steps)", "p2_lq", _num),
    ("Problem 1's QP solved by the compiled interior point, without the back-end (steps)", "p1_ipm", _num),
    ("Problem 2's QP solved by the compiled interior point, without the back-end (steps)", "p2_ipm", _num),
    ("Problem 1 left the budget to Problem 2 (steps)", "p1_yields", _num),
    ("Problem 1 handed over to exact cones under the budget (steps)", "p1_handovers", _num),
    ("Problem 2 handed over to exact cones under the budget (steps)", "p2_handovers", _num),
    ("Tube re-sized to contain the vehicle under the budget (steps)", "tube_resizes", _num),
    ("saturated steps", "saturated_steps", _num),
    ("largest slack", "max_slack", _num),
    ("largest slack, k ≥ 1", "max_slack_excl0", _num),
    ("Problem 1 QP statuses", "p1_status_counts", _counts),
    ("Problem 2 QP statuses", "p2_status_counts", _counts),
    ("steps over δ (deadline misses, first excluded)", "deadline_misses", _num),
    ("steps", "steps", _num),
    ("simulation wall time (s)", "wall_time_s", lambda v: _num(v, 3)),
)


def _column_labels(results: Sequence[SimResult]) -> list[str]:
    return [f"{r.controller} ({r.backend})" for r in results]


def metrics_table(results: Sequence[SimResult], metrics: Sequence[dict] | None = None) -> str:
    """The Markdown metrics table of runs (one column each), rows :data:`METRIC_ROWS`."""
    ms = [r.metrics() for r in results] if metrics is None else list(metrics)
    rows = [[label, *(fmt(m.get(key)) for m in ms)] for label, key, fmt in METRIC_ROWS]
    return markdown_table(["metric", *_column_labels(results)], rows)


def latency_table(results: Sequence[SimResult], metrics: Sequence[dict] | None = None) -> str:
    """Latency percentiles (ms) of each timing field and run, first step excluded."""
    ms = [r.metrics() for r in results] if metrics is None else list(metrics)
    keys = list(LATENCY_PERCENTILES)
    rows = []
    for r, m in zip(results, ms, strict=True):
        for name in LATENCY_FIELDS:
            lat = m.get(f"latency_{name[:-2]}_ms")
            if lat:
                rows.append(
                    [
                        f"{r.controller} ({r.backend})",
                        LATENCY_LABELS.get(name, name[:-2]),
                        *(_num(lat.get(k), 3) for k in keys),
                    ]
                )
    return markdown_table(["run", "timing", *(f"{k} (ms)" for k in keys)], rows)


def _scenario_description(name: str) -> str:
    from sqp_tube import scenarios

    try:
        return scenarios.get(name).description
    except ValueError:
        return ""


def _figure_groups(figures: Sequence[str | FilePath], scenario_names: Sequence[str]) -> tuple[dict, list]:
    """Figures per scenario (the scenario's name in the file name; longest name wins)."""
    groups: dict[str, list[FilePath]] = {s: [] for s in scenario_names}
    rest: list[FilePath] = []
    by_length = sorted(scenario_names, key=len, reverse=True)
    for f in figures:
        f = FilePath(f)
        owner = next((s for s in by_length if s in f.name), None)
        (groups[owner] if owner is not None else rest).append(f)
    return groups, rest


def _embed(fig: FilePath, out_dir: FilePath) -> str:
    try:
        rel = os.path.relpath(fig.resolve(), out_dir.resolve())
    except ValueError:  # another drive (Windows)
        rel = str(fig.resolve())
    caption = fig.stem.replace("_", " ")
    return f"![{caption}]({FilePath(rel).as_posix()})"


def write_report(
    out_dir: str | FilePath,
    results: Sequence[SimResult],
    figures: Sequence[str | FilePath],
    extra_sections: Sequence[str] = (),
    title: str = "sqp_tube closed-loop report",
) -> FilePath:
    """Write ``out_dir/report.md`` and return its path.

    Parameters
    ----------
    out_dir : path
        Directory of the report (created if needed); figures are linked relative to it.
    results : sequence of SimResult
        The runs; grouped by scenario, one table column per run.
    figures : sequence of paths
        PNG files to embed; a figure whose file name contains a scenario's name
        is placed under that scenario, the others in a final "Figures" section.
    extra_sections : sequence of str
        Markdown blocks appended before the provenance (e.g. notes, benchmarks).
    title : str
        The top heading.
    """
    results = list(results)
    if not results:
        raise ValueError("write_report needs at least one SimResult")
    out = FilePath(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    info = provenance.gather()
    scen_names = list(dict.fromkeys(r.scenario for r in results))
    groups, rest = _figure_groups(figures, scen_names)
    parts = [
        f"# {title}",
        f"Generated {info['date']} by sqp_tube {info['libraries'].get('sqp_tube') or ''}"
        f" (git {info['git_commit'] or 'unknown'}).",
        "Tube containment is measured at each sampling instant as "
        "‖X̃_e(t) − Z_nom(t)‖_Q̄ ≤ S(t) + 1e-9 (design §9.2); the closed-loop cost uses the "
        "applied error input U_k = M⁻¹(τ_k − F0(X̃_k, t_k)); latencies exclude the first "
        "step (cold start).",
    ]
    for name in scen_names:
        runs = [r for r in results if r.scenario == name]
        ms = [r.metrics() for r in runs]
        parts.append(f"## Scenario `{name}`")
        desc = _scenario_description(name)
        first = runs[0]
        parts.append(
            (f"{desc}. " if desc else "") + f"{first.n_steps} steps of δ = {first.dt:g} s ({first.duration:g} s)."
        )
        parts.append("### Metrics\n\n" + metrics_table(runs, ms))
        parts.append("### Step latency (ms, first step excluded)\n\n" + latency_table(runs, ms))
        if groups[name]:
            parts.append("### Figures\n\n" + "\n\n".join(_embed(f, out) for f in groups[name]))
    if rest:
        parts.append("## Figures\n\n" + "\n\n".join(_embed(f, out) for f in rest))
    parts.extend(s.strip() for s in extra_sections if s and s.strip())
    parts.append("## Provenance\n\n" + provenance.to_markdown(info))
    path = out / "report.md"
    path.write_text("\n\n".join(parts) + "\n", encoding="utf-8")
    return path


# ------------------------------------------------------------------ controller comparison
#: Columns of :func:`comparison_table`: (header, metric key or (latency key, percentile)).
COMPARISON_COLUMNS: tuple[tuple[str, Any], ...] = (
    ("RMS x_e (m)", "rms_x_e_after_2s"),
    ("RMS y_e (m)", "rms_y_e_after_2s"),
    ("RMS ψ_e (rad)", "rms_psi_e_after_2s"),
    ("max \\|x_e\\| (m)", "max_abs_x_e_after_2s"),
    ("max \\|y_e\\| (m)", "max_abs_y_e_after_2s"),
    ("max \\|ψ_e\\| (rad)", "max_abs_psi_e_after_2s"),
    ("max \\|F_u\\| (N)", "max_abs_F_u"),
    ("max \\|F_v\\| (N)", "max_abs_F_v"),
    ("max \\|F_r\\| (N m)", "max_abs_F_r"),
    ("step median (ms)", ("latency_total_ms", "median")),
    ("step p99 (ms)", ("latency_total_ms", "p99")),
    ("fallbacks", "fallbacks"),
)

#: The error measures the closing note compares (metric key, label, unit).
_COMPARED = (
    ("rms_x_e_after_2s", "RMS x_e", "m"),
    ("rms_y_e_after_2s", "RMS y_e", "m"),
    ("rms_psi_e_after_2s", "RMS ψ_e", "rad"),
    ("max_abs_x_e_after_2s", "max |x_e|", "m"),
    ("max_abs_y_e_after_2s", "max |y_e|", "m"),
    ("max_abs_psi_e_after_2s", "max |ψ_e|", "rad"),
)


def _metric(m: dict, key: Any) -> Any:
    if isinstance(key, tuple):
        return (m.get(key[0]) or {}).get(key[1])
    return m.get(key)


def comparison_table(results: Sequence[SimResult], metrics: Sequence[dict] | None = None) -> str:
    """One row per run (controller, back-end) of one scenario: tracking errors after the
    approach stage (t ≥ 2 s), peak thrust, step latency (median, p99; first step
    excluded) and fallbacks — the table of the paper's comparison (Figs. 3, 6, 7, 10)."""
    ms = [r.metrics() for r in results] if metrics is None else list(metrics)
    rows = [
        [f"{r.controller} ({r.backend}){' — **degraded**' if m.get('degraded') else ''}",
         *(_num(_metric(m, key), 3) for _, key in COMPARISON_COLUMNS)]
        for r, m in zip(results, ms, strict=True)
    ]
    return markdown_table(["controller", *(h for h, _ in COMPARISON_COLUMNS)], rows)


def _relation(ref: float, other: float, reference: str) -> str:
    """``"tube 62 % below"``, ``"tube 8 % larger"``, ``"tube 19.4× larger"`` or ``"equal"`` (within 0.5 %)."""
    if other <= 0.0 or ref <= 0.0 or abs(ref - other) <= 5e-3 * max(ref, other):
        return "equal"
    if ref < other:
        return f"{reference} {100.0 * (1.0 - ref / other):.0f} % below"
    if ref < 2.0 * other:
        return f"{reference} {100.0 * (ref / other - 1.0):.0f} % larger"
    return f"{reference} {ref / other:.1f}× larger"


def comparison_note(
    results: Sequence[SimResult],
    reference: str = "tube",
    paper_rivals: Sequence[str] = ("mpc1", "mpc2", "mpc3"),
    metrics: Sequence[dict] | None = None,
) -> str:
    """A plain statement, per error measure, of whether ``reference`` (the tube MPC)
    has the smallest error among the runs of one scenario and back-end — as the
    paper claims against MPC1–MPC3 — and by how much against each of the others.

    Returns an empty string if ``reference`` or any other controller is missing.
    """
    ms = [r.metrics() for r in results] if metrics is None else list(metrics)
    by_name = {r.controller: m for r, m in zip(results, ms, strict=True)}
    ref = by_name.get(reference)
    if ref is None or len(by_name) < 2:
        return ""
    rivals = [c for c in paper_rivals if c in by_name]
    others = [c for c in by_name if c != reference]
    lines, held, counted = [], 0, 0
    for key, label, unit in _COMPARED:
        v_ref = ref.get(key)
        vals = {c: by_name[c].get(key) for c in others if by_name[c].get(key) is not None}
        if v_ref is None or not vals:
            continue
        parts = [f"{c} {v:.3g} ({_relation(v_ref, v, reference)})" for c, v in vals.items()]
        everyone = {reference: v_ref, **vals}
        best = min(everyone, key=everyone.get)
        paper = [vals[c] for c in rivals if c in vals]
        if paper:
            counted += 1
            held += int(v_ref <= min(paper))
        lines.append(f"- {label} ({unit}): {reference} {v_ref:.3g}; " + ", ".join(parts) + f". Smallest: {best}.")
    head = ""
    if counted:
        head = (
            f"The paper's claim — the tube MPC tracks with smaller errors than {', '.join(rivals)} — "
            f"holds here on {held} of {counted} error measures (t ≥ 2 s, after the approach stage)."
        )
    return "\n".join([head, "", *lines]).strip()


def qp_solver(backend_label: str) -> str:
    """The QP solver of a run's back-end label (``"clarabel+soc"`` → ``"clarabel"``): runs
    on one solver are compared, whatever each controller's norm treatment."""
    return backend_label.split("+", 1)[0]


def comparison_section(results: Sequence[SimResult], reference: str = "tube") -> str:
    """A Markdown section comparing the controllers, per scenario and back-end: the
    :func:`comparison_table` and the :func:`comparison_note`."""
    results = list(results)
    parts = ["## Controller comparison"]
    keys = list(dict.fromkeys((r.scenario, qp_solver(r.backend)) for r in results))
    for scen, backend in keys:
        runs = [r for r in results if r.scenario == scen and qp_solver(r.backend) == backend]
        ms = [r.metrics() for r in runs]
        parts.append(
            f"### `{scen}`, back-end `{backend}`\n\nErrors and peaks after the approach stage "
            "(t ≥ 2 s); thrust peaks over the whole run; latency of the whole step, first step excluded. "
            "Each controller keeps its own weights: the error-model ones (tube, mpc1, mpc2) Q = I6, "
            "R = 0.1 I3 (design §8–9); the LMPC family (lmpc, mpc3) Q = diag(1e5, 1e5, 1e3, 1e2, 1e2, 1e2) "
            "on inertial position, heading and body velocity (design §12).\n\n" + comparison_table(runs, ms)
        )
        note = comparison_note(runs, reference, metrics=ms)
        if note:
            parts.append(note)
    return "\n\n".join(parts)


#: The two ``prediction_hold`` options, in the order of :func:`prediction_hold_section`'s rows.
PREDICTION_HOLDS = ("error_input", "thrust")


def prediction_hold_section(runs: Sequence[tuple[str, str, SimResult]]) -> str:
    """The report section comparing the tube MPC's prediction holds (design §7).

    ``runs`` holds ``(scenario, prediction_hold, result)``; the rows come in the order
    given, each scenario's error-input run first.
    """
    scenario_order = list(dict.fromkeys(run[0] for run in runs))
    ordered = sorted(runs, key=lambda run: (scenario_order.index(run[0]), PREDICTION_HOLDS.index(run[1])))
    rows = []
    for scenario, hold, r in ordered:
        m = r.metrics()
        lat = m["latency_total_ms"]
        rows.append(
            [
                scenario,
                hold,
                fmt(m["tube_containment_share"], ".3f"),
                f"{fmt(m['rms_x_e_after_2s'], '.4f')} / {fmt(m['rms_y_e_after_2s'], '.4f')} / "
                f"{fmt(m['rms_psi_e_after_2s'], '.4f')}",
                fmt(m["max_slack_excl0"], ".2e"),
                m["fallbacks"],
                fmt(m["closed_loop_cost"], ".3f"),
                f"{fmt(lat.get('median'), '.2f')} / {fmt(lat.get('p99'), '.2f')}",
            ]
        )
    header = [
        "scenario", "prediction hold", "tube containment", "RMS x_e / y_e / ψ_e after 2 s",
        "largest slack (k ≥ 1)", "fallbacks", "closed-loop cost", "step median / p99 (ms)",
    ]  # fmt: skip
    return (
        "## Prediction hold: error input (paper) vs thrust (what the vehicle holds)\n\n"
        + markdown_table(header, rows)
        + "\n"
    )


# ------------------------------------------------------------------------ tube design
def visited_radius(result: SimResult) -> float:
    """Largest ‖X̃_e‖_Q̄ and ‖Z_nom‖_Q̄ of a run: the ball its closed loop visited."""
    L = np.linalg.cholesky(np.asarray(result.Qbar, float)).T
    states = np.vstack([result.error_states, result.nominal_states])
    return float(np.nanmax(np.linalg.norm(states @ L.T, axis=1)))


def tube_design_section(
    scenario_list: Sequence[Any], results: Sequence[SimResult] = (), config: Any = None, params: Any = None
) -> str:
    """"Tube design" view of the scenarios: the constants the runs used, what the design computes.

    Parameters
    ----------
    scenario_list : sequence of Scenario
    config : TubeMPCConfig, optional
        The base configuration of the runs (default: the paper's).
    params : AUVParams, optional
    results : sequence of SimResult
        Runs of the tube MPC on these scenarios; the design is then also shown over
        the ball they visited (:func:`visited_radius`).
    """
    visited = {r.scenario: visited_radius(r) for r in results if r.controller == "tube"}
    from sqp_tube.config import TubeMPCConfig
    from sqp_tube.params import AUVParams
    from sqp_tube.tube import design
    from sqp_tube.tube_cli import design_table

    params = AUVParams() if params is None else params
    base = TubeMPCConfig() if config is None else config
    parts = [
        "## Tube design",
        f"The runs use the tightening `{base.tightening_kind}` with L_x = {base.L_x}, L_ω = {base.L_omega} "
        "(the paper's constants unless set). Below, what `sqp_tube.tube.design` computes for the same "
        "scenario: certified bounds of ‖∂f/∂Z‖_Q̄ and of the disturbance map over the region, the "
        "tightening μ_k and the longest horizon whose tightened tube fits under S̄, the shortest N1 whose "
        "Problem 1 reaches its terminal set from the scenario's initial error (so the working N2 / N1), "
        "and the terminal-set checks.",
    ]
    for sc in scenario_list:
        cfg = sc.controller_config(base)
        radii = [None] + ([visited[sc.name]] if sc.name in visited else [])
        for radius in radii:
            d = design(params, sc.path, cfg, region_radius=radius, t_range=(0.0, sc.duration),
                       initial_error=sc.initial_error)
            label = "the state set ς" if radius is None else f"the ball the closed loop visited (ρ = {radius:.3g})"
            parts.append(f"### `{sc.name}` over {label}\n\n" + design_table(d, cfg.n2))
    return "\n\n".join(parts)
