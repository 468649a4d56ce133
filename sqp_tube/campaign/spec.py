"""What a campaign runs: its specification and the per-run random draws.

A campaign is ``runs`` random *draws* × controllers × QP back-ends. A draw is
one randomised experiment, drawn from its own seed:

* the path, by picking one of ``scenarios`` (path, α and declared bound ω̄ come
  with it);
* a disturbance realisation :class:`~sqp_tube.disturbances.BoundedRandom`
  within ``disturbance_scale · ω̄`` (its own seed);
* an initial error ``X_e(0)`` uniform in the box ``initial_error_box``, kept
  inside the feasible set ``‖X_e(0)‖ ≤ min(ς, c)`` of Problems 1 and 2
  (design §8–9) by rejection;
* model mismatch: each plant parameter of :data:`PERTURBED_PARAMETERS` is the
  controller's value times ``1 + ε``, ``ε`` uniform in ``[−p, p]``,
  ``p = mismatch_percent / 100`` (the controller keeps the nominal model).

Every controller and back-end of a draw sees the same draw (a paired
comparison). The seed of draw ``i`` is derived from the campaign seed with
``numpy.random.SeedSequence(seed, spawn_key=(i,))``, so it does not depend on
``runs``, on the order of execution or on the executor; each
:class:`RunSpec` stores the seed *and* the realised parameters, so one run can
be redone on its own (:func:`sqp_tube.campaign.run.execute`).

>>> spec = CampaignSpec(runs=2, scenarios=("paper-w1",), controllers=("tube",), duration=2.0)
>>> [r.run_id for r in plan(spec)]
[0, 1]
>>> plan(spec)[0] == plan(spec)[0]
True
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sqp_tube import scenarios as _scenarios
from sqp_tube.closed_loop import ClosedLoopSpec
from sqp_tube.config import TubeMPCConfig

__all__ = [
    "PERTURBED_PARAMETERS",
    "DEFAULT_INITIAL_ERROR_BOX",
    "CampaignSpec",
    "RunSpec",
    "draw_seed",
    "plan",
]

#: AUVParams fields perturbed in the plant (inertia and damping; the thrust limits
#: are the actuator's and stay as the controller knows them).
PERTURBED_PARAMETERS = ("m_x", "m_y", "m_psi", "x_u", "y_v", "n_r", "d_u", "d_v", "d_r")

#: Half-widths of the initial-error box ``|X_e,i(0)| ≤ b_i`` for
#: ``[x_e, y_e, ψ_e, u_e, v_e, r_e]`` (m, m, rad, m/s, m/s, rad/s); the paper's
#: ``X_e(0) = [0.8, 0.8, 0, 0, 0, 0]`` lies inside.
DEFAULT_INITIAL_ERROR_BOX = (1.0, 1.0, 0.3, 0.2, 0.2, 0.1)

#: Draws of the initial error tried before a box is declared too large.
_MAX_REJECTIONS = 1000

_ERROR_NAMES = ("x_e", "y_e", "psi_e", "u_e", "v_e", "r_e")


def _real(name: str, value: Any, *, positive: bool = False, minimum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise TypeError(f"CampaignSpec.{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0.0) or (minimum is not None and v < minimum):
        what = "positive" if positive else f">= {minimum:g}"
        raise ValueError(f"CampaignSpec.{name} must be finite and {what}, got {value!r}")
    return v


def _names(name: str, value: Any) -> tuple[str, ...]:
    items = (value,) if isinstance(value, str) else tuple(value)
    if not items or not all(isinstance(s, str) and s for s in items):
        raise ValueError(f"CampaignSpec.{name} must be a non-empty sequence of names, got {value!r}")
    if len(set(items)) != len(items):
        raise ValueError(f"CampaignSpec.{name} lists a name twice: {list(items)}")
    return items


#: TubeMPCConfig fields a campaign's ``config`` must not set (the scenario's or the spec's own).
_CONFIG_RESERVED = {"dt": "the scenario", "alpha": "the scenario", "omega_bar": "the scenario",
                    "norm_mode": "CampaignSpec.norm_mode", "qp_time_limit": "CampaignSpec.qp_time_limit"}


def _config_changes(value: Any) -> dict[str, Any]:
    """``CampaignSpec.config`` validated: TubeMPCConfig fields with JSON values, as a plain dict."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise TypeError(f"CampaignSpec.config must be a mapping of TubeMPCConfig fields, got {value!r}")
    fields = {f.name for f in dataclasses.fields(TubeMPCConfig)}
    for key in value:
        if key not in fields:
            raise ValueError(f"CampaignSpec.config: {key!r} is not a TubeMPCConfig field")
        if key in _CONFIG_RESERVED:
            raise ValueError(f"CampaignSpec.config: {key!r} is set by {_CONFIG_RESERVED[key]}, not by config")
    try:
        changes = json.loads(json.dumps(dict(value), sort_keys=True, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"CampaignSpec.config must hold JSON values (numbers, strings, lists): {exc}") from None
    try:
        TubeMPCConfig(**changes)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"CampaignSpec.config: {exc}") from None
    return changes


