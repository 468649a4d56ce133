"""Monte Carlo robustness campaigns: random draws × controllers × back-ends, on any executor.

The data flows one way, one module per step::

    CampaignSpec ─▶ plan() → RunSpec per run (spec)
        ─▶ execute(RunSpec) → row, on an Executor (run, executors)
        ─▶ CampaignStore: campaign.json, runs.jsonl (append per run), results table (storage)
        ─▶ run_campaign(): skip stored runs, resume (driver)
        ─▶ per-controller statistics, figures, report.md (summary, plots, report)

>>> from sqp_tube.campaign import CampaignSpec, plan
>>> spec = CampaignSpec(runs=3, controllers=("tube", "mpc1"), duration=5.0, mismatch_percent=20)
>>> spec.n_runs, len(plan(spec))
(6, 6)

From the command line: ``sqp-tube campaign --runs N --workers W [--dask ADDRESS|local] --out DIR``
(:mod:`sqp_tube.campaign.command`); ``sqp_tube.campaign.load(DIR)`` reads the
results back as a ``pandas.DataFrame``.
"""

from __future__ import annotations

from sqp_tube.campaign.driver import CampaignOutcome, run_campaign
from sqp_tube.campaign.executors import DaskExecutor, Executor, ProcessPoolExecutor, SerialExecutor, make_executor
from sqp_tube.campaign.run import deterministic_part, execute
from sqp_tube.campaign.spec import PERTURBED_PARAMETERS, CampaignSpec, RunSpec, draw_seed, plan
from sqp_tube.campaign.storage import CampaignStore, SpecMismatchError, load, read_table, write_table

__all__ = [
    "CampaignSpec",
    "RunSpec",
    "PERTURBED_PARAMETERS",
    "plan",
    "draw_seed",
    "execute",
    "deterministic_part",
    "Executor",
    "SerialExecutor",
    "ProcessPoolExecutor",
    "DaskExecutor",
    "make_executor",
    "CampaignStore",
    "SpecMismatchError",
    "write_table",
    "read_table",
    "load",
    "CampaignOutcome",
    "run_campaign",
]
