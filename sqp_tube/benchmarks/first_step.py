"""The first step of a fresh process: what a vehicle's process pays once (``bench latency --fresh N``).

The closed-loop runs of ``bench latency`` follow an untimed priming run in the same
process, so their first steps find the solvers' code paths loaded and their data warm.
The first step of a process that has built one controller and stepped it never — a
vehicle's — finds neither: on paper-w1 / paper-w2 the first step of a fresh process took
8.6–10.2 / 10.3–10.7 ms where the same step after a priming run took 3.8–3.9 / 7.3–7.9 ms
(OSQP, ``509e493``; ``docs/results/cold-start.md``, twenty-fourth session). This runs
``processes`` such processes one after the other, each: import, construction,
``initialize()`` if the spec has it, one ``step()`` at the scenario's initial state; and
returns what each measured (the first step as the controller's own record times it:
``StepRecord.thrust_s``, measurement in to thrust out).
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from sqp_tube.benchmarks.common import BenchError, BenchmarkSpec

__all__ = ["fresh_first_steps", "summarize", "CHILD_TIMEOUT_S"]

#: The longest one process may take (import, construction — which loads the compiled
#: kernels from numba's cache — and one step) before the benchmark gives up on it.
CHILD_TIMEOUT_S = 600.0

_CHILD = (
    "import time; t0 = time.perf_counter(); "
    "from sqp_tube.benchmarks import first_step; first_step._child(t0)"
)


def fresh_first_steps(spec: BenchmarkSpec, processes: int) -> list[dict[str, Any]]:
    """The first step of ``spec``'s controller in each of ``processes`` fresh Python
    processes, one after the other.

    Parameters
    ----------
    spec : BenchmarkSpec
        The configuration (its scenario, back-end, norm treatment, budget, ``initialize``).
    processes : int
        How many processes (at least 1).

    Returns
    -------
    list of dict
        Per process: ``import_s``, ``construct_s``, ``initialize_s`` (0 without
        ``initialize()``), ``first_step_s`` (the record's ``thrust_s``), ``call_s`` (the
        call's wall time around it), and the first record's ``fallback``, ``cut_short``
        and ``fallback_reason``.

    Raises
    ------
    BenchError
        If ``processes`` is below 1, or a process fails or times out.
    """
    if isinstance(processes, bool) or not isinstance(processes, int) or processes < 1:
        raise BenchError(f"--fresh must be a positive integer, got {processes!r}")
    payload = json.dumps(dataclasses.asdict(spec))
    out = []
    for _ in range(processes):
        try:
            done = subprocess.run(
                [sys.executable, "-c", _CHILD], input=payload, capture_output=True, text=True,
                timeout=CHILD_TIMEOUT_S, check=False,
            )  # fmt: skip
        except subprocess.TimeoutExpired:
            raise BenchError(f"{spec.label}: a fresh process took over {CHILD_TIMEOUT_S:g} s") from None
        lines = done.stdout.strip().splitlines()
        if done.returncode != 0 or not lines:
            tail = done.stderr.strip().splitlines()[-1:] or ["no output"]
            raise BenchError(f"{spec.label}: the fresh process failed ({done.returncode}): {tail[0]}")
        out.append(json.loads(lines[-1]))
    return out


def summarize(measured: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The medians and the largest first step of :func:`fresh_first_steps`'s processes.

    Parameters
    ----------
    measured : sequence of dict
        What :func:`fresh_first_steps` returned.

    Returns
    -------
    dict
        ``processes``, ``import_s`` / ``construct_s`` / ``initialize_s`` (medians),
        ``first_step_ms`` (each process's, in order), ``first_step_ms_median``,
        ``first_step_ms_max``, ``fallbacks`` and ``cut_short`` (counts).
    """
    steps = [1e3 * m["first_step_s"] for m in measured]
    return {
        "processes": len(measured),
        "import_s": float(np.median([m["import_s"] for m in measured])),
        "construct_s": float(np.median([m["construct_s"] for m in measured])),
        "initialize_s": float(np.median([m["initialize_s"] for m in measured])),
        "first_step_ms": steps,
        "first_step_ms_median": float(np.median(steps)),
        "first_step_ms_max": float(max(steps)),
        "fallbacks": int(sum(bool(m["fallback"]) for m in measured)),
        "cut_short": int(sum(bool(m["cut_short"]) for m in measured)),
    }


def _child(t_start: float) -> None:
    """In the fresh process: the spec from stdin, then import (timed from ``t_start``, the
    process's first statement), construction, ``initialize()``, one step; one JSON line out."""
    import warnings

    spec = BenchmarkSpec(**json.loads(sys.stdin.read()))
    sc = spec.build_scenario()
    t_import = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (the controller's own warnings are not this measurement)
        ctrl = spec.build_controller(sc)
        t_built = time.perf_counter()
        x0 = sc.initial_state()
        if spec.initialize:
            ctrl.initialize(0.0, x0)
        t_init = time.perf_counter()
        ctrl.step(0.0, x0)
        t_step = time.perf_counter()
    rec = ctrl.last
    print(json.dumps({
        "import_s": t_import - t_start, "construct_s": t_built - t_import,
        "initialize_s": t_init - t_built if spec.initialize else 0.0, "first_step_s": float(rec.thrust_s),
        "call_s": t_step - t_init, "fallback": bool(rec.fallback), "cut_short": bool(rec.cut_short),
        "fallback_reason": rec.fallback_reason,
    }))  # fmt: skip