@dataclass(frozen=True)
class CampaignSpec:
    """Everything that defines a campaign's runs (stored as ``campaign.json``).

    Parameters
    ----------
    runs : int
        Number of random draws (≥ 1); the campaign has
        ``runs × len(controllers) × len(backends)`` runs.
    scenarios : sequence of str
        Scenario names a draw picks from, uniformly (default: all of
        :func:`sqp_tube.scenarios.names`).
    controllers : sequence of str
        Controller names of the ``sqp-tube`` registry (:data:`sqp_tube.registry.CONTROLLERS`).
    backends : sequence of str
        QP back-ends (``"clarabel"``, ``"osqp"``, ``"qpsolvers:<solver>"``).
    duration : float
        Simulated time per run (s).
    mismatch_percent : float
        ``p`` of the model mismatch (%), in [0, 100): plant parameters perturbed
        uniformly by ±p % each.
    disturbance_scale : float
        The random disturbance's bound is ``disturbance_scale · ω̄`` of the scenario
        (the controller is told ω̄); > 1 tests beyond the declared bound.
    disturbance_bandwidth : float
        Highest frequency (rad/s) of the random disturbance.
    disturbance_modes : int
        Sinusoids per axis of the random disturbance.
    initial_error_box : sequence of 6 float
        Half-widths of the box the initial error is drawn from.
    seed : int
        Campaign seed (≥ 0).
    norm_mode : {"auto", "linearized", "soc"}
        Norm constraints of the error-model controllers (design §9.3); ``"auto"``: exact
        cones where the back-end takes them.
    qp_time_limit : float or None
        QP time limit (s). Default ``None``: with a time limit, whether a QP
        finishes depends on the machine's load, and per-run results would
        depend on the executor; latencies are still measured.
    config : mapping, optional
        :class:`~sqp_tube.config.TubeMPCConfig` field changes for every controller of
        the campaign, JSON values (e.g. ``{"tightening_kind": "contraction",
        "design_radius": 1.0, "n2": 5}``; ``"auto"`` constants are computed from the
        model at each controller's construction). Not ``dt``, ``alpha``, ``omega_bar``
        (the scenario's), ``norm_mode`` or ``qp_time_limit`` (fields of the spec).
    """

    runs: int
    scenarios: tuple[str, ...] = tuple(_scenarios.names())
    controllers: tuple[str, ...] = ("tube",)
    backends: tuple[str, ...] = ("clarabel",)
    duration: float = 20.0
    mismatch_percent: float = 0.0
    disturbance_scale: float = 1.0
    disturbance_bandwidth: float = 0.5
    disturbance_modes: int = 8
    initial_error_box: tuple[float, ...] = DEFAULT_INITIAL_ERROR_BOX
    seed: int = 0
    norm_mode: str = "auto"
    qp_time_limit: float | None = None
    config: Mapping[str, Any] | None = None

    def __hash__(self) -> int:
        return hash(json.dumps(self.to_dict(), sort_keys=True))

    def __post_init__(self) -> None:
        for name in ("runs", "seed", "disturbance_modes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise TypeError(f"CampaignSpec.{name} must be an integer, got {v!r}")
            if v < (0 if name == "seed" else 1):
                raise ValueError(f"CampaignSpec.{name} must be {'>= 0' if name == 'seed' else '>= 1'}, got {v!r}")
            object.__setattr__(self, name, int(v))
        for name in ("scenarios", "controllers", "backends"):
            object.__setattr__(self, name, _names(name, getattr(self, name)))
        known = set(_scenarios.names())
        for s in self.scenarios:
            if s not in known:
                raise ValueError(f"CampaignSpec.scenarios: unknown scenario {s!r}; known: {', '.join(sorted(known))}")
        object.__setattr__(self, "duration", _real("duration", self.duration, positive=True))
        p = _real("mismatch_percent", self.mismatch_percent, minimum=0.0)
        if p >= 100.0:
            raise ValueError(f"CampaignSpec.mismatch_percent must be below 100, got {p}")
        object.__setattr__(self, "mismatch_percent", p)
        object.__setattr__(self, "disturbance_scale", _real("disturbance_scale", self.disturbance_scale, minimum=0.0))
        bw = _real("disturbance_bandwidth", self.disturbance_bandwidth, positive=True)
        object.__setattr__(self, "disturbance_bandwidth", bw)
        box = tuple(_real("initial_error_box", b, minimum=0.0) for b in self.initial_error_box)
        if len(box) != 6:
            raise ValueError(f"CampaignSpec.initial_error_box must have 6 entries, got {len(box)}")
        object.__setattr__(self, "initial_error_box", box)
        if self.norm_mode not in ("auto", "linearized", "soc"):
            raise ValueError(
                f"CampaignSpec.norm_mode must be 'auto', 'linearized' or 'soc', got {self.norm_mode!r}"
            )
        if self.qp_time_limit is not None:
            object.__setattr__(self, "qp_time_limit", _real("qp_time_limit", self.qp_time_limit, positive=True))
        object.__setattr__(self, "config", _config_changes(self.config))

    @property
    def config_json(self) -> str:
        """:attr:`config` as canonical JSON (``""`` when empty): what each :class:`RunSpec` carries."""
        return json.dumps(self.config, sort_keys=True) if self.config else ""

    @property
    def combinations(self) -> list[tuple[str, str]]:
        """``(controller, backend)`` pairs run on every draw, in run-id order."""
        return [(c, b) for c in self.controllers for b in self.backends]

    @property
    def n_runs(self) -> int:
        """Total number of runs, ``runs × controllers × backends``."""
        return self.runs * len(self.combinations)

    @property
    def feasible_radius(self) -> float:
        """Radius of the initial-error set, ``min(ς, c)`` of the default configuration."""
        cfg = TubeMPCConfig()
        return float(min(cfg.varsigma, cfg.c))

    def to_dict(self) -> dict:
        """JSON-ready dictionary of the fields (tuples as lists; ``config`` only when set,
        so that a campaign stored before the field existed resumes)."""
        out = {
            f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
            for f in dataclasses.fields(self)
            if f.init
        }
        if not out["config"]:
            del out["config"]
        return out

    @classmethod
    def from_dict(cls, data: dict) -> CampaignSpec:
        """Inverse of :meth:`to_dict` (unknown keys raise ``TypeError``)."""
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**kw)

    def replace(self, **changes) -> CampaignSpec:
        """A copy with some fields changed (validated).

        Parameters
        ----------
        **changes
            Field values to change, by name.
        """
        return dataclasses.replace(self, **changes)


