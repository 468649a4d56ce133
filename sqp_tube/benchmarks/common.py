"""Shared machinery of the benchmarks: runs, timing breakdown, percentiles, reports.

Timings come from the controller's step records (:mod:`sqp_tube.records`, all
``time.perf_counter_ns``). Per step, the benchmarks derive:

``total``        the whole step, ``total_s`` (P1 + P2 + bookkeeping);
``preparation``  ``preparation_s`` (all of Problem 1 + Problem 2's preparation);
``feedback``     ``feedback_s`` (the feedback phase: error state → thrust);
``thrust``       ``thrust_s``: the latency the caller saw, from the call's entry to the thrust
                 returned (``step()``, or ``feedback()`` after ``prepare()``);
``prepare_call`` ``prepare_call_s``: the latency of the ``prepare()`` call that prepared the
                 step (0 for ``step()``); ``call`` the longer of the two calls, what a step
                 budget bounds;
``p1``, ``p2``   ``p*_preparation_s + p*_feedback_s``;
``qp``           ``p1_qp_wall_s + p2_qp_wall_s``: wall time inside the back-ends'
                 ``solve`` calls (for ``qpsolvers:*`` this includes qpsolvers' own
                 per-call matrix conversions);
``qp_solver``    ``p1_qp_solver_s + p2_qp_solver_s``: what the solvers report;
``qp_update``    ``qp_update_s``: wall time inside the solvers' own data-update calls
                 (OSQP's ``update_data_vec`` / ``update_data_mat``, Clarabel's ``update``,
                 their matrix refactorisation included; our copies into their arrays are
                 ours);
``python``       ``total − qp − qp_update``: our Python (linearisation, data writes,
                 bookkeeping); ``python_with_update`` = ``total − qp`` (the measure of
                 this name before the updates were timed on their own);
``feedback_qp``  ``p2_qp_wall_s``, ``feedback_python`` = ``feedback − feedback_qp``;
``bookkeeping``  ``total − preparation − feedback``: the step record (slacks, cost,
                 plan copies; completed after the thrust), the nominal update, validation.

Percentiles are those of :data:`sqp_tube.metrics.LATENCY_PERCENTILES`, in ms.
"""

from __future__ import annotations

import ast
import dataclasses
import gc
import importlib.metadata
import json
import os
import resource
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from sqp_tube import provenance, scenarios
from sqp_tube.closed_loop import ClosedLoopSpec
from sqp_tube.config import TubeMPCConfig
from sqp_tube.markdown import fmt
from sqp_tube.markdown import markdown_table as md_table
from sqp_tube.metrics import percentiles_ms
from sqp_tube.simulation import SimResult, json_ready, simulate

__all__ = [
    "TARGETS",
    "BenchError",
    "BenchmarkSpec",
    "timing_columns",
    "percentiles_ms",
    "machine_load",
    "environment",
    "scenario_info",
    "run_closed_loop",
    "LoadMonitor",
    "wait_for_idle",
    "pooled_timing",
    "summarize_runs",
    "evaluate_targets",
    "write_json",
    "md_table",
    "fmt",
    "parse_settings",
]

#: Extra distributions recorded beside :data:`sqp_tube.provenance.LIBRARIES`.
EXTRA_LIBRARIES = ("proxsuite", "piqp", "daqp", "quadprog", "casadi", "threadpoolctl")

#: Latency targets of the project (ms, or a share), checked by :func:`evaluate_targets`.
TARGETS: dict[str, tuple[str, float]] = {
    "fastest_step_median_ms": ("step (P1+P2) median, fastest back-end", 0.3),
    "fastest_step_p99_ms": ("step (P1+P2) p99, fastest back-end", 0.6),
    "osqp_step_median_ms": ("step (P1+P2) median, OSQP", 0.5),
    "osqp_step_p99_ms": ("step (P1+P2) p99, OSQP", 1.0),
    "clarabel_soc_step_median_ms": ("step (P1+P2) median, Clarabel with exact cones", 1.2),
    "fastest_feedback_median_ms": ("feedback phase median, fastest back-end", 0.1),
    "fastest_feedback_p99_ms": ("feedback phase p99, fastest back-end", 0.25),
    "fastest_python_share": ("time outside the QP solvers' calls, fastest back-end", 0.3),
}


class BenchError(Exception):
    """A bad option or an unavailable piece (reported on stderr, exit code 2)."""


# ------------------------------------------------------------------------ timing
def call_latency(thrust_s, prepare_call_s):
    """A step's latency as the budget bounds it: its call that returned the thrust, or with
    the phases split the ``prepare()`` call that prepared it if that was longer (each call has
    the budget to itself; ``StepRecord.thrust_s``, ``prepare_call_s``: 0 for ``step()``).
    Scalars or arrays."""
    return np.maximum(thrust_s, prepare_call_s)


