"""``sqp-tube bench …``: the benchmark commands (wired into :mod:`sqp_tube.cli`).

``bench latency``    step-time distribution of the controller, phase by phase;
``bench backends``   every available QP back-end and norm mode, ranked;
``bench horizon``    step time against N1 = N2 ∈ {5, 7, 10, 20, 40};
``bench soak``       100 000 steps: memory growth and latency drift;
``bench peer``       the same problems as NLPs in CasADi (IPOPT, fatrop; one
                     sqpmethod iteration with qpOASES, HPIPM, qrqp), measured in
                     the same run as ours.

Each writes JSON + Markdown (+ PNG figures when matplotlib is installed) into
``--out``; :doc:`bench/README.md` explains how to read them. The work is done
in :mod:`sqp_tube.benchmarks`; this module only builds the parsers.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Callable
from typing import Any

__all__ = ["add_bench_parser"]


def _lazy(module: str) -> Callable[[argparse.Namespace], int]:
    """``args -> int`` calling ``sqp_tube.benchmarks.<module>.run`` (imported on use);
    a :class:`~sqp_tube.benchmarks.common.BenchError` becomes exit code 2."""

    def call(args: argparse.Namespace) -> int:
        import importlib

        from sqp_tube.benchmarks.common import BenchError
        from sqp_tube.cli_checks import check_out_dir

        if getattr(args, "out", None) is not None:  # before the benchmark runs, not after
            check_out_dir(args.out)
        try:
            with _blas_threads(getattr(args, "blas_threads", 0)):
                return int(importlib.import_module(f"sqp_tube.benchmarks.{module}").run(args))
        except BenchError as exc:
            print(f"sqp-tube: error: bench {module}: {exc}", file=sys.stderr)
            return 2

    call.__name__ = f"bench_{module}"
    return call


@contextlib.contextmanager
def _blas_threads(n: int):
    """Limit BLAS/OpenMP thread pools to ``n`` threads (0: leave them) with threadpoolctl.

    The controller's small dense products gain nothing from threads, and on a
    shared 2-core machine OpenBLAS's thread hand-off makes them several times
    slower. Without threadpoolctl the limit cannot be applied after numpy is
    loaded; a warning says so (set OPENBLAS_NUM_THREADS=1 instead).
    """
    if n <= 0:
        yield
        return
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        print(
            "sqp-tube bench: warning: threadpoolctl is not installed; BLAS threads not limited "
            "(pip install threadpoolctl, or set OPENBLAS_NUM_THREADS=1)",
            file=sys.stderr,
        )
        yield
        return
    with threadpool_limits(limits=n):
        yield


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _nonnegative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def _common(p: argparse.ArgumentParser, name: str, *, steps: bool = True, repeats: int = 1) -> None:
    p.add_argument("--scenario", default="paper-w1", help="scenario name (default: paper-w1)")
    p.add_argument("--out", default=f"bench_results/{name}", help=f"output directory (default: bench_results/{name})")
    p.add_argument(
        "--prediction-hold",
        choices=("error_input", "thrust"),
        default="error_input",
        help="what the prediction holds over an interval (design §7; default: the paper's error input)",
    )
    if steps:
        p.add_argument("--steps", type=_positive_int, default=None, help="steps per run (default: the scenario's, 200)")
        p.add_argument(
            "--repeats", type=_positive_int, default=repeats, help=f"timed runs per configuration (default {repeats})"
        )
        p.add_argument(
            "--warmup",
            type=_nonnegative_int,
            default=1,
            help="steps excluded at the start of each timed run (default 1: the cold start)",
        )
        p.add_argument(
            "--prime-steps",
            type=_nonnegative_int,
            default=10,
            help="untimed steps on a throw-away controller before timing (default 10)",
        )
    p.add_argument(
        "--wait-idle",
        type=float,
        default=0.0,
        help="before each configuration wait up to this many seconds for an idle machine (default 0: no wait)",
    )
    p.add_argument(
        "--blas-threads",
        type=_nonnegative_int,
        default=1,
        help="limit BLAS threads during the benchmark (default 1; 0 = library default)",
    )
    p.add_argument("--no-plot", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (value > 0.0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text}")
    return value


def _budget(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--step-budget",
        type=_positive_float,
        default=None,
        help="TubeMPCConfig.step_budget in seconds (e.g. 0.002); reports the steps over it",
    )
    p.add_argument(
        "--initialize",
        action="store_true",
        help="run TubeMPC.initialize() before each run (the cold start outside the loop and the budget)",
    )
    p.add_argument(
        "--cold-start",
        choices=("converge", "schedule"),
        default="converge",
        help="TubeMPCConfig.cold_start: converge (default: the first step's cold start to a usable plan on "
        "the cold start's own solver) or schedule (cold_start_iterations on the controller's back-end)",
    )


def _qp_start(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--p2-qp-start",
        choices=("solver", "shifted"),
        default="solver",
        help="TubeMPCConfig.p2_qp_start: solver (default: Problem 2's QP continues from the back-end's own "
        "last iterate where it keeps one, OSQP) or shifted (warm-started from the shifted solution)",
    )
    p.add_argument(
        "--p2-backend",
        action="store_true",
        help="every Problem 2 QP to the back-end (TubeMPCConfig.p2_lq_solve=False; default: the Riccati "
        "solve first with the linearised norms, the compiled interior point first with exact cones): to "
        "compare back-ends on Problem 2",
    )


def _split(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--split",
        action="store_true",
        help="run the phases apart, as a real-time-iteration loop does: feedback(t, x) at the measurement, "
        "prepare(t + δ) right after the thrust; the budget checks (and the soak's step times) take a step's "
        "longer call (default: one step() call per instant)",
    )


def _norm(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--norm-mode",
        choices=("auto", "linearized", "soc"),
        default="auto",
        help="norm constraints: auto (default, as the library: exact cones where the back-end takes them), "
        "cut + box (any back-end) or exact cones (clarabel)",
    )


def add_bench_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``bench`` with its sub-commands to ``subparsers`` (of ``sqp-tube``)."""
    bench = subparsers.add_parser("bench", help="latency, back-end, horizon, soak and peer benchmarks")
    sub = bench.add_subparsers(dest="bench_command", metavar="{latency,backends,horizon,soak,peer}")
    bench.set_defaults(func=lambda args: (bench.print_help(sys.stderr), 2)[1])

    p = sub.add_parser("latency", help="step-time distribution of the controller (P1 + P2), phase by phase")
    p.add_argument(
        "--backend",
        action="append",
        default=None,
        help="QP back-end (repeatable; default: sqp_tube.controller.DEFAULT_BACKEND)",
    )
    _norm(p)
    _budget(p)
    _qp_start(p)
    p.add_argument(
        "--paced",
        action="store_true",
        help="call each step at its sampling instant in wall-clock time (sleep until k δ), as a vehicle loop at "
        "δ does, instead of back-to-back: a 200-step run then takes 20 s",
    )
    _split(p)
    p.add_argument(
        "--fresh",
        type=_nonnegative_int,
        default=3,
        help="then time the first step of this many fresh processes per back-end (import, construction, "
        "initialize() if given, one step: the first step a vehicle's process makes; default 3, 0: none)",
    )
    _common(p, "latency", repeats=3)
    p.set_defaults(func=_lazy("latency"))

    p = sub.add_parser("backends", help="every available back-end and norm mode on one scenario, ranked")
    p.add_argument("--backends", default=None, help="comma-separated back-ends (default: all available)")
    _common(p, "backends", repeats=1)
    p.set_defaults(func=_lazy("backends"))

    p = sub.add_parser("horizon", help="step time against the horizon N1 = N2, per back-end")
    p.add_argument("--backends", default=None, help="comma-separated back-ends (default: all available)")
    p.add_argument("--horizons", default="5,7,10,20,40", help="comma-separated horizons (default 5,7,10,20,40)")
    _norm(p)
    _common(p, "horizon", repeats=1)
    p.set_defaults(func=_lazy("horizon"))

    p = sub.add_parser("soak", help="100 000 controller steps: memory growth and latency drift")
    p.add_argument("--backend", default=None, help="QP back-end (default: DEFAULT_BACKEND)")
    p.add_argument("--steps", type=_positive_int, default=100_000, help="controller steps (default 100000)")
    p.add_argument("--checkpoints", type=_positive_int, default=100, help="memory samples over the run (default 100)")
    p.add_argument("--no-tracemalloc", action="store_true", help="RSS only (tracemalloc slows every allocation)")
    p.add_argument(
        "--stall-probe", type=float, default=10.0,
        help="seconds of the machine-stall probe before and after the run (default 10; 0: none)",
    )  # fmt: skip
    _split(p)
    _norm(p)
    _budget(p)
    _common(p, "soak", steps=False)
    p.set_defaults(func=_lazy("soak"))

    p = sub.add_parser("peer", help="the same problems in CasADi: IPOPT, fatrop, one sqpmethod iteration (RTI)")
    p.add_argument(
        "--backends", default=None, help="our back-ends (comma-separated; default: clarabel,osqp,qpsolvers:daqp)"
    )
    p.add_argument(
        "--peers",
        default=None,
        help="comma-separated peers (default: all: ipopt,fatrop,rti-qpoases,rti-hpipm,rti-qrqp)",
    )
    p.add_argument(
        "--no-reference", action="store_true", help="skip our SQP to convergence with cones (the NLP reference)"
    )
    p.add_argument(
        "--rounds",
        type=_positive_int,
        default=1,
        help="run ours and every peer in turn this many times, pooling each one's steps (default 1): the "
        "speed-ups then come from runs that alternate through the machine's slow and fast phases",
    )
    p.add_argument(
        "--paced",
        action="store_true",
        help="call every controller's steps at their sampling instants in wall-clock time (sleep until k δ), "
        "as a vehicle loop at δ does, instead of back-to-back",
    )
    _common(p, "peer", repeats=1)
    p.set_defaults(func=_lazy("peer"), scenario="paper-w1,paper-w2")
    for action in p._actions:
        if action.dest == "scenario":
            action.help = "comma-separated scenario names (default: paper-w1,paper-w2)"

    return bench