#: Column order of a run's settings in its row (that of the campaigns stored so far).
_ROW_ORDER = (
    "run_id", "draw", "seed", "scenario", "controller", "backend", "duration", "initial_error", "mismatch",
    "disturbance_bound", "disturbance_seed", "disturbance_bandwidth", "disturbance_modes", "norm_mode",
    "qp_time_limit", "config",
)


@dataclass(frozen=True)
class RunSpec(ClosedLoopSpec):
    """One run: a draw's realised parameters, a controller and a back-end.

    A :class:`~sqp_tube.closed_loop.ClosedLoopSpec` (scenario, controller, back-end,
    norm treatment, and the building of the controller) with the draw's parameters.
    Plain data (picklable, JSON-ready through :meth:`to_row`), so that it can be
    sent to any worker and stored beside its result.

    Attributes
    ----------
    run_id : int
        ``draw · C + j`` for the j-th (controller, back-end) pair (:func:`plan`).
    draw : int
        Index of the draw.
    seed : int
        The draw's seed (:func:`draw_seed`).
    duration : float
        Simulated time (s).
    initial_error : tuple of 6 float
        Initial error state ``X_e(0)``.
    mismatch : tuple of float
        Relative perturbation of each parameter of :data:`PERTURBED_PARAMETERS` (plant = nominal · (1 + m)).
    disturbance_bound : tuple of 3 float
        Bound ω̄ of the random disturbance (N, N, N m).
    disturbance_seed : int
        Seed of the disturbance signal.
    disturbance_bandwidth : float
        Highest frequency of the disturbance's modes (rad/s).
    disturbance_modes : int
        Sinusoids per axis of the disturbance.
    qp_time_limit : float or None
        Time limit of each QP solve (s).
    config : str
        :class:`~sqp_tube.config.TubeMPCConfig` field changes of the run as JSON
        (``CampaignSpec.config``; ``""``: none).
    """

    run_id: int
    draw: int
    seed: int
    duration: float
    initial_error: tuple[float, ...]
    mismatch: tuple[float, ...]
    disturbance_bound: tuple[float, ...]
    disturbance_seed: int
    disturbance_bandwidth: float
    disturbance_modes: int
    qp_time_limit: float | None = None
    config: str = ""

    def config_changes(self) -> dict[str, Any]:
        """The norm treatment, the QP time limit and the campaign's ``config`` changes."""
        changes = json.loads(self.config) if self.config else {}  # CampaignSpec.config
        return {**super().config_changes(), "qp_time_limit": self.qp_time_limit, **changes}

    @classmethod
    def _row_fields(cls) -> list[dataclasses.Field]:
        return sorted(dataclasses.fields(cls), key=lambda f: _ROW_ORDER.index(f.name))

    def to_row(self) -> dict:
        """Flat dictionary: scalars as they are, vectors one column per component."""
        row: dict[str, Any] = {}
        for f in self._row_fields():
            v = getattr(self, f.name)
            if f.name == "initial_error":
                row.update({f"{n}0": x for n, x in zip(_ERROR_NAMES, v, strict=True)})
            elif f.name == "mismatch":
                row.update({f"mismatch_{n}": x for n, x in zip(PERTURBED_PARAMETERS, v, strict=True)})
            elif f.name == "disturbance_bound":
                row.update({f"disturbance_bound_{a}": x for a, x in zip("uvr", v, strict=True)})
            else:
                row[f.name] = v
        return row

    @classmethod
    def from_row(cls, row: dict) -> RunSpec:
        """Inverse of :meth:`to_row` (extra keys, e.g. metrics, are ignored)."""
        kw: dict[str, Any] = {}
        for f in cls._row_fields():
            if f.name == "initial_error":
                kw[f.name] = tuple(float(row[f"{n}0"]) for n in _ERROR_NAMES)
            elif f.name == "mismatch":
                kw[f.name] = tuple(float(row[f"mismatch_{n}"]) for n in PERTURBED_PARAMETERS)
            elif f.name == "disturbance_bound":
                kw[f.name] = tuple(float(row[f"disturbance_bound_{a}"]) for a in "uvr")
            elif f.name in row:
                kw[f.name] = row[f.name]
        return cls(**kw)


