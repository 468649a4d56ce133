"""The ``sqp-tube campaign`` sub-command (registered by :func:`sqp_tube.cli.build_parser`).

``sqp-tube campaign --runs N --workers W [--dask ADDRESS|local] [--controllers tube,mpc1,...]
[--backend clarabel,...] [--scenarios ...] [--mismatch 20] [--duration 20] [--config JSON] --out DIR``

runs (or resumes) the campaign into ``DIR`` with a progress bar on stderr, then
writes the results table, ``summary.json``, the figures and ``DIR/report.md``.
Rerunning the same command continues an interrupted campaign; a different
campaign in the same ``DIR`` is refused (exit code 2).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

__all__ = ["add_campaign_parser", "cmd_campaign"]


def _csv(text: str) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()]


def add_campaign_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``campaign`` to the ``sqp-tube`` sub-commands; returns its parser."""
    from sqp_tube import scenarios

    p = subparsers.add_parser(
        "campaign",
        help="Monte Carlo robustness campaign (local process pool or Dask), resumable",
        description="Random draws (disturbance, initial error, model mismatch, path) x controllers x back-ends.",
    )
    p.add_argument(
        "--runs",
        type=int,
        default=20,
        help="number of random draws; each is run with every controller and back-end (default: 20)",
    )
    p.add_argument(
        "--workers", type=int, default=None, help="worker processes (default: all cores; 0: serial, in this process)"
    )
    p.add_argument(
        "--dask",
        metavar="ADDRESS",
        default=None,
        help="run on a Dask scheduler at ADDRESS, or 'local' for a LocalCluster of --workers processes",
    )
    p.add_argument(
        "--controllers",
        "--controller",
        dest="controllers",
        default="tube",
        help="comma-separated controllers, e.g. tube,mpc1,mpc2,mpc3 (default: tube)",
    )
    p.add_argument(
        "--backend",
        "--backends",
        dest="backends",
        default=None,
        help="comma-separated QP back-ends (default: sqp_tube.controller.DEFAULT_BACKEND)",
    )
    p.add_argument(
        "--scenarios",
        default=",".join(scenarios.names()),
        help="comma-separated scenarios a draw picks its path from (default: all)",
    )
    p.add_argument(
        "--mismatch",
        type=float,
        default=0.0,
        metavar="PERCENT",
        help="plant parameters perturbed uniformly by +-PERCENT %% each (default: 0)",
    )
    p.add_argument("--duration", type=float, default=20.0, help="simulated time per run (s, default: 20)")
    p.add_argument(
        "--disturbance-scale",
        type=float,
        default=1.0,
        help="bound of the random disturbance as a multiple of the declared bound (default: 1)",
    )
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default: 0)")
    p.add_argument(
        "--norm-mode",
        choices=("auto", "linearized", "soc"),
        default="auto",
        help="norm constraints of the error-model controllers "
        "(default: auto, exact cones where the back-end takes them)",
    )
    p.add_argument(
        "--qp-time-limit",
        type=float,
        default=None,
        help="QP time limit (s); default none, so that results do not depend on the load",
    )
    p.add_argument(
        "--config",
        default=None,
        metavar="JSON",
        help='TubeMPCConfig field changes for every controller, a JSON object, e.g. '
        '\'{"tightening_kind": "contraction", "design_radius": 1.0, "n2": 5}\'',
    )
    p.add_argument(
        "--max-runs",
        type=int,
        default=None,
        help="stop after computing this many new runs (continue later with the same command)",
    )
    p.add_argument(
        "--format",
        choices=("auto", "parquet", "csv"),
        default="auto",
        help="results table format (default: Parquet if pyarrow is installed, else CSV)",
    )
    p.add_argument("--no-plots", action="store_true", help="do not draw the figures")
    p.add_argument("--out", required=True, help="campaign directory (created; resumed if it exists)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_campaign)
    return p


def _spec(args: argparse.Namespace):
    from sqp_tube import scenarios
    from sqp_tube.campaign.spec import CampaignSpec
    from sqp_tube.cli_checks import check_duration
    from sqp_tube.registry import UsageError, check_backend, check_controllers

    controllers = check_controllers(_csv(args.controllers))
    backends = [check_backend(b) for b in (_csv(args.backends) if args.backends else [None])]
    if not math.isfinite(args.duration) or args.duration <= 0.0:
        raise UsageError(f"--duration must be a positive finite number of seconds, got {args.duration}")
    for name in _csv(args.scenarios):
        try:
            dt = scenarios.get(name).dt
        except ValueError as exc:
            raise UsageError(f"--scenarios: {exc}") from None
        check_duration(args.duration, dt)
    config = None
    if args.config is not None:
        try:
            config = json.loads(args.config)
        except json.JSONDecodeError as exc:
            raise UsageError(f"--config must be a JSON object: {exc}") from None
    try:
        return CampaignSpec(
            runs=args.runs,
            scenarios=tuple(_csv(args.scenarios)),
            controllers=tuple(controllers),
            backends=tuple(backends),
            duration=args.duration,
            mismatch_percent=args.mismatch,
            disturbance_scale=args.disturbance_scale,
            seed=args.seed,
            norm_mode=args.norm_mode,
            qp_time_limit=args.qp_time_limit,
            config=config,
        )
    except (TypeError, ValueError) as exc:
        raise UsageError(str(exc)) from None


def cmd_campaign(args: argparse.Namespace) -> int:
    """``campaign``: run or resume, then summary, figures and ``report.md``."""
    from sqp_tube.campaign.driver import run_campaign
    from sqp_tube.campaign.executors import make_executor
    from sqp_tube.campaign.report import write_outputs
    from sqp_tube.campaign.storage import SpecMismatchError, read_sessions
    from sqp_tube.progress import progress_bar
    from sqp_tube.registry import UsageError

    spec = _spec(args)
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers must be >= 0, got {args.workers}")
    if args.max_runs is not None and args.max_runs < 0:
        raise UsageError(f"--max-runs must be >= 0, got {args.max_runs}")
    from sqp_tube.cli_checks import check_out_dir

    check_out_dir(args.out)  # before the executor starts and any run is computed
    bar: list[Any] = []

    def progress(done: int, total: int) -> None:
        if args.quiet:
            return
        if not bar:
            bar.append(progress_bar(total, "campaign"))
        if done:
            bar[0].update()

    try:
        executor = make_executor(args.workers, args.dask)
    except (ImportError, ValueError, OSError) as exc:
        raise UsageError(f"cannot start the executor: {exc}") from None
    try:
        with executor:
            if not args.quiet:
                print(f"campaign: {spec.n_runs} runs on {executor.describe()} -> {args.out}", file=sys.stderr)
            outcome = run_campaign(
                spec, args.out, executor, max_new_runs=args.max_runs, progress=progress, table_format=args.format
            )
    except SpecMismatchError as exc:
        raise UsageError(str(exc)) from None
    finally:
        if bar:
            bar[0].close()
    report = write_outputs(
        args.out,
        spec,
        outcome.rows,
        sessions=read_sessions(args.out),
        table=outcome.table,
        total=outcome.total,
        plots=not args.no_plots,
    )
    rps = outcome.runs_per_second
    print(
        f"campaign: {len(outcome.rows)}/{outcome.total} runs stored "
        f"(computed {len(outcome.computed)}, skipped {outcome.skipped}) in {outcome.wall_s:.1f} s"
        + ("" if rps is None else f", {rps:.3f} runs/s")
    )
    failed = sum(1 for r in outcome.rows if r.get("status") != "ok")
    if failed:
        print(f"campaign: {failed} run(s) failed (status 'error' in the table)", file=sys.stderr)
    print(f"results: {outcome.table}; report: {report}")
    if outcome.interrupted:
        print("campaign: interrupted; rerun the same command to continue", file=sys.stderr)
        return 130
    if not outcome.complete:
        print("campaign: incomplete; rerun the same command to continue", file=sys.stderr)
    return 0
