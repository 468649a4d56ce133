"""Command line: ``sqp-tube simulate | reproduce | bench | campaign`` (also ``python -m sqp_tube``).

``sqp-tube simulate --scenario paper-w1 [--backend clarabel] --out DIR [--plot]``
    one closed-loop run: ``DIR/result.npz``, ``DIR/metrics.json`` (and with
    ``--plot`` the figures and ``DIR/report.md``);
``sqp-tube reproduce --out DIR [--backend clarabel] [--quick] [--controllers tube,mpc1,mpc2,mpc3,lmpc]``
    the paper's two scenarios (§V, Figs. 3–10) with the tube MPC (default) or
    several controllers: every figure and ``DIR/report.md``; with several, also
    the comparison figures and table (:func:`sqp_tube.report.comparison_section`);
``sqp-tube bench …``
    benchmarks, provided by :mod:`sqp_tube.bench_cli` when it is installed;
``sqp-tube campaign --runs N --workers W [--dask ADDRESS|local] --out DIR``
    a resumable Monte Carlo campaign (:mod:`sqp_tube.campaign.command`).

Controllers are created through the registry :data:`sqp_tube.registry.CONTROLLERS`
(re-exported here, as are :func:`~sqp_tube.registry.register_controller` and
:class:`~sqp_tube.registry.UsageError`); the paper's comparison controllers
``mpc1``, ``mpc2``, ``mpc3`` and ``lmpc`` (:mod:`sqp_tube.baselines`, design §12)
are registered there.
Bad names of scenarios, back-ends or controllers print the valid ones and exit with code 2;
so does every other usage error, as one line ``sqp-tube: error: …`` naming the option:
``--out`` is checked writable and ``--duration`` against δ and a memory bound before any
work starts (:mod:`sqp_tube.cli_checks`). A run that fell back on more than 5 % of its
steps is summarised as ``DEGRADED`` (:mod:`sqp_tube.health`).
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path as FilePath
from typing import Any

from sqp_tube import __version__, scenarios
from sqp_tube.cli_checks import check_duration, check_out_dir
from sqp_tube.config import TubeMPCConfig
from sqp_tube.health import ControllerDegraded
from sqp_tube.markdown import fmt
from sqp_tube.params import AUVParams
from sqp_tube.registry import (
    BASELINE_CONTROLLERS,
    CONTROLLERS,
    ControllerFactory,
    UsageError,
    check_backend,
    check_controllers,
    register_controller,
)
from sqp_tube.simulation import SimResult, simulate

# the registry's names stay importable from here
__all__ = [
    "BASELINE_CONTROLLERS",
    "CONTROLLERS",
    "ControllerFactory",
    "UsageError",
    "register_controller",
    "build_parser",
    "main",
]

#: Duration (s) of ``reproduce --quick``.
QUICK_DURATION = 5.0
#: The paper's scenarios and their figure numbers (tracking errors, tube, terminal, thrust).
PAPER_FIGURES = {"paper-w1": (3, 4, 5, 6), "paper-w2": (7, 8, 9, 10)}


# --------------------------------------------------------------------------- checks
def _scenario(name: str, duration: float | None) -> scenarios.Scenario:
    try:
        sc = scenarios.get(name)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if duration is not None:
        if not duration > 0.0:
            raise UsageError(f"--duration must be positive, got {duration}")
        sc = sc.replace(duration=check_duration(duration, sc.dt))
    return sc


def _require_matplotlib(command: str) -> None:
    """A :class:`UsageError` before any simulation if the figures cannot be drawn."""
    if importlib.util.find_spec("matplotlib") is None:
        raise UsageError(f"{command} draws figures and needs matplotlib: pip install 'sqp_tube[plot]'")


def _safe(name: str) -> str:
    return name.replace(":", "-").replace("/", "-").replace("+", "-")


# -------------------------------------------------------------------------- running
def _run(sc: scenarios.Scenario, controller: str, backend: str, args: argparse.Namespace, label: str = "") -> SimResult:
    params = AUVParams()
    config = sc.controller_config(TubeMPCConfig(norm_mode=args.norm_mode, prediction_hold=args.prediction_hold))
    try:
        ctrl = CONTROLLERS[controller](sc.path, params, config, backend)
    except (ValueError, TypeError, NotImplementedError) as exc:
        raise UsageError(f"cannot build controller {controller!r} with back-end {backend!r}: {exc}") from None
    if not args.quiet:
        print(
            f"{label}running {sc.name} with {controller} on "
            f"{getattr(ctrl, 'backend_name', backend)} "
            f"({sc.n_steps} steps)",
            file=sys.stderr,
        )
    return simulate(ctrl, sc, progress=not args.quiet)


def _summary(result: SimResult) -> str:
    m = result.metrics()
    share = m["tube_containment_share"]
    lat = m.get("latency_total_ms") or {}
    rms = ", ".join(fmt(m[f"rms_{a}_after_2s"], ".4f") for a in ("x_e", "y_e", "psi_e"))
    degraded = (
        f"DEGRADED: fell back on {100 * m['fallback_share']:.1f} % of steps, the figures are not "
        f"the controller's; " if m["degraded"] else ""
    )
    return (
        f"{result.scenario} / {result.label}: {degraded}RMS (x_e, y_e, psi_e) after 2 s = ({rms}); "
        f"tube containment {'n/a' if share is None else f'{100 * share:.1f} %'}; "
        f"fallbacks {m['fallbacks']}; thrust within limits {m['thrust_within_limits']}; "
        f"step time median {fmt(lat.get('median'), '.2f')} ms, "
        f"max {fmt(lat.get('max'), '.2f')} ms"
    )


def _figures(results: list[SimResult], out: FilePath, params: AUVParams) -> list[FilePath]:
    """All figures of one scenario's runs (paper figure numbers for the paper scenarios)."""
    from sqp_tube import plotting

    name = results[0].scenario
    nums = PAPER_FIGURES.get(name)

    def fname(i: int, kind: str) -> FilePath:
        prefix = f"fig{nums[i]:02d}_" if nums else ""
        return out / f"{prefix}{name}_{kind}.png"

    figs = [plotting.plot_tracking_errors(results, fname(0, "tracking_errors"))]
    for r in results:
        tag = "" if len(results) == 1 else f"_{_safe(r.controller)}"
        if r.has_tube:
            figs.append(plotting.plot_tube(r, fname(1, f"tube{tag}")))
        figs.append(plotting.plot_terminal_approach(r, fname(2, f"terminal_approach{tag}")))
    figs.append(plotting.plot_thrust(results, params, fname(3, "thrust")))
    for r in results:
        figs.append(plotting.plot_latency(r, out / f"{name}_latency_{_safe(r.controller)}_{_safe(r.backend)}.png"))
    return figs