def draw_seed(campaign_seed: int, draw: int) -> int:
    """The seed of draw ``draw``: 63 bits of ``SeedSequence(campaign_seed, spawn_key=(draw,))``.

    Parameters
    ----------
    campaign_seed : int
        ``CampaignSpec.seed``.
    draw : int
        Index of the draw (0-based).
    """
    ss = np.random.SeedSequence(int(campaign_seed), spawn_key=(int(draw),))
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def _draw(spec: CampaignSpec, draw: int, omega_bars: dict[str, np.ndarray]) -> dict:
    """The random parameters of one draw, a pure function of its seed and the spec."""
    seed = draw_seed(spec.seed, draw)
    rng = np.random.default_rng(seed)
    scenario = spec.scenarios[int(rng.integers(len(spec.scenarios)))]
    box = np.array(spec.initial_error_box)
    for _ in range(_MAX_REJECTIONS):  # rejection into the feasible set (default box: one pass)
        x0 = rng.uniform(-box, box)
        if float(np.linalg.norm(x0)) <= spec.feasible_radius:
            break
    else:
        raise ValueError(
            f"CampaignSpec.initial_error_box {spec.initial_error_box}: no draw inside the feasible set "
            f"‖X_e(0)‖ ≤ {spec.feasible_radius:g} in {_MAX_REJECTIONS} tries; use a smaller box"
        )
    p = spec.mismatch_percent / 100.0
    mismatch = 1.0 + rng.uniform(-p, p, len(PERTURBED_PARAMETERS))
    omega_bar = omega_bars[scenario]
    return {
        "draw": draw,
        "seed": seed,
        "scenario": scenario,
        "initial_error": tuple(float(v) for v in x0),
        "mismatch": tuple(float(v) for v in mismatch),
        "disturbance_bound": tuple(float(v) for v in spec.disturbance_scale * omega_bar),
        "disturbance_seed": int(rng.integers(2**63 - 1)),
    }


def plan(spec: CampaignSpec) -> list[RunSpec]:
    """All runs of ``spec`` in run-id order: ``run_id = draw · C + j`` for the j-th
    ``(controller, backend)`` pair of :attr:`CampaignSpec.combinations`.

    Parameters
    ----------
    spec : CampaignSpec
        The campaign.
    """
    if not isinstance(spec, CampaignSpec):
        raise TypeError(f"spec must be a CampaignSpec, got {type(spec).__name__}")
    combos = spec.combinations
    omega_bars = {name: np.array(_scenarios.get(name).omega_bar, dtype=float) for name in spec.scenarios}
    out: list[RunSpec] = []
    for i in range(spec.runs):
        d = _draw(spec, i, omega_bars)
        for j, (controller, backend) in enumerate(combos):
            out.append(
                RunSpec(
                    run_id=i * len(combos) + j,
                    controller=controller,
                    backend=backend,
                    duration=spec.duration,
                    disturbance_bandwidth=spec.disturbance_bandwidth,
                    disturbance_modes=spec.disturbance_modes,
                    norm_mode=spec.norm_mode,
                    qp_time_limit=spec.qp_time_limit,
                    config=spec.config_json,
                    **d,
                )
            )
    return out
