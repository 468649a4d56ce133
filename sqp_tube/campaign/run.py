"""One campaign run: a :class:`~sqp_tube.campaign.spec.RunSpec` in, one flat result row out.

:func:`execute` rebuilds everything from the run's parameters — the scenario
with the drawn initial error and random disturbance, the mismatched plant, a
fresh controller from the ``sqp-tube`` registry — simulates, and returns the
parameters and metrics as one flat dictionary. It shares nothing between calls
(no caches, no globals written), which is what makes a run's result the same in
any process, on any executor. It is a module-level function so that process
pools and Dask can pickle it by reference.

A run that raises is not lost: its row has ``status = "error"`` and the
message, and no metrics.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import socket
import time
import traceback
import warnings
from typing import Any

import numpy as np

from sqp_tube.campaign.spec import PERTURBED_PARAMETERS, RunSpec
from sqp_tube.health import ControllerDegraded

__all__ = ["NONDETERMINISTIC_PREFIXES", "build", "execute", "flatten_metrics", "deterministic_part"]

#: Columns whose values depend on the machine and its load (timings, where it ran):
#: everything else in a row is a function of the run's parameters.
NONDETERMINISTIC_PREFIXES = ("latency_", "wall_time_s", "run_wall_s", "run_cpu_s", "deadline_misses", "worker")

_SKIP = {"scenario", "controller", "backend", "dt", "duration_s"}
_LATENCY_KEYS = ("median", "p90", "p99", "p99.9", "max")


def build(run: RunSpec):
    """``(controller, scenario, plant)`` of ``run``, freshly constructed.

    The controller keeps the nominal :class:`~sqp_tube.params.AUVParams`; the
    plant's are perturbed by the run's mismatch factors. Its configuration is the
    scenario's with the run's ``norm_mode``, ``qp_time_limit`` and ``config`` changes.
    """
    from sqp_tube.disturbances import BoundedRandom
    from sqp_tube.params import AUVParams
    from sqp_tube.plant import Plant

    base = run.base_scenario()
    disturbance = BoundedRandom(
        np.array(run.disturbance_bound),
        seed=int(run.disturbance_seed),
        bandwidth=run.disturbance_bandwidth,
        n_modes=int(run.disturbance_modes),
        name=f"bounded_random[{run.disturbance_seed}]",
    )
    sc = base.replace(
        duration=float(run.duration),
        initial_error=np.array(run.initial_error, dtype=float),
        disturbance=disturbance,
        omega_bar=np.array(base.omega_bar),  # what the controller is told: the scenario's ω̄
    )
    nominal = AUVParams()
    plant_params = dataclasses.replace(
        nominal, **{n: getattr(nominal, n) * f for n, f in zip(PERTURBED_PARAMETERS, run.mismatch, strict=True)}
    )
    plant = Plant(plant_params, sc.disturbance, sc.plant_substeps)
    controller = run.build_controller(sc, nominal)  # RunSpec.config_changes: norm_mode, qp_time_limit, config
    return controller, sc, plant


def flatten_metrics(metrics: dict) -> dict[str, Any]:
    """:meth:`SimResult.metrics` as flat scalar columns.

    Latency dictionaries become ``latency_total_ms_median`` …; status counts a JSON
    string; the derived ``rms_position_m = sqrt(rms_x_e² + rms_y_e²)`` (the RMS of
    the position error ``‖(x_e, y_e)‖``), overall and after the approach stage.
    """
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        if key in _SKIP:
            continue
        if isinstance(value, dict) and key.startswith("latency_"):
            for q in _LATENCY_KEYS:
                out[f"{key}_{q}"] = value.get(q)
        elif isinstance(value, dict):
            out[key] = json.dumps(value, sort_keys=True)
        elif isinstance(value, float) and not math.isfinite(value):
            out[key] = None
        else:
            out[key] = value
    out["controller_name"] = metrics.get("controller")
    out["backend_name"] = metrics.get("backend")
    for suffix in ("", "_after_2s"):
        rx, ry = metrics.get(f"rms_x_e{suffix}"), metrics.get(f"rms_y_e{suffix}")
        out[f"rms_position{suffix}_m"] = None if rx is None or ry is None else math.hypot(rx, ry)
    return out


def execute(run: RunSpec) -> dict[str, Any]:
    """Simulate ``run`` and return its row: the run's parameters, ``status``
    (``"ok"`` / ``"error"``), ``error`` (message or ``""``), the metrics of
    :func:`flatten_metrics`, ``run_wall_s`` and ``run_cpu_s`` (wall and CPU time of
    the run in its process) and ``worker`` (host:pid).

    Parameters
    ----------
    run : RunSpec
        One run of the plan.
    """
    from sqp_tube.simulation import json_ready, simulate

    row = run.to_row()
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        controller, sc, plant = build(run)
        with warnings.catch_warnings():  # the row says it: fallbacks, fallback_share, degraded
            warnings.simplefilter("ignore", ControllerDegraded)
            result = simulate(controller, sc, plant=plant)
        row.update(status="ok", error="")
        row.update(flatten_metrics(result.metrics()))
    except Exception as exc:  # noqa: BLE001 - one failing run must not end a campaign
        last = traceback.format_exception_only(type(exc), exc)[-1].strip()
        row.update(status="error", error=last)
    row["run_wall_s"] = time.perf_counter() - t0
    row["run_cpu_s"] = time.process_time() - c0
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return json_ready(row)  # plain Python values, NaN as None: storable as JSON


def deterministic_part(row: dict) -> dict:
    """``row`` without the columns of :data:`NONDETERMINISTIC_PREFIXES` (what must be
    identical whatever the executor).

    Parameters
    ----------
    row : dict
        A row of :func:`execute`.
    """
    return {k: v for k, v in row.items() if not k.startswith(NONDETERMINISTIC_PREFIXES)}
