"""Closed-loop simulation: a controller, a scenario's plant, and everything recorded.

:func:`simulate` runs the loop of design §11: from ``x0 = scenario.initial_state()``,
for ``k = 0 … n−1`` with ``t = kδ``: ``τ = controller.step(t, x)``, record, and
``x ← plant.step(x, τ, t, δ)`` (thrust held over the interval). The result holds
the trajectories as arrays (one row per sampling instant), copies of the step
records and the step-record columns, and computes its metrics
(:mod:`sqp_tube.metrics`).

Any controller with the ``TubeMPC`` interface works: ``reset()``,
``step(t, x) -> τ``, ``last`` (a :class:`~sqp_tube.records.StepRecord`),
``config``, ``params``, ``path``, ``name``, ``backend_name``. Fields a controller
does not fill stay at their defaults: no ``nominal_state`` gives NaN nominal
states, no ``tube_plan`` gives NaN tube sizes (and no containment metric).
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from sqp_tube import metrics as _metrics
from sqp_tube.config import TubeMPCConfig
from sqp_tube.model import error_state
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.plant import Plant
from sqp_tube.progress import progress_bar
from sqp_tube.records import (
    ERROR_STATE_NAMES,
    NOMINAL_STATE_NAMES,
    SCALAR_FIELDS,
    STATE_NAMES,
    STATUS_FIELDS,
    THRUST_NAMES,
    History,
    StepRecord,
    require_pandas,
)
from sqp_tube.scenarios import Scenario

__all__ = ["SimResult", "simulate", "simresult_columns", "closed_loop_call"]

_ARRAYS = (
    "times",
    "states",
    "error_states",
    "thrust",
    "disturbance",
    "error_inputs",
    "nominal_states",
    "tube_sizes",
    "tube_distances",
)
_SETTINGS = ("tau_min", "tau_max", "cost_Q", "cost_R", "Qbar")
#: Disturbance components ``ω = [ω_u, ω_v, ω_r]`` (N, N, N m).
DISTURBANCE_NAMES: tuple[str, ...] = ("omega_u", "omega_v", "omega_r")
#: Error-input components ``U = [U_u, U_v, U_r]``.
ERROR_INPUT_NAMES: tuple[str, ...] = ("U_u", "U_v", "U_r")
_BOOL_COLUMNS = frozenset(f.name for f in fields(StepRecord) if f.type == "bool")


def simresult_columns(columns: Sequence[str] = (*SCALAR_FIELDS, *STATUS_FIELDS)) -> list[str]:
    """Column names of :meth:`SimResult.to_pandas`, in order.

    Parameters
    ----------
    columns : sequence of str, optional
        The step-record columns of the result (default: all of them, as
        :func:`simulate` records them).
    """
    head = [
        "t",
        *STATE_NAMES,
        *ERROR_STATE_NAMES,
        *THRUST_NAMES,
        *DISTURBANCE_NAMES,
        *ERROR_INPUT_NAMES,
        *NOMINAL_STATE_NAMES,
        "tube_size",
        "tube_distance",
    ]
    return head + [c for c in columns if c not in head]


@dataclass
class SimResult:
    """A closed-loop run. ``n`` steps; index ``k`` is the instant ``t_k = kδ``.

    Attributes
    ----------
    scenario, controller, backend : str
        Names of the scenario, the controller (``"tube"``) and its QP back-end.
    dt, duration : float
        δ and the simulated time ``n δ`` (s).
    times : ndarray, shape (n,)
        Sampling instants ``t_k`` at which the controller was called.
    states : ndarray, shape (n + 1, 6)
        Vehicle states ``x(t_k)``, k = 0 … n (the last is the final state).
    error_states : ndarray, shape (n + 1, 6)
        ``X̃_e(t_k)`` = :func:`sqp_tube.model.error_state` of ``states`` against the path.
    thrust : ndarray, shape (n, 3)
        Applied thrust ``τ_k``, held over ``[t_k, t_k + δ)``.
    disturbance : ndarray, shape (n, 3)
        ``ω(t_k, x(t_k))`` at the sampling instants (the plant evaluates it at every
        RK4 stage in between).
    error_inputs : ndarray, shape (n, 3)
        Applied error input ``U_k = M⁻¹ (τ_k − F0(X̃_k, t_k))``.
    nominal_states : ndarray, shape (n, 6)
        ``Z_nom(t_k)`` (NaN if the controller has no nominal system).
    tube_sizes : ndarray, shape (n,)
        Tube size ``S(t_k)`` (NaN if the controller has no tube).
    tube_distances : ndarray, shape (n,)
        ``‖X̃_e(t_k) − Z_nom(t_k)‖_Q̄`` as the controller recorded it.
    columns : dict of str to ndarray, each shape (n,)
        The scalar and status fields of the step records (timings, statuses, slacks…).
    records : list of StepRecord
        Copies of the step records (empty for a result read back by :meth:`load`).
    tau_min, tau_max : ndarray, shape (3,)
        Actuator limits of the controller's model.
    cost_Q, cost_R, Qbar : ndarray
        Stage weights ``Q``, ``R`` of the closed-loop cost and the tube shape ``Q̄``.
    sigma : float
        Terminal-set radius σ.
    wall_time_s : float
        Wall time of the whole loop (controller and plant).
    """

    scenario: str
    controller: str
    backend: str
    dt: float
    times: np.ndarray
    states: np.ndarray
    error_states: np.ndarray
    thrust: np.ndarray
    disturbance: np.ndarray
    error_inputs: np.ndarray
    nominal_states: np.ndarray
    tube_sizes: np.ndarray
    tube_distances: np.ndarray
    columns: dict[str, np.ndarray]
    tau_min: np.ndarray
    tau_max: np.ndarray
    cost_Q: np.ndarray
    cost_R: np.ndarray
    Qbar: np.ndarray
    sigma: float
    wall_time_s: float = 0.0
    records: list[StepRecord] = field(default_factory=list, repr=False)

    @property
    def n_steps(self) -> int:
        """Number of controller steps n."""
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        """Simulated time ``n δ`` (s)."""
        return self.n_steps * self.dt

    @property
    def all_times(self) -> np.ndarray:
        """``t_k``, k = 0 … n (the instants of ``states`` and ``error_states``)."""
        return np.arange(self.n_steps + 1) * self.dt

    @property
    def fallbacks(self) -> int:
        """Number of steps on which the controller used its fallback."""
        return int(np.sum(self.columns.get("fallback", np.zeros(0)) != 0))

    @property
    def degraded(self) -> bool:
        """Whether the controller fell back on more than
        :data:`~sqp_tube.health.DEGRADED_SHARE` of the steps: its figures are then not the
        control law's (also ``metrics()["degraded"]``)."""
        from sqp_tube.health import is_degraded

        return is_degraded(self.fallbacks / self.n_steps if self.n_steps else 0.0)

    @property
    def has_tube(self) -> bool:
        """Whether the controller recorded a tube size (a tube MPC)."""
        return bool(np.any(np.isfinite(self.tube_sizes)))

    @property
    def label(self) -> str:
        """``controller (backend)``, for legends and tables."""
        return f"{self.controller} ({self.backend})"

    def metrics(self, approach_time: float = 2.0) -> dict:
        """All metrics of :func:`sqp_tube.metrics.summarize` for this run, with the
        scenario, controller and back-end names first.

        Parameters
        ----------
        approach_time : float, optional
            End of the approach stage (s): the ``*_after_2s`` metrics start here.
        """
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "controller": self.controller,
            "backend": self.backend,
            "dt": self.dt,
            "duration_s": self.duration,
            "wall_time_s": self.wall_time_s,
        }
        out.update(
            _metrics.summarize(
                times=self.all_times,
                error_states=self.error_states,
                thrust=self.thrust,
                error_inputs=self.error_inputs,
                nominal_states=self.nominal_states,
                tube_sizes=self.tube_sizes,
                tube_distances=self.tube_distances,
                columns=self.columns,
                tau_min=self.tau_min,
                tau_max=self.tau_max,
                Q=self.cost_Q,
                R=self.cost_R,
                sigma=self.sigma,
                dt=self.dt,
                approach_time=approach_time,
            )
        )
        return out

    def to_pandas(self):
        """The run as a ``pandas.DataFrame``: one row per controller step k = 0 … n−1.

        Columns (:func:`simresult_columns`): ``t``; the vehicle state
        (:data:`~sqp_tube.records.STATE_NAMES`), the error state
        (``x_e`` … ``r_e``), the thrust (``tau_u, tau_v, tau_r``), the disturbance
        (``omega_u, omega_v, omega_r``), the error input (``U_u, U_v, U_r``), the
        nominal state (``z_x_e`` … ``z_r_e``), ``tube_size``, ``tube_distance`` at
        ``t_k``; then the step-record columns of :attr:`columns` under their
        field names (those two tube columns come from the arrays above). The
        final state ``states[n]`` has no step and is not a row.

        Returns
        -------
        pandas.DataFrame

        Raises
        ------
        ImportError
            If pandas is not installed.
        """
        pd = require_pandas()
        n = self.n_steps
        data: dict[str, np.ndarray] = {"t": self.times}
        for names, values in (
            (STATE_NAMES, self.states[:n]),
            (ERROR_STATE_NAMES, self.error_states[:n]),
            (THRUST_NAMES, self.thrust),
            (DISTURBANCE_NAMES, self.disturbance),
            (ERROR_INPUT_NAMES, self.error_inputs),
            (NOMINAL_STATE_NAMES, self.nominal_states),
        ):
            data.update({name: values[:, j] for j, name in enumerate(names)})
        data["tube_size"], data["tube_distance"] = self.tube_sizes, self.tube_distances
        for name, values in self.columns.items():
            if name not in data:
                data[name] = values.astype(bool) if name in _BOOL_COLUMNS else values
        return pd.DataFrame(data)

    @classmethod
    def from_history(
        cls,
        history: History,
        path: Path | None = None,
        *,
        params: AUVParams | None = None,
        config: TubeMPCConfig | None = None,
        scenario: str = "own loop",
        controller: str = "",
        backend: str = "",
    ) -> SimResult:
        """A result from a controller's :class:`~sqp_tube.records.History` (any loop, any plant).

        Record k gives ``t_k``, ``X̃_e(t_k)``, ``τ_k``, ``Z_nom(t_k)`` and the tube; the
        last record's error state is the final state, so ``m`` records make a run
        of ``n = m − 1`` steps (its last thrust is not part of it). With ``path``
        the vehicle states and the error inputs are recovered from the error
        states (:func:`sqp_tube.model.vehicle_state`); without it they are NaN.
        The disturbance is unknown to the controller: NaN.

        Parameters
        ----------
        history : History
            E.g. ``ctrl.history`` after your own loop (at least two records, at
            a constant sampling interval).
        path : sqp_tube.paths.Path, optional
            The reference path the controller tracked.
        params : AUVParams, optional
            The controller's model (actuator limits, error inputs); default ``AUVParams()``.
        config : TubeMPCConfig, optional
            Cost weights, ``Q̄`` and σ; default ``TubeMPCConfig()``.
        scenario, controller, backend : str, optional
            Names for titles and legends.

        Returns
        -------
        SimResult

        Raises
        ------
        ValueError
            If the history has fewer than two records, or records without thrust
            or error state.
        """
        from sqp_tube.model import vehicle_state

        if not isinstance(history, History):
            raise TypeError(f"history must be a sqp_tube.records.History, got {type(history).__name__}")
        m = len(history)
        if m < 2:
            raise ValueError(f"history must hold at least two records, got {m}")
        t_all = history.column("t")
        err = history.column("error_state")
        tau = history.column("tau")
        if err.shape != (m, 6) or tau.shape != (m, 3):
            raise ValueError("history holds records without error_state or tau: not a tube-MPC-like controller")
        dts = np.diff(t_all)
        dt = float(np.median(dts))
        if not np.allclose(dts, dt, rtol=1e-6, atol=1e-9):
            raise ValueError("history's records are not at a constant sampling interval")
        params = AUVParams() if params is None else params
        cfg = TubeMPCConfig() if config is None else config
        n = m - 1
        nominal = history.column("nominal_state")
        nominal = nominal[:n] if nominal.shape == (m, 6) else np.full((n, 6), np.nan)
        has_tube = history.column("tube_plan").shape[1:] != (0,)
        if path is not None:
            states = vehicle_state(err, path.reference(t_all))
            error_inputs = _metrics.applied_error_input(err[:n], tau[:n], path.reference(t_all[:n]), params)
        else:
            states = np.full((m, 6), np.nan)
            error_inputs = np.full((n, 3), np.nan)
        columns = {name: history.column(name)[:n].astype(float) for name in SCALAR_FIELDS}
        for name in STATUS_FIELDS:
            columns[name] = history.column(name)[:n].astype(str)
        return cls(
            scenario=scenario,
            controller=controller,
            backend=backend,
            dt=dt,
            times=t_all[:n],
            states=states,
            error_states=err,
            thrust=tau[:n],
            disturbance=np.full((n, 3), np.nan),
            error_inputs=error_inputs,
            nominal_states=nominal,
            tube_sizes=columns["tube_size"].copy() if has_tube else np.full(n, np.nan),
            tube_distances=columns["tube_distance"].copy() if np.all(np.isfinite(nominal)) else np.full(n, np.nan),
            columns=columns,
            tau_min=params.tau_min,
            tau_max=params.tau_max,
            cost_Q=np.array(cfg.Q),
            cost_R=np.array(cfg.R),
            Qbar=np.array(cfg.Qbar),
            sigma=float(cfg.sigma),
        )

    # -- persistence -------------------------------------------------------------------
    def save(self, directory: str | FilePath) -> FilePath:
        """Write ``result.npz`` (all arrays and columns) and ``metrics.json`` into
        ``directory`` (created if needed); returns the directory.

        Parameters
        ----------
        directory : path
            Where to write (created if needed).
        """
        d = FilePath(directory)
        d.mkdir(parents=True, exist_ok=True)
        arrays = {name: getattr(self, name) for name in (*_ARRAYS, *_SETTINGS)}
        arrays.update({f"col_{k}": _storable(v) for k, v in self.columns.items()})
        meta = {
            "scenario": self.scenario,
            "controller": self.controller,
            "backend": self.backend,
            "dt": self.dt,
            "sigma": self.sigma,
            "wall_time_s": self.wall_time_s,
        }
        arrays["meta"] = np.array(json.dumps(meta))
        np.savez_compressed(d / "result.npz", **arrays)
        with open(d / "metrics.json", "w", encoding="utf-8") as fh:
            json.dump(json_ready(self.metrics()), fh, indent=2)
            fh.write("\n")
        return d

    @classmethod
    def load(cls, directory: str | FilePath) -> SimResult:
        """Read a result written by :meth:`save` (without the step-record objects)."""
        with np.load(FilePath(directory) / "result.npz", allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            kw = {name: np.array(z[name]) for name in (*_ARRAYS, *_SETTINGS)}
            columns = {k[4:]: np.array(z[k]) for k in z.files if k.startswith("col_")}
        return cls(columns=columns, **meta, **kw)


def _storable(v: np.ndarray) -> np.ndarray:
    return v.astype(str) if v.dtype == object else v


def json_ready(obj: Any) -> Any:
    """``obj`` with numpy scalars/arrays as Python values and NaN/inf as ``None``."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_ready(obj.tolist())
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(float(obj)) else None
    return obj


# ------------------------------------------------------------------------- simulate
def closed_loop_call(controller, t: float, x: np.ndarray, t_next: float | None, split: bool) -> np.ndarray:
    """The thrust for the measurement ``x`` at ``t``: ``step(t, x)``, or with ``split`` as a
    real-time-iteration loop runs it, ``feedback(t, x)`` and at once ``prepare(t_next)`` for
    the next instant.

    Parameters
    ----------
    controller
        A controller with the ``TubeMPC`` interface (``prepare`` too, with ``split``).
    t : float
        The sampling instant (s).
    x : ndarray, shape (6,)
        The measured vehicle state.
    t_next : float or None
        The next sampling instant, prepared with ``split`` (None after the last step).
    split : bool
        Run the phases apart instead of one ``step()`` call.

    Returns
    -------
    ndarray, shape (3,)
        The thrust.
    """
    if not split:
        return controller.step(t, x)
    tau = controller.feedback(t, x)
    if t_next is not None:  # (the next instant prepared before its measurement)
        controller.prepare(t_next)
    return tau


def _step_record(controller) -> StepRecord:
    """The record of the step just taken, left pending where the controller completes its
    records after the thrust (:meth:`~sqp_tube.control_base.ControllerBase.latest_record`):
    its next call completes it, as in a loop that reads no record, so that the steps' times
    are such a loop's."""
    latest = getattr(controller, "latest_record", None)
    return controller.last if latest is None else latest(complete=False)


def _copy_record(rec: StepRecord) -> StepRecord:
    out = copy.copy(rec)
    for name in StepRecord.__slots__:
        v = getattr(out, name)
        if isinstance(v, np.ndarray):
            setattr(out, name, v.copy())
    return out


def _settings(controller) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``Q``, ``R`` (closed-loop cost), ``Q̄`` and σ from the controller's config.

    A controller configured by something other than a :class:`TubeMPCConfig`
    (e.g. LMPC, whose weights live in inertial coordinates) is scored with the
    paper's error-model weights, so that costs compare across controllers.
    """
    cfg = getattr(controller, "config", None)
    if not isinstance(cfg, TubeMPCConfig):
        cfg = TubeMPCConfig()
    return np.array(cfg.Q), np.array(cfg.R), np.array(cfg.Qbar), float(cfg.sigma)


def _pace_until(instant: float) -> None:
    """Sleep until ``time.perf_counter()`` reaches ``instant`` (s; at once if it has passed):
    the wait of a paced closed loop (:func:`simulate` with ``paced=True``) before a step."""
    left = instant - time.perf_counter()
    if left > 0.0:
        time.sleep(left)


def simulate(
    controller,
    scenario: Scenario,
    *,
    progress: bool | Callable[[int, int], None] = False,
    plant: Plant | None = None,
    initialize: bool = False,
    paced: bool = False,
    split: bool = False,
) -> SimResult:
    """Run ``controller`` in closed loop on ``scenario``.

    Parameters
    ----------
    controller
        A controller with the ``TubeMPC`` interface (reset at the start).
    scenario : Scenario
        Path, disturbance, initial error, duration and δ. The controller should
        have been built for the same path and δ (checked).
    progress : bool or callable, optional
        ``True``: a progress bar on stderr (:func:`sqp_tube.progress.progress_bar`);
        a callable ``f(k, n)`` is called after each step instead.
    plant : Plant, optional
        The simulated vehicle; default ``Plant(controller.params,
        scenario.disturbance, scenario.plant_substeps)``.
    initialize : bool, optional
        Call ``controller.initialize(0, x0)`` before the loop (the cold start solved
        outside the loop and any step budget, :meth:`sqp_tube.TubeMPC.initialize`);
        controllers without the method start cold as always.
    paced : bool, optional
        Call each step at its sampling instant in wall-clock time, as a vehicle loop at δ
        does: step ``k`` starts ``k δ`` after step 0 (the loop sleeps until then), so that a
        step follows an idle period instead of the previous step and the plant's simulation
        (the default: back-to-back, the scenario as fast as the machine runs it). The
        controller computes the same; its step times are those of a paced loop, which were
        1.2–5 times the back-to-back ones on the 2-core EPYC (``bench/README.md``, "Paced
        steps").
    split : bool, optional
        Run the phases as a real-time-iteration loop does: ``feedback(t, x)`` when the
        measurement is taken, then at once ``prepare(t + δ)`` for the next instant (the
        preparation, and the completion of the step's record, between the thrust and the next
        measurement), instead of ``step(t, x)``. The controller computes the same; its records'
        ``thrust_s`` are then the feedback calls' latencies. Needs a controller with
        ``prepare``.

    Returns
    -------
    SimResult

    Raises
    ------
    ValueError
        If the controller's path or δ differs from the scenario's.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    if split and not callable(getattr(controller, "prepare", None)):
        raise ValueError(f"split=True needs a controller with prepare(); {type(controller).__name__} has none")
    if getattr(controller, "path", scenario.path) is not scenario.path:
        raise ValueError("controller.path is not scenario.path: build the controller on the scenario's path")
    dt = scenario.dt
    cfg_dt = getattr(getattr(controller, "config", None), "dt", dt)
    if abs(float(cfg_dt) - dt) > 1e-12:
        raise ValueError(f"controller.config.dt ({cfg_dt}) differs from scenario.dt ({dt})")
    params = controller.params
    if plant is None:
        plant = Plant(params, scenario.disturbance, scenario.plant_substeps)
    n = scenario.n_steps
    times = np.arange(n) * dt
    states = np.empty((n + 1, 6))
    thrust = np.empty((n, 3))
    omega = np.empty((n, 3))
    records: list[StepRecord] = []
    label = f"{scenario.name} {getattr(controller, 'name', '?')}"
    bar = progress_bar(n, label) if progress is True else None
    callback = progress if callable(progress) else None

    controller.reset()
    x = scenario.initial_state()
    if initialize and hasattr(controller, "initialize"):
        controller.initialize(0.0, x)
    t_wall = time.perf_counter()
    try:
        for k in range(n):
            t = float(times[k])
            states[k] = x
            if paced:
                _pace_until(t_wall + t)
            t_next = float(times[k + 1]) if k + 1 < n else None
            tau = np.asarray(closed_loop_call(controller, t, x, t_next, split), dtype=float)
            thrust[k] = tau
            omega[k] = plant.disturbance_at(t, x)
            records.append(_step_record(controller))
            x = plant.step(x, tau, t, dt)
            if bar is not None:
                bar.update()
            elif callback is not None:
                callback(k + 1, n)
    finally:
        if bar is not None:
            bar.close()
        if records:  # (the last step's record, completed now)
            records[-1] = controller.last
        records = [_copy_record(rec) for rec in records]
        health = getattr(controller, "health", None)
        if health is not None:  # warnings a step budget held back for a next step
            health.flush()
    wall = time.perf_counter() - t_wall
    states[n] = x

    ref_all = scenario.path.reference(np.arange(n + 1) * dt)
    err = error_state(states, ref_all)
    ref_steps = scenario.path.reference(times)
    Q, R, Qbar, sigma = _settings(controller)
    nominal = np.full((n, 6), np.nan)
    sizes = np.full(n, np.nan)
    dists = np.full(n, np.nan)
    for k, rec in enumerate(records):
        if rec.nominal_state is not None:
            nominal[k] = rec.nominal_state
            dists[k] = rec.tube_distance
        if rec.tube_plan is not None:
            sizes[k] = rec.tube_size
    columns = {name: np.array([getattr(r, name) for r in records], dtype=float) for name in SCALAR_FIELDS}
    for name in STATUS_FIELDS:
        columns[name] = np.array([str(getattr(r, name)) for r in records], dtype=str)
    return SimResult(
        scenario=scenario.name,
        controller=str(getattr(controller, "name", type(controller).__name__)),
        backend=str(getattr(controller, "backend_name", "")),
        dt=dt,
        times=times,
        states=states,
        error_states=err,
        thrust=thrust,
        disturbance=omega,
        error_inputs=_metrics.applied_error_input(err[:n], thrust, ref_steps, params),
        nominal_states=nominal,
        tube_sizes=sizes,
        tube_distances=dists,
        columns=columns,
        tau_min=params.tau_min,
        tau_max=params.tau_max,
        cost_Q=Q,
        cost_R=R,
        Qbar=Qbar,
        sigma=sigma,
        wall_time_s=wall,
        records=records,
    )
