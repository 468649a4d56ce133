"""Run (or resume) a campaign: plan, skip what is stored, execute the rest, store each run.

:func:`run_campaign` is the whole job without the summary: it opens the
campaign directory (:class:`~sqp_tube.campaign.storage.CampaignStore`, which
guards the spec), plans every run (:func:`~sqp_tube.campaign.spec.plan`),
skips the run ids already stored, sends the others to the executor, appends
each row as it arrives, and writes the results table. Interrupted by
``max_new_runs``, a ``should_stop`` callback, ``Ctrl-C`` or a crash, it loses
at most the runs in flight; called again with the same spec it computes only
the missing runs.
"""

from __future__ import annotations

import datetime as _dt
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any

from sqp_tube.campaign.executors import Executor, SerialExecutor
from sqp_tube.campaign.run import execute
from sqp_tube.campaign.spec import CampaignSpec, RunSpec, plan
from sqp_tube.campaign.storage import CampaignStore, write_table

__all__ = ["CampaignOutcome", "run_campaign"]


def _loadavg() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover - not on every platform
        return None


@dataclass
class CampaignOutcome:
    """What one invocation of :func:`run_campaign` did.

    Attributes
    ----------
    directory : Path
        The campaign directory.
    total : int
        Runs of the spec.
    skipped : int
        Runs found already stored (not recomputed).
    computed : list of int
        Run ids computed (and stored) by this invocation, in completion order.
    cpu_s : float
        CPU time of the computed runs, summed over the workers (s).
    wall_s : float
        Wall time of the execution phase (s).
    executor : str
        :meth:`Executor.describe` of the executor used.
    rows : list of dict
        Every stored row of the spec, sorted by run id.
    table : Path or None
        The results table written.
    loadavg_start, loadavg_end : list of float or None
        ``os.getloadavg()`` before and after.
    interrupted : bool
        True if stopped by ``KeyboardInterrupt`` (caught: the finished runs are stored).
    """

    directory: FilePath
    total: int
    skipped: int
    computed: list[int] = field(default_factory=list)
    cpu_s: float = 0.0
    wall_s: float = 0.0
    executor: str = ""
    rows: list[dict[str, Any]] = field(default_factory=list)
    table: FilePath | None = None
    loadavg_start: list[float] | None = None
    loadavg_end: list[float] | None = None
    interrupted: bool = False

    @property
    def complete(self) -> bool:
        """True when every run of the spec is stored."""
        return len(self.rows) == self.total

    @property
    def runs_per_second(self) -> float | None:
        """Throughput of this invocation (computed runs / wall time)."""
        return len(self.computed) / self.wall_s if self.computed and self.wall_s > 0 else None


def run_campaign(
    spec: CampaignSpec,
    directory: str | FilePath,
    executor: Executor | None = None,
    *,
    max_new_runs: int | None = None,
    should_stop: Callable[[int], bool] | None = None,
    progress: Callable[[int, int], None] | None = None,
    table_format: str = "auto",
) -> CampaignOutcome:
    """Run the missing runs of ``spec`` into ``directory``.

    Parameters
    ----------
    spec : CampaignSpec
    directory : path
        Campaign directory (created; resumed if it holds the same spec).
    executor : Executor, optional
        Default :class:`SerialExecutor`. Not closed here.
    max_new_runs : int, optional
        Stop after storing this many new runs (a campaign in chunks).
    should_stop : callable, optional
        ``should_stop(n_computed) -> bool``, asked after each stored run.
    progress : callable, optional
        ``progress(done, to_do)``: once with ``done = 0`` before the first run, then
        after each stored run of this invocation.
    table_format : {"auto", "parquet", "csv"}
        Format of the results table.

    Returns
    -------
    CampaignOutcome

    Raises
    ------
    SpecMismatchError
        If ``directory`` holds a campaign with another spec.
    """
    if max_new_runs is not None and (isinstance(max_new_runs, bool) or int(max_new_runs) < 0):
        raise ValueError(f"max_new_runs must be a non-negative integer or None, got {max_new_runs!r}")
    executor = SerialExecutor() if executor is None else executor
    store = CampaignStore(directory, spec)
    runs = plan(spec)
    done = store.done_ids()
    todo: list[RunSpec] = [r for r in runs if r.run_id not in done]
    out = CampaignOutcome(
        directory=store.directory,
        total=len(runs),
        skipped=len(runs) - len(todo),
        executor=executor.describe(),
        loadavg_start=_loadavg(),
    )
    started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    t0 = time.perf_counter()
    n_target = len(todo) if max_new_runs is None else min(int(max_new_runs), len(todo))
    try:
        if progress is not None:
            progress(0, n_target)
        if n_target > 0:
            stream = executor.imap_unordered(execute, todo[:n_target])
            try:
                for _, row in stream:
                    store.append(row)
                    out.computed.append(int(row["run_id"]))
                    out.cpu_s += float(row.get("run_cpu_s") or 0.0)
                    if progress is not None:
                        progress(len(out.computed), n_target)
                    if len(out.computed) >= n_target or (should_stop is not None and should_stop(len(out.computed))):
                        break
            finally:
                stream.close()
    except KeyboardInterrupt:
        out.interrupted = True
    finally:
        out.wall_s = time.perf_counter() - t0
        out.loadavg_end = _loadavg()
        ids = {r.run_id for r in runs}
        out.rows = sorted((r for r in store.rows() if int(r["run_id"]) in ids), key=lambda r: int(r["run_id"]))
        if out.rows:
            out.table = write_table(out.rows, store.directory, table_format)
        store.log_session(
            {
                "started": started,
                "executor": out.executor,
                "workers": executor.workers,
                "computed": len(out.computed),
                "skipped": out.skipped,
                "total": out.total,
                "wall_s": round(out.wall_s, 3),
                "runs_per_s": out.runs_per_second,
                "cpu_s_per_run": out.cpu_s / len(out.computed) if out.computed else None,
                "cores_used": out.cpu_s / out.wall_s if out.computed and out.wall_s > 0 else None,
                "loadavg_start": out.loadavg_start,
                "loadavg_end": out.loadavg_end,
                "interrupted": out.interrupted,
                "complete": out.complete,
            }
        )
    return out
