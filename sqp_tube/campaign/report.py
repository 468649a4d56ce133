"""``summary.json``, the figures and ``report.md`` of a campaign directory."""

from __future__ import annotations

import importlib.util
import json
from collections.abc import Sequence
from pathlib import Path as FilePath
from typing import Any

from sqp_tube import provenance
from sqp_tube.campaign.spec import PERTURBED_PARAMETERS, CampaignSpec
from sqp_tube.campaign.summary import (
    RMS_METRIC,
    paired_comparison,
    paired_table,
    per_scenario_table,
    summarize_runs,
    summary_table,
)

__all__ = ["write_outputs"]

#: Libraries recorded in the report besides :data:`sqp_tube.provenance.LIBRARIES`.
CAMPAIGN_LIBRARIES = ("dask", "distributed", "pyarrow")


def _spec_section(spec: CampaignSpec) -> str:
    d = spec.to_dict()
    lines = ["| parameter | value |", "|---|---|"]
    lines += [f"| `{k}` | {v} |" for k, v in d.items()]
    return "\n".join(lines)


def _sessions_section(sessions: Sequence[dict]) -> str:
    lines = [
        "| started (UTC) | executor | computed | skipped | wall (s) | runs/s | CPU s/run | cores used "
        "| load avg start → end (1/5/15 min) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in sessions:
        lines.append(
            f"| {s.get('started')} | {s.get('executor')} | {s.get('computed')} | {s.get('skipped')} "
            f"| {s.get('wall_s')} | {_opt(s.get('runs_per_s'), '.3f')} | {_opt(s.get('cpu_s_per_run'), '.3f')} "
            f"| {_opt(s.get('cores_used'), '.2f')} | {s.get('loadavg_start')} → {s.get('loadavg_end')} |"
        )
    return (
        "\n".join(lines)
        + "\n\n*runs/s*: computed runs / wall time of the session (worker start-up included); *CPU s/run*: "
        "CPU time of a run in its worker; *cores used*: CPU time of all runs / wall time. On a machine "
        "shared with other jobs, cores used below the worker count means the workers waited for a CPU."
    )


def _opt(v: Any, spec: str) -> str:
    return "n/a" if v is None else format(v, spec)


def _notes(spec: CampaignSpec) -> str:
    return f"""- A *run* is one draw × one controller × one back-end; every controller sees the same
  draws (seed of draw i: `SeedSequence({spec.seed}, spawn_key=(i,))`), so the comparison is paired.
- Draw: the scenario (path, α, declared bound ω̄) picked uniformly from `scenarios`; a
  `BoundedRandom` disturbance within {spec.disturbance_scale:g} × ω̄ (bandwidth
  {spec.disturbance_bandwidth:g} rad/s, {spec.disturbance_modes} modes; the controller is told ω̄);
  an initial error uniform in the box ±{list(spec.initial_error_box)} inside ‖X_e(0)‖ ≤ {spec.feasible_radius:g};
  the plant's {", ".join(PERTURBED_PARAMETERS)} each scaled by 1 + U(−{spec.mismatch_percent:g} %,
  +{spec.mismatch_percent:g} %) (the controllers keep the nominal model).
- *RMS pos. error*: RMS of ‖(x_e, y_e)‖ over the whole run (`rms_position_m`), mean and 95th
  percentile over the runs; *after 2 s*: the same after the approach stage.
- *Thrust within limits*: share of runs whose every applied thrust lies in [F_min, F_max]; the
  controllers saturate, so this holds by construction and is reported as a check.
- *Tube containment*: share of instants with ‖X̃_e − Z_nom‖_Q̄ ≤ S (design §9.2), averaged over the
  runs; n/a for controllers without a tube.
- *Step time*: the controller's total step time, first (cold) step excluded; *steps over δ*:
  steps slower than the sampling interval, summed over the runs (wall time on a shared machine:
  see the load average under Throughput). QP time limit:
  {spec.qp_time_limit} (deterministic settings; with a time limit the results would depend on the
  machine's load). Timings are the only columns that differ between executors.
- Each row of the results table holds the run's parameters; `sqp_tube.campaign.run.execute(
  RunSpec.from_row(row))` recomputes it."""


def write_outputs(
    directory: str | FilePath,
    spec: CampaignSpec,
    rows: list[dict[str, Any]],
    *,
    sessions: Sequence[dict] = (),
    table: FilePath | None = None,
    total: int | None = None,
    plots: bool = True,
) -> FilePath:
    """Write ``summary.json``, the figures (``figures/``, if matplotlib is installed
    and ``plots``) and ``report.md`` into ``directory``; returns the report's path."""
    d = FilePath(directory)
    summary = summarize_runs(rows)
    paired = paired_comparison(rows)
    (d / "summary.json").write_text(
        json.dumps({"spec": spec.to_dict(), "per_controller": summary, "paired": paired}, indent=2) + "\n",
        encoding="utf-8",
    )
    figures: list[FilePath] = []
    if plots and rows and importlib.util.find_spec("matplotlib") is not None:
        from sqp_tube.campaign.plots import plot_all
        from sqp_tube.config import TubeMPCConfig

        figures = plot_all(rows, d / "figures", dt=TubeMPCConfig().dt)
    total = spec.n_runs if total is None else total
    status = "complete" if len(rows) == total else f"incomplete: {len(rows)} of {total} runs stored (rerun to resume)"
    info = provenance.gather()
    info["libraries"].update(provenance.library_versions(CAMPAIGN_LIBRARIES))
    parts = [
        "# sqp_tube — Monte Carlo campaign",
        f"{spec.runs} draws × {len(spec.controllers)} controller(s) × {len(spec.backends)} back-end(s) "
        f"= {total} runs of {spec.duration:g} s; {status}."
        + (f" Results table: `{table.name}`." if table is not None else ""),
        "## Results per controller\n\n" + summary_table(summary),
    ]
    if paired:
        parts.append("## Paired comparison (same draws)\n\n" + paired_table(paired))
    by_scenario = per_scenario_table(rows)
    if by_scenario:
        parts.append(f"## Mean `{RMS_METRIC}` (m) per scenario\n\n" + by_scenario)
    if figures:
        parts.append("## Figures\n\n" + "\n\n".join(f"![{f.stem}]({f.relative_to(d).as_posix()})" for f in figures))
    parts += [
        "## Throughput\n\n" + _sessions_section(sessions),
        "## Campaign parameters\n\n" + _spec_section(spec),
        "## Notes\n\n" + _notes(spec),
        "## Environment\n\n" + provenance.to_markdown(info),
    ]
    path = d / "report.md"
    path.write_text("\n\n".join(parts) + "\n", encoding="utf-8")
    return path