def _comparison_figures(results: list[SimResult], out: FilePath) -> list[FilePath]:
    """Figures comparing the controllers on one scenario: tracking errors with a zoom on
    the arrival stage (like Figs. 3/7; the thrust of all runs is Figs. 6/10 of :func:`_figures`)."""
    from sqp_tube import plotting

    name = results[0].scenario
    nums = PAPER_FIGURES.get(name)
    prefix = f"fig{nums[0]:02d}_" if nums else ""
    return [plotting.plot_tracking_errors_comparison(results, out / f"{prefix}{name}_tracking_errors_comparison.png")]


def cmd_simulate(args: argparse.Namespace) -> int:
    """``simulate``: one run, saved; figures and a report with ``--plot``."""
    sc = _scenario(args.scenario, args.duration)
    backend = check_backend(args.backend)
    (controller,) = check_controllers([args.controller])
    if args.plot:
        _require_matplotlib("simulate --plot")
    out = check_out_dir(args.out)
    result = _run(sc, controller, backend, args)
    result.save(out)
    print(_summary(result))
    if args.plot:
        from sqp_tube.report import write_report

        figs = _figures([result], out, AUVParams())
        report = write_report(out, [result], figs)
        print(f"report: {report}")
    print(f"results: {out / 'result.npz'}, {out / 'metrics.json'}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``reproduce``: both paper scenarios, all figures, ``report.md``."""
    from sqp_tube.report import write_report

    duration = QUICK_DURATION if args.quick else None
    scens = [_scenario(name, duration) for name in PAPER_FIGURES]
    backend = check_backend(args.backend)
    controllers = check_controllers([c.strip() for c in args.controllers.split(",") if c.strip()])
    if not controllers:
        raise UsageError("--controllers lists no controller")
    _require_matplotlib("reproduce")
    out = check_out_dir(args.out)
    figdir = out / "figures"
    results: list[SimResult] = []
    figures: list[FilePath] = []
    total = len(scens) * len(controllers)
    i = 0
    for sc in scens:
        runs = []
        for c in controllers:
            i += 1
            r = _run(sc, c, backend, args, label=f"[{i}/{total}] ")
            r.save(out / f"{sc.name}_{_safe(c)}_{_safe(r.backend)}")
            print(_summary(r))
            runs.append(r)
        results += runs
        figures += _figures(runs, figdir, AUVParams())
        if len(runs) > 1:
            figures += _comparison_figures(runs, figdir)
    notes = [
        "## Notes\n\n"
        + ("Quick run: " + f"{QUICK_DURATION:g} s per scenario instead of the paper's 20 s.\n\n" if args.quick else "")
        + f"Options: back-end `{backend}`, norm constraints `{args.norm_mode}`"
        + (" (exact cones where the back-end takes them: run folders and labels of such runs end in "
           "`+soc`)" if args.norm_mode == "auto" else "")
        + ", "
        f"prediction hold `{args.prediction_hold}`, "
        f"controllers {', '.join(f'`{c}`' for c in controllers)}. "
        "Per-run arrays and metrics are in the `<scenario>_<controller>_<backend>/` folders "
        "(`result.npz`, `metrics.json`)."
        + (" LMPC and MPC3 run one QP per step (RTI) with their QP tolerances of 1e-8, where they track "
           "as their SQP iterated to convergence does (README, \"What the reproduction shows\")."
           if {"lmpc", "mpc3"} & set(controllers) else "")
    ]
    if len(controllers) > 1:
        from sqp_tube.report import comparison_section

        notes.insert(0, comparison_section(results))
    if args.compare_prediction_hold:
        from sqp_tube.report import prediction_hold_section

        notes.insert(0, prediction_hold_section(_prediction_hold_runs(scens, backend, args, results)))
    from sqp_tube.report import tube_design_section

    notes.append(tube_design_section(scens, results))
    report = write_report(out, results, figures, notes, title="sqp_tube — reproduction of the paper's §V")
    print(f"report: {report}")
    return 0


def _prediction_hold_runs(
    scens: Sequence[scenarios.Scenario], backend: str, args: argparse.Namespace, done: list[SimResult]
) -> list[tuple[str, str, SimResult]]:
    """The tube MPC with both ``prediction_hold`` options on each scenario (design §7), as
    :func:`sqp_tube.report.prediction_hold_section` takes them: the runs of ``done``, the
    other option run here."""
    from sqp_tube.report import PREDICTION_HOLDS

    other = PREDICTION_HOLDS[1] if args.prediction_hold == PREDICTION_HOLDS[0] else PREDICTION_HOLDS[0]
    alt = argparse.Namespace(**{**vars(args), "prediction_hold": other})
    runs = []
    for sc in scens:
        mine = next((r for r in done if r.scenario == sc.name and r.controller == "tube"), None)
        if mine is None:
            mine = _run(sc, "tube", backend, args)
        theirs = _run(sc, "tube", backend, alt, label="[prediction hold] ")
        runs += [(sc.name, args.prediction_hold, mine), (sc.name, other, theirs)]
    return runs


def _bench_missing(args: argparse.Namespace) -> int:
    print(
        "sqp-tube: error: bench: the benchmark commands (sqp_tube.bench_cli) are not installed in this build",
        file=sys.stderr,
    )
    return 2


# --------------------------------------------------------------------------- parser
def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--backend",
        default=None,
        help="QP back-end: osqp, clarabel or qpsolvers:<solver> "
        "(default: the controller's default, sqp_tube.controller.DEFAULT_BACKEND)",
    )
    p.add_argument(
        "--norm-mode",
        choices=("auto", "linearized", "soc"),
        default="auto",
        help="norm constraints as cut + box (any back-end) or exact cones (clarabel); "
        "auto (default): exact cones where the back-end takes them",
    )
    p.add_argument(
        "--prediction-hold",
        choices=("error_input", "thrust"),
        default="error_input",
        help="what the prediction holds over an interval (design §7; default: the paper's error input)",
    )
    p.add_argument("--out", required=True, help="output directory (created if needed)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_bench(subparsers: Any) -> None:
    """The ``bench`` group: :func:`sqp_tube.bench_cli.add_bench_parser` if that module
    exists (it adds ``bench latency|backends|horizon|soak``, each setting ``func``
    through ``set_defaults(func=callable(args) -> int)``), else a placeholder."""
    if importlib.util.find_spec("sqp_tube.bench_cli") is not None:
        from sqp_tube.bench_cli import add_bench_parser

        add_bench_parser(subparsers)
        return
    p = subparsers.add_parser("bench", help="benchmarks (not installed in this build)")
    p.set_defaults(func=_bench_missing)


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors as one line ``sqp-tube: error: …`` (exit code 2);
    ``--help`` shows the usage."""

    def error(self, message: str):  # type: ignore[override]
        command = self.prog.split(" ", 1)[1] + ": " if " " in self.prog else ""
        print(f"sqp-tube: error: {command}{message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """The ``sqp-tube`` argument parser."""
    parser = _Parser(
        prog="sqp-tube", description="Real-time tube-based NMPC for AUV trajectory tracking."
    )
    parser.add_argument("--version", action="version", version=f"sqp-tube {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="{simulate,reproduce,bench,campaign,tube-design}")

    p = sub.add_parser("simulate", help="run one scenario in closed loop")
    p.add_argument(
        "--scenario",
        default="paper-w1",
        help=f"scenario name (default: paper-w1); one of: {', '.join(scenarios.names())}",
    )
    p.add_argument(
        "--controller",
        default="tube",
        help="controller (default: tube); registered: " + ", ".join(CONTROLLERS),
    )
    p.add_argument("--duration", type=float, default=None, help="override the scenario's duration (s)")
    p.add_argument("--plot", action="store_true", help="also write the figures and report.md")
    _add_common(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("reproduce", help="the paper's §V: both scenarios, all figures, report.md")
    p.add_argument("--quick", action="store_true", help=f"{QUICK_DURATION:g} s per scenario instead of 20 s")
    p.add_argument(
        "--compare-prediction-hold",
        action="store_true",
        help="also run the tube MPC with the other prediction hold and tabulate both in report.md",
    )
    p.add_argument(
        "--controllers",
        "--controller",
        dest="controllers",
        default="tube",
        help="comma-separated controllers to compare, e.g. tube,mpc1,mpc2,mpc3,lmpc (default: tube); "
        "with several, comparison figures and a comparison table are added",
    )
    _add_common(p)
    p.set_defaults(func=cmd_reproduce)

    _add_bench(sub)

    from sqp_tube.campaign.command import add_campaign_parser

    add_campaign_parser(sub)

    from sqp_tube.tube_cli import add_tube_design_parser

    add_tube_design_parser(sub)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A controller's ControllerDegraded warning as one line ``sqp-tube: warning: …``."""
    if issubclass(category, ControllerDegraded):
        print(f"sqp-tube: warning: {message}", file=sys.stderr)
    else:
        _SHOW_WARNING(message, category, filename, lineno, file, line)


_SHOW_WARNING = warnings.showwarning


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sqp-tube``; returns the exit code (2 for usage errors)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return exc.code if isinstance(exc.code, int) else 2
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            return int(func(args))
    except UsageError as exc:
        print(f"sqp-tube: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. the output folder went away or filled up while writing
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"sqp-tube: error: cannot write the output ({where}{exc.strerror or exc})", file=sys.stderr)
        return 2