def timing_columns(columns: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The per-step timing breakdown (seconds) from step-record columns (module doc)."""
    c = {k: np.asarray(v, dtype=float) for k, v in columns.items() if k.endswith("_s")}
    qp = c["p1_qp_wall_s"] + c["p2_qp_wall_s"]
    update = c.get("qp_update_s", np.zeros_like(qp))
    thrust = c.get("thrust_s", c["total_s"])
    prepare_call = c.get("prepare_call_s", np.zeros_like(qp))
    return {
        "total": c["total_s"],
        "preparation": c["preparation_s"],
        "feedback": c["feedback_s"],
        "thrust": thrust,
        "prepare_call": prepare_call,
        "call": call_latency(thrust, prepare_call),
        "p1": c["p1_preparation_s"] + c["p1_feedback_s"],
        "p2": c["p2_preparation_s"] + c["p2_feedback_s"],
        "qp": qp,
        "qp_solver": c["p1_qp_solver_s"] + c["p2_qp_solver_s"],
        "p1_qp": c["p1_qp_wall_s"],
        "p2_qp": c["p2_qp_wall_s"],
        "qp_update": update,
        "python": c["total_s"] - qp - update,
        "lq": c.get("p1_lq_s", np.zeros_like(qp)) + c.get("p2_lq_s", np.zeros_like(qp)),
        "python_with_update": c["total_s"] - qp,
        "feedback_qp": c["p2_qp_wall_s"],
        "feedback_python": c["feedback_s"] - c["p2_qp_wall_s"],
        "bookkeeping": c["total_s"] - c["preparation_s"] - c["feedback_s"],
        "p2_preparation": c["p2_preparation_s"],
    }


# ------------------------------------------------------------------- environment
def machine_load() -> dict[str, float | int | None]:
    """``os.getloadavg()`` (1, 5, 15 min) and the number of logical cores."""
    try:
        one, five, fifteen = os.getloadavg()
    except OSError:  # pragma: no cover - not on every platform
        one = five = fifteen = float("nan")
    return {"load_1min": one, "load_5min": five, "load_15min": fifteen, "cpu_count": os.cpu_count()}


def _proc_stat() -> tuple[float, float] | None:
    """``(busy, total)`` jiffies of all cores from ``/proc/stat`` (Linux), else None."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            parts = fh.readline().split()
    except OSError:
        return None
    if not parts or parts[0] != "cpu":
        return None
    v = [float(x) for x in parts[1:]]
    idle = v[3] + (v[4] if len(v) > 4 else 0.0)  # idle + iowait
    total = sum(v[:8])  # user nice system idle iowait irq softirq steal (guest is inside user)
    return total - idle, total


class LoadMonitor:
    """CPU use of the machine and of this process over a measurement.

    ``stop()`` returns ``machine_busy_cores`` (average number of busy cores),
    ``own_cores`` (this process's CPU time / wall time) and ``others_cores``
    (their difference: what other programs used meanwhile).
    """

    def __init__(self) -> None:
        self._stat = _proc_stat()
        self._cpu = time.process_time()
        self._wall = time.perf_counter()

    def stop(self) -> dict[str, float | None]:
        wall = time.perf_counter() - self._wall
        own = (time.process_time() - self._cpu) / wall if wall > 0 else None
        stat = _proc_stat()
        busy = None
        cores = os.cpu_count() or 1
        if stat is not None and self._stat is not None and stat[1] > self._stat[1]:
            busy = cores * (stat[0] - self._stat[0]) / (stat[1] - self._stat[1])
        others = None if busy is None or own is None else max(busy - own, 0.0)
        return {"wall_s": wall, "machine_busy_cores": busy, "own_cores": own, "others_cores": others}


def wait_for_idle(max_wait_s: float, threshold_cores: float = 0.3, sample_s: float = 1.0) -> dict:
    """Wait (up to ``max_wait_s``) until other programs use less than ``threshold_cores``
    over a ``sample_s`` window; returns the last sample and the time waited."""
    t0 = time.perf_counter()
    while True:
        mon = LoadMonitor()
        time.sleep(sample_s)
        sample = mon.stop()
        waited = time.perf_counter() - t0
        others = sample["machine_busy_cores"]
        if others is None or others < threshold_cores or waited >= max_wait_s:
            return {
                "waited_s": waited,
                "busy_cores_before": others,
                "idle": others is not None and others < threshold_cores,
            }


def environment() -> dict:
    """Provenance (:func:`sqp_tube.provenance.gather`) plus solver libraries, load, GC."""
    info = provenance.gather()
    libs = dict(info.get("libraries") or {})
    for name in EXTRA_LIBRARIES:
        try:
            libs[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            libs[name] = None
    info["libraries"] = libs
    info["load"] = machine_load()
    info["gc_enabled"] = gc.isenabled()
    info["blas_threads_limit"] = _blas_limit()
    info["source_digest"] = source_digest()
    info["argv"] = list(sys.argv)
    info["env_blas"] = {k: os.environ.get(k) for k in ("OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    return info


def source_digest() -> str:
    """SHA-256 (first 16 hex digits) of the ``sqp_tube`` and ``solvers`` sources as they are
    on disk: with ``git_commit`` ending in ``-dirty``, it tells two runs' code apart."""
    import hashlib

    import solvers

    h = hashlib.sha256()
    for pkg in (FilePath(__file__).resolve().parents[1], FilePath(solvers.__file__).resolve().parent):
        for f in sorted(pkg.rglob("*.py")):
            h.update(str(f.relative_to(pkg.parent)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _blas_limit() -> int | None:
    """The BLAS thread count in force now (threadpoolctl), or None if unknown."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return None
    counts = [int(i.get("num_threads", 0)) for i in threadpool_info() if i.get("user_api") == "blas"]
    return min(counts) if counts else None


def scenario_info(sc: scenarios.Scenario) -> dict:
    """Name, duration, δ, α, ω̄ and description of a scenario."""
    return {
        "name": sc.name,
        "duration_s": sc.duration,
        "dt_s": sc.dt,
        "steps": sc.n_steps,
        "alpha": sc.alpha,
        "omega_bar": sc.omega_bar.tolist(),
        "description": sc.description,
    }


# --------------------------------------------------------------------------- runs
@dataclasses.dataclass(frozen=True)
class BenchmarkSpec(ClosedLoopSpec):
    """One closed-loop benchmark configuration: a :class:`~sqp_tube.closed_loop.ClosedLoopSpec`
    (scenario, controller, back-end, norm treatment, as for a campaign's
    :class:`sqp_tube.campaign.spec.RunSpec`) with the settings the benchmarks vary.

    ``norm_mode="auto"`` (the library's default) is resolved here as the
    controller resolves it — exact cones on a back-end that takes them, the cut
    elsewhere — so that labels and results name the treatment measured. Bad
    settings raise :class:`BenchError`.

    Attributes
    ----------
    prediction_hold : str
        ``TubeMPCConfig.prediction_hold``.
    steps : int or None
        Closed-loop steps (default: the scenario's duration).
    n1, n2 : int or None
        Horizons of Problems 1 and 2 (default: the configuration's; ``n2`` defaults to ``n1``).
    step_budget : float or None
        ``TubeMPCConfig.step_budget`` (s).
    cold_start : str
        ``TubeMPCConfig.cold_start`` (``"converge"``, the default, or ``"schedule"``).
    initialize : bool
        Whether the closed loop calls ``initialize()`` before the first step.
    p2_qp_start : str
        ``TubeMPCConfig.p2_qp_start`` (``"solver"``, the default, or ``"shifted"``).
    p2_lq_solve : bool
        ``TubeMPCConfig.p2_lq_solve`` (default True: Problem 2's Riccati solve first).
    paced : bool
        Each step called at its sampling instant in wall-clock time
        (:func:`sqp_tube.simulation.simulate` with ``paced=True``; default False: back-to-back).
    split : bool
        The phases called as a real-time-iteration loop calls them: ``feedback()`` at the
        measurement, ``prepare()`` of the next instant right after the thrust
        (:func:`sqp_tube.simulation.simulate` with ``split=True``; default False: ``step()``).
    """

    prediction_hold: str = "error_input"
    steps: int | None = None
    n1: int | None = None
    n2: int | None = None
    step_budget: float | None = None
    initialize: bool = False
    cold_start: str = "converge"
    p2_qp_start: str = "solver"
    p2_lq_solve: bool = True
    paced: bool = False
    split: bool = False

    def __post_init__(self) -> None:
        if self.norm_mode == "auto":
            import solvers

            try:
                cones = solvers.get(self.backend).supports_cones
            except (ValueError, ImportError) as exc:
                raise BenchError(f"unknown or unavailable back-end {self.backend!r}: {exc}") from None
            object.__setattr__(self, "norm_mode", "soc" if cones else "linearized")

    @property
    def label(self) -> str:
        horizon = "" if self.n1 is None else f" N={self.n1}/{self.n2}"
        budget = "" if self.step_budget is None else f" budget {self.step_budget * 1e3:g} ms"
        init = " initialize()" if self.initialize else ""
        cold = "" if self.cold_start == "converge" else f" cold start {self.cold_start}"
        start = "" if self.p2_qp_start == "solver" else f" P2 start {self.p2_qp_start}"
        riccati = "" if self.p2_lq_solve else " P2 back-end only"
        paced = " paced" if self.paced else ""
        split = " split" if self.split else ""
        return f"{self.backend} ({self.norm_mode}){horizon}{budget}{init}{cold}{start}{riccati}{paced}{split}"

    def config_changes(self) -> dict[str, Any]:
        """The norm treatment, the prediction hold, the step budget, the cold start, Problem 2's
        QP start and the horizons."""
        out = {
            **super().config_changes(), "prediction_hold": self.prediction_hold, "step_budget": self.step_budget,
            "cold_start": self.cold_start, "p2_qp_start": self.p2_qp_start, "p2_lq_solve": self.p2_lq_solve,
        }  # fmt: skip
        if self.n1 is not None:
            out.update(n1=self.n1, n2=self.n2 if self.n2 is not None else self.n1)
        return out

    def build_scenario(self) -> scenarios.Scenario:
        """The scenario, shortened to :attr:`steps` steps if set."""
        try:
            sc = self.base_scenario()
        except ValueError as exc:
            raise BenchError(str(exc)) from None
        if self.steps is not None:
            if self.steps < 2:
                raise BenchError(f"--steps must be at least 2, got {self.steps}")
            sc = sc.replace(duration=self.steps * sc.dt)
        return sc

    def build_config(self, sc: scenarios.Scenario) -> TubeMPCConfig:
        try:
            return super().build_config(sc)
        except ValueError as exc:
            raise BenchError(f"bad controller configuration: {exc}") from None

    def build_controller(self, sc: scenarios.Scenario, params=None):
        try:
            return super().build_controller(sc, params)  # a bad configuration: BenchError from build_config
        except (ValueError, TypeError, NotImplementedError) as exc:
            raise BenchError(f"cannot build the controller for {self.label}: {exc}") from None


def thread_usage() -> tuple[int, int]:
    """(involuntary context switches, page faults) of the calling thread so far."""
    r = resource.getrusage(resource.RUSAGE_THREAD)
    return r.ru_nivcsw, r.ru_minflt + r.ru_majflt


class StepCPU:
    """The calling thread's CPU time, involuntary context switches and page faults of each
    of the first ``steps`` steps of ``ctrl``, measured around its calls (``thread_time_ns``,
    ``getrusage``: ~2 µs per call, outside the step's own timing) into preallocated arrays
    (a soak's memory verdict must not see them grow). The step's wall time minus its CPU
    time is time the thread was not running: preempted by another task (a context switch)
    or, without one, the virtual CPU stopped (measured on the 2-core VM: gaps of 2–4 ms with
    0.03 ms of CPU time and no switch).

    A step is the call that returns its thrust (``step()`` or ``feedback()``); with the
    phases split, also the ``prepare()`` call before it, which prepared it. Its entry is the
    longer of the two by wall time, the call the budget checks take
    (:func:`timing_columns`' ``call``). A call made inside another (``step()`` calls
    ``feedback()``) is the outer call's."""

    def __init__(self, ctrl, steps: int) -> None:
        self.cpu_s = np.zeros(steps)
        self.switches = np.zeros(steps, dtype=np.int32)
        self.faults = np.zeros(steps, dtype=np.int32)
        self.count = 0
        self._steps = steps
        self._depth = 0
        self._prepared: tuple[int, int, int, int] | None = None  # (wall, CPU ns, switches, faults)
        for name in ("step", "feedback"):
            setattr(ctrl, name, self._timed(getattr(ctrl, name), thrust=True))  # (this instance only)
        if callable(getattr(ctrl, "prepare", None)):
            ctrl.prepare = self._timed(ctrl.prepare, thrust=False)

    def _timed(self, call, thrust: bool):
        def timed(*args, **kwargs):
            if self._depth:  # (inside an outer call: that call's)
                return call(*args, **kwargs)
            self._depth = 1
            (s0, f0), c0, w0 = thread_usage(), time.thread_time_ns(), time.perf_counter_ns()
            try:
                return call(*args, **kwargs)
            finally:
                wall, cpu = time.perf_counter_ns() - w0, time.thread_time_ns() - c0
                s1, f1 = thread_usage()
                self._depth = 0
                self._took((wall, cpu, s1 - s0, f1 - f0), thrust)

        return timed

    def _took(self, usage: tuple[int, int, int, int], thrust: bool) -> None:
        if not thrust:  # (a prepare(): kept for the step it prepared)
            self._prepared = usage
            return
        k = self.count
        prepared, self._prepared = self._prepared, None
        if prepared is not None and prepared[0] > usage[0]:
            usage = prepared
        if k < self._steps:
            self.cpu_s[k], self.switches[k], self.faults[k] = usage[1] * 1e-9, usage[2], usage[3]
            self.count = k + 1


#: Why a step ended beyond the budget's allowance (:func:`miss_cause`).
MISS_CAUSES = {
    "preempted": "another task ran on the controller's CPU during the step (involuntary context switch)",
    "not running": (
        "the step's CPU time (the thread's, measured around the step) was within the budget + allowance; "
        "the rest of its wall time the thread was not running, and no task of this machine took its CPU "
        "(no context switch): the virtual CPU was stopped (the host, or interrupts)"
    ),
    "stalled in a QP": (
        "a QP solve ended more than 0.1 ms past its time limit, which the solver checks after every "
        "iteration of a few microseconds, and the step's CPU time was beyond the allowance too"
    ),
    "slow CPU": (
        "the step's CPU time was beyond the budget + allowance without a context switch, and its "
        "fixed-size work — Problem 2's preparation, the same linearisation and data update at every "
        "step — or the fixed CPU probe run right after the step took at least twice its median: the "
        "same code ran slower, which points at the processor (the host's load, which this machine's "
        "CPU counters do not show) rather than at work of ours that the budget does not bound"
    ),
    "slow outside the QPs": (
        "the step's own code outside the solvers took far longer than its median, without a context "
        "switch, while its fixed-size work and the CPU probe after it did not: a stall of the process, "
        "or work of ours that the budget does not bound"
    ),
    "QP within its limit": "the QPs ran within the limits they were given: the budget's reserves were too small",
}
#: A QP that ends this long past its time limit (s) did not run for most of it: the
#: solvers check their limit after every iteration, which takes microseconds here.
GAP_OVERRUN_S = 0.1e-3
#: A step whose fixed-size work or CPU probe (:func:`fixed_work_ratio`) took at least this
#: multiple of its median ran on a slow processor ("slow CPU"). Measured on the 2-core VM,
#: 100 000 budgeted steps on OSQP: each of the 13 steps whose own CPU time was beyond the
#: allowance without a context switch had the probe after it at 2.4–4.4 times its median
#: and Problem 2's preparation at 1.5–7.4 times (bench/README.md, "bench soak").
SLOW_CPU_RATIO = 2.0


#: The CPU probe's work (:func:`cpu_probe`): this many 6 × 6 matrix-vector products.
PROBE_PRODUCTS = 20
_PROBE_A = np.arange(36.0).reshape(6, 6) / 100.0


def cpu_probe() -> float:
    """The wall time (s) of a fixed piece of work of the controller step's kind —
    :data:`PROBE_PRODUCTS` small numpy products in a Python loop, about 20 µs — run now. A
    soak runs it after every step, outside the step's timing: a step beyond the budget after
    which the probe, too, took a multiple of its median ran on a slow processor, whatever
    the controller did."""
    v = np.ones(6)
    a = _PROBE_A
    t0 = time.perf_counter_ns()
    for _ in range(PROBE_PRODUCTS):
        v = a @ v
    return (time.perf_counter_ns() - t0) * 1e-9


def fixed_work_ratio(seconds: np.ndarray, i: int) -> float | None:
    """How many times its median (over the steps that ran it) a fixed-size piece of work
    took at step ``i``: Problem 2's preparation, the same linearisation and data update at
    every step, or the CPU probe after the step (:func:`cpu_probe`). None if step ``i`` did
    not run it (Problem 2 is not prepared during a budgeted cold start)."""
    work = np.asarray(seconds, dtype=float)
    done = work > 0.0
    if not done[i]:
        return None
    return float(work[i] / np.median(work[done]))


def miss_cause(
    switches: int, overrun_s: float | None, slowest: str, cpu_s: float | None = None, limit_s: float | None = None,
    fixed_ratio: float | None = None, probe_ratio: float | None = None,
) -> str:  # fmt: skip
    """Why a step ended beyond the budget's allowance (:data:`MISS_CAUSES`), from what was
    measured inside it: the involuntary context switches, how far a QP ran past its limit
    (None: not measured), the part furthest over its median (:func:`slowest_part`), the
    thread's CPU time ``cpu_s`` against the budget + allowance ``limit_s`` — within it, the
    step's own work fitted and the rest was time not running — and how many times its median
    the step's fixed-size work took (:func:`fixed_work_ratio`) and the CPU probe run after the
    step (:func:`cpu_probe`; None: not measured)."""
    if switches > 0:
        return "preempted"
    if cpu_s is not None and limit_s is not None and cpu_s <= limit_s:
        return "not running"
    if max(fixed_ratio or 0.0, probe_ratio or 0.0) >= SLOW_CPU_RATIO:
        return "slow CPU"
    if overrun_s is not None and overrun_s > GAP_OVERRUN_S:
        return "stalled in a QP"
    if slowest == "outside the QPs":
        return "slow outside the QPs"
    return "QP within its limit"


def miss_usage(
    total_s: float, cpu_s: float | None, switches: int | None, overrun_s: float | None, slowest: str, limit_s: float,
    fixed_ratio: float | None = None, probe_ratio: float | None = None,
) -> dict:  # fmt: skip
    """A step beyond the budget's allowance: its own CPU time and the time it was not
    running (ms; None if not measured), how many times its median its fixed-size work and
    the CPU probe after it took (:func:`fixed_work_ratio`, :func:`cpu_probe`) and its cause
    (:func:`miss_cause`; None without the context switches)."""
    cause = None
    if switches is not None:
        cause = miss_cause(switches, overrun_s, slowest, cpu_s, limit_s, fixed_ratio, probe_ratio)
    return {
        "cpu_ms": None if cpu_s is None else cpu_s * 1e3,
        "not_running_ms": None if cpu_s is None else max(total_s - cpu_s, 0.0) * 1e3,
        "fixed_work_ratio": fixed_ratio,
        "probe_ratio": probe_ratio,
        "cause": cause,
    }


def cpu_summary(cpu_s, limit_s: float) -> dict:
    """The steps' own CPU time (:class:`StepCPU`; s per step, or None if not measured): its
    max and p99.9 (ms) and how many steps it put beyond ``limit_s`` (the budget + allowance).
    Steps beyond the limit in wall time but not in CPU time were not running for the rest."""
    if cpu_s is None or not len(cpu_s):
        return {"cpu_max_ms": None, "cpu_p999_ms": None, "cpu_beyond_allowance": None}
    cpu = np.asarray(cpu_s, dtype=float)
    return {
        "cpu_max_ms": float(cpu.max() * 1e3),
        "cpu_p999_ms": float(np.percentile(cpu, 99.9) * 1e3),
        "cpu_beyond_allowance": int(np.sum(cpu > limit_s)),
    }


def run_closed_loop(spec: BenchmarkSpec, repeats: int = 1, prime_steps: int = 10) -> list[SimResult]:
    """``repeats`` closed-loop runs of ``spec`` (a fresh controller each time), each with
    its steps' CPU time and context switches (:class:`StepCPU`, as ``res.step_cpu``).

    Before them, ``prime_steps`` untimed steps on a throw-away controller load
    the solver libraries and warm the caches (lazy imports, first factorisation
    code paths), so that the first timed run is not penalised for them.
    """
    sc = spec.build_scenario()
    if prime_steps > 0:
        prime = sc.replace(duration=min(prime_steps, sc.n_steps) * sc.dt)
        simulate(spec.build_controller(prime), prime, initialize=spec.initialize)
    results = []
    for _ in range(max(1, repeats)):
        ctrl = spec.build_controller(sc)
        cpu = StepCPU(ctrl, sc.n_steps)
        mon = LoadMonitor()
        res = simulate(ctrl, sc, initialize=spec.initialize, paced=spec.paced, split=spec.split)
        res.bench_cpu = mon.stop()  # type: ignore[attr-defined]  # CPU use during this run
        res.step_cpu = cpu  # type: ignore[attr-defined]
        results.append(res)
    return results


def _pooled(results: Sequence[SimResult], name: str, warmup: int) -> np.ndarray:
    return np.concatenate([np.asarray(r.columns[name], dtype=float)[warmup:] for r in results])


def pooled_timing(results: Sequence[SimResult], warmup: int) -> dict[str, np.ndarray]:
    """:func:`timing_columns` of every run, the first ``warmup`` steps of each left out,
    concatenated (seconds)."""
    per_run = [timing_columns(r.columns) for r in results]
    return {key: np.concatenate([t[key][warmup:] for t in per_run]) for key in per_run[0]}


def summarize_runs(spec: BenchmarkSpec, results: Sequence[SimResult], warmup: int) -> dict:
    """Latency distribution (pooled over the runs, the first ``warmup`` steps of each
    excluded), shares, iterations, deadline misses, and the closed-loop metrics."""
    if warmup < 0:
        raise BenchError(f"--warmup must be >= 0, got {warmup}")
    n = results[0].n_steps
    if warmup >= n:
        raise BenchError(f"--warmup ({warmup}) must be smaller than the number of steps ({n})")
    timing = pooled_timing(results, warmup)
    total, python = timing["total"], timing["python"]
    dt = results[0].dt
    m0 = results[0].metrics()
    costs = [r.metrics()["closed_loop_cost"] for r in results]
    it1, it2 = _pooled(results, "p1_iterations", warmup), _pooled(results, "p2_iterations", warmup)
    lq1 = _pooled(results, "p1_lq", warmup) if all("p1_lq" in r.columns for r in results) else None
    lq2 = _pooled(results, "p2_lq", warmup) if all("p2_lq" in r.columns for r in results) else None
    cold = [float(timing_columns(r.columns)["total"][0] * 1e3) for r in results]
    return {
        "label": spec.label,
        "backend": spec.backend,
        "controller_backend": results[0].backend,
        "norm_mode": spec.norm_mode,
        "prediction_hold": spec.prediction_hold,
        "cold_start": spec.cold_start,
        "p2_qp_start": spec.p2_qp_start,
        "p2_lq_solve": spec.p2_lq_solve,
        "paced": spec.paced,
        "split": spec.split,
        "n1": spec.n1 if spec.n1 is not None else TubeMPCConfig().n1,
        "n2": spec.n2 if spec.n2 is not None else (spec.n1 or TubeMPCConfig().n2),
        "repeats": len(results),
        "steps_per_run": n,
        "warmup_excluded_per_run": warmup,
        "steps_timed": int(total.size),
        "latency_ms": {key: percentiles_ms(v) for key, v in timing.items()},
        "python_share": float(np.sum(python) / np.sum(total)) if np.sum(total) > 0 else None,
        "python_share_median_step": float(np.median(python / total)) if total.size else None,
        "python_share_with_update": (
            float(np.sum(timing["python_with_update"]) / np.sum(total)) if np.sum(total) > 0 else None
        ),
        "qp_share": float(np.sum(timing["qp"]) / np.sum(total)) if np.sum(total) > 0 else None,
        # the same share with our own Riccati solves counted as QP solver time, not as ours
        "python_share_lq_as_solver": (
            float(np.sum(python - timing["lq"]) / np.sum(total)) if np.sum(total) > 0 else None
        ),
        "deadline_s": dt,
        "deadline_misses": int(np.sum(total > dt)),
        **budget_misses(spec.step_budget, results),
        "cold_first_step_ms": cold,
        "qp_iterations": {
            "p1_median": float(np.median(it1)),
            "p1_max": int(np.max(it1)),
            "p2_median": float(np.median(it2)),
            "p2_max": int(np.max(it2)),
            # Problem 1's QPs solved by the Riccati recursion, without the back-end (timed steps)
            "p1_lq": None if lq1 is None else int(np.sum(lq1.astype(bool))),
            "p2_lq": None if lq2 is None else int(np.sum(lq2.astype(bool))),
        },
        "closed_loop_cost": costs[0],
        "closed_loop_cost_runs": costs,
        "fallbacks": int(sum(r.fallbacks for r in results)),
        "fallbacks_per_run": [r.fallbacks for r in results],
        "max_slack": m0["max_slack"],
        "max_slack_excl0": m0["max_slack_excl0"],
        "tube_containment_share": m0["tube_containment_share"],
        "thrust_within_limits": m0["thrust_within_limits"],
        "rms_after_2s": [m0["rms_x_e_after_2s"], m0["rms_y_e_after_2s"], m0["rms_psi_e_after_2s"]],
        "p1_status_counts": m0["p1_status_counts"],
        "p2_status_counts": m0["p2_status_counts"],
        "wall_time_s": float(sum(r.wall_time_s for r in results)),
        "cpu_during_runs": [getattr(r, "bench_cpu", None) for r in results],
        "others_cores_max": _max_others(results),
    }


#: Allowance (s) over the step budget within which a step is not counted a miss.
BUDGET_ALLOWANCE_S = 0.2e-3


#: Steps beyond the budget's allowance listed per configuration (the count is complete).
MISSES_LISTED = 20


def step_parts(p1_qp: np.ndarray, p2_qp: np.ndarray, total: np.ndarray) -> dict[str, np.ndarray]:
    """A step's time in the parts a budget miss is attributed to (s, per step): the two
    QPs' wall times and the rest ("outside the QPs", the back-ends' data updates included)."""
    return {"P1 QP": p1_qp, "P2 QP": p2_qp, "outside the QPs": total - p1_qp - p2_qp}


def slowest_part(parts: Mapping[str, np.ndarray], medians: Mapping[str, float], i: int) -> tuple[str, float]:
    """The part (:func:`step_parts`) of step ``i`` furthest over its median, and by how much (s)."""
    excess = {name: float(v[i] - medians[name]) for name, v in parts.items()}
    part = max(excess, key=excess.get)
    return part, excess[part]


def budget_misses(budget: float | None, results: Sequence[SimResult]) -> dict:
    """Steps over the step budget, all steps (the first included), by the latency of the call
    that returned each thrust (``StepRecord.thrust_s``: what the budget bounds) or, with the
    phases split, of the step's ``prepare()`` call if that was longer: the count over
    the budget, the count over budget + :data:`BUDGET_ALLOWANCE_S`, the largest step, and each
    step beyond the allowance (the first :data:`MISSES_LISTED`) with where its time went:
    its phases, its QPs' wall times against their medians over the runs, its fallback
    reason, the CPU other programs used during its run and, for runs of
    :func:`run_closed_loop`, its own CPU time, the time it was not running and the cause
    (:func:`miss_cause`)."""
    if budget is None:
        return {"step_budget_s": None}
    cols = [timing_columns(r.columns) for r in results]
    # the calls' latencies: what the budget bounds (in these closed loops each call completes
    # the record before it, as in a loop that reads none: simulate())
    total = np.concatenate([c["call"] for c in cols])
    parts = [step_parts(c["p1_qp"], c["p2_qp"], c["call"]) for c in cols]
    med = {name: float(np.median(np.concatenate([p[name] for p in parts]))) for name in parts[0]}
    beyond = []
    limit = budget + BUDGET_ALLOWANCE_S
    for run, (res, c) in enumerate(zip(results, cols, strict=True)):
        step_cpu = getattr(res, "step_cpu", None)
        for k in np.flatnonzero(c["call"] > limit)[: MISSES_LISTED - len(beyond)]:
            part, excess = slowest_part(parts[run], med, k)
            cpu_s = float(step_cpu.cpu_s[k]) if step_cpu is not None and k < step_cpu.count else None
            switches = int(step_cpu.switches[k]) if cpu_s is not None else None
            beyond.append({
                "run": run, "step": int(k), "ms": float(c["call"][k] * 1e3),
                "preparation_ms": float(c["preparation"][k] * 1e3), "feedback_ms": float(c["feedback"][k] * 1e3),
                "p1_qp_ms": float(c["p1_qp"][k] * 1e3), "p2_qp_ms": float(c["p2_qp"][k] * 1e3),
                "qp_update_ms": float(c["qp_update"][k] * 1e3),
                "slowest_part": part, "slowest_part_excess_ms": excess * 1e3,
                "fallback_reason": res.records[k].fallback_reason if k < len(res.records) else "",
                "others_cores": (getattr(res, "bench_cpu", None) or {}).get("others_cores"),
                "involuntary_switches": switches,
                **miss_usage(float(c["call"][k]), cpu_s, switches, None, part, limit,
                             fixed_work_ratio(c["p2_preparation"], int(k))),
            })  # fmt: skip
    return {
        "budget_beyond_allowance": beyond,
        "step_budget_s": budget,
        "budget_misses": int(np.sum(total > budget)),
        "budget_misses_beyond_allowance": int(np.sum(total > budget + BUDGET_ALLOWANCE_S)),
        "budget_max_step_ms": float(np.max(total) * 1e3),
        **{f"budget_{k}": v for k, v in cpu_summary(_step_cpu(results), limit).items()},
        "budget_p999_step_ms": float(np.percentile(total, 99.9) * 1e3),
        "budget_median_step_ms": float(np.median(total) * 1e3),
        "cut_short_steps": int(sum(np.sum(r.columns["cut_short"]) for r in results)),
    }


def _step_cpu(results: Sequence[SimResult]) -> np.ndarray | None:
    """Every step's own CPU time (s) of runs of :func:`run_closed_loop`, concatenated (None
    if a run was not measured)."""
    parts = [getattr(r, "step_cpu", None) for r in results]
    if not parts or any(p is None for p in parts):
        return None
    return np.concatenate([p.cpu_s[: p.count] for p in parts])


def _max_others(results: Sequence[SimResult]) -> float | None:
    vals = [(getattr(r, "bench_cpu", None) or {}).get("others_cores") for r in results]
    vals = [v for v in vals if v is not None]
    return max(vals) if vals else None


def qp_settings_record(spec: BenchmarkSpec) -> dict:
    """The QP settings used (controller config + a back-end's fixed options)."""
    sc = spec.build_scenario()
    cfg = spec.build_config(sc)
    out: dict[str, Any] = {"qp": cfg.qp_settings(), "sqp_iterations": cfg.sqp_iterations}
    if spec.backend == "osqp":
        from solvers.osqp_ import MPC_DEFAULTS

        out["osqp_fixed_options"] = dict(MPC_DEFAULTS)
    if spec.backend == "clarabel":
        from solvers.clarabel_ import UPDATE_SAFE

        out["clarabel_forced_options"] = dict(UPDATE_SAFE)
    return out


# ------------------------------------------------------------------------ targets
def evaluate_targets(runs: Sequence[Mapping[str, Any]]) -> list[dict]:
    """Each target of :data:`TARGETS` against the runs (``None`` where no run applies).

    The *fastest back-end* is the run with the smallest median step among the
    runs without fallbacks (all runs if every run had one).
    """
    if not runs:
        return []
    clean = [r for r in runs if r["fallbacks"] == 0] or list(runs)
    fastest = min(clean, key=lambda r: r["latency_ms"]["total"]["median"])
    osqp = [r for r in runs if r["backend"] == "osqp" and r["norm_mode"] == "linearized"]
    o = osqp[0] if osqp else None
    soc = [r for r in runs if r["backend"] == "clarabel" and r["norm_mode"] == "soc"]
    c = soc[0] if soc else None
    values = {
        "fastest_step_median_ms": (fastest, fastest["latency_ms"]["total"]["median"]),
        "fastest_step_p99_ms": (fastest, fastest["latency_ms"]["total"]["p99"]),
        "osqp_step_median_ms": (o, None if o is None else o["latency_ms"]["total"]["median"]),
        "osqp_step_p99_ms": (o, None if o is None else o["latency_ms"]["total"]["p99"]),
        "clarabel_soc_step_median_ms": (c, None if c is None else c["latency_ms"]["total"]["median"]),
        "fastest_feedback_median_ms": (fastest, fastest["latency_ms"]["feedback"]["median"]),
        "fastest_feedback_p99_ms": (fastest, fastest["latency_ms"]["feedback"]["p99"]),
        "fastest_python_share": (fastest, fastest["python_share"]),
    }
    out = []
    for key, (what, limit) in TARGETS.items():
        run, value = values[key]
        out.append(
            {
                "target": key,
                "what": what,
                "limit": limit,
                "value": value,
                "run": None if run is None else run["label"],
                "met": None if value is None else bool(value <= limit),
            }
        )
    return out


def targets_markdown(targets: Sequence[Mapping[str, Any]]) -> str:
    """The targets as a Markdown table."""
    rows = []
    for t in targets:
        share = "share" in t["target"]
        unit = "" if share else " ms"
        value = "n/a" if t["value"] is None else (f"{100 * t['value']:.0f} %" if share else f"{t['value']:.3f} ms")
        limit = f"{100 * t['limit']:.0f} %" if share else f"{t['limit']:g}{unit}"
        met = "n/a" if t["met"] is None else ("met" if t["met"] else "**not met**")
        rows.append([t["what"], f"≤ {limit}", value, met, t["run"] or "n/a"])
    return md_table(["target", "limit", "measured", "status", "run"], rows)


# ------------------------------------------------------------------------ writing
def write_json(path: FilePath, payload: Mapping[str, Any]) -> FilePath:
    """Write ``payload`` (made JSON-ready) to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(json_ready(dict(payload)), fh, indent=2)
        fh.write("\n")
    return path


def environment_markdown(env: Mapping[str, Any], load_after: Mapping[str, Any] | None = None) -> str:
    """Provenance bullet list plus the machine load before (and after) the run."""
    lines = [provenance.to_markdown(dict(env))]
    ld = env.get("load") or {}
    text = f"- load (1/5/15 min) before: {fmt(ld.get('load_1min'), '.2f')} / {fmt(ld.get('load_5min'), '.2f')}"
    text += f" / {fmt(ld.get('load_15min'), '.2f')}"
    if load_after:
        text += f"; after: {fmt(load_after.get('load_1min'), '.2f')} (includes this benchmark)"
    lines.append(text)
    lines.append(
        f"- sources (sqp_tube + solvers) digest: {env.get('source_digest')}; BLAS threads during the run: "
        f"{env.get('blas_threads_limit') or 'library default'}"
    )
    return "\n".join(lines)


def print_warning(message: str | None) -> None:
    if message:
        print(f"sqp-tube bench: warning: {message}", file=sys.stderr)


def now() -> float:
    return time.perf_counter()


def parse_settings(text: str, flag: str = "--set") -> dict[str, Any]:
    """``"NAME=V,NAME=V"`` (a benchmark's ``--set`` value) → settings: each value a Python
    literal (``1.4``, ``25``, ``True``; ``true`` / ``false`` too), else the string itself
    (``qdldl``). An item without ``=`` is an error naming ``flag``."""
    out: dict[str, Any] = {}
    for item in text.split(","):
        name, _, value = item.partition("=")
        name, value = name.strip(), value.strip()
        if not name or not value:
            raise SystemExit(f"{flag}: expected NAME=VALUE[,NAME=VALUE...], got {item!r}")
        if value.lower() in ("true", "false"):
            out[name] = value.lower() == "true"
            continue
        try:
            out[name] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[name] = value
    return out
