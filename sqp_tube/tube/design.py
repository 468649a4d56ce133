"""The tube design of a scenario: constants, tightening, horizons, terminal-set checks.

:func:`design` computes, from the vehicle, the path, ``ω̄``, δ, Q̄ and the region
the tube must cover, everything Assumptions 1–3 of the paper rest on, each as a
number with pass/fail; :func:`resolve_config` fills ``"auto"`` fields of a
:class:`~sqp_tube.config.TubeMPCConfig` from it and validates the tightening.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from sqp_tube.config import TubeMPCConfig
from sqp_tube.discretization import rk4_error_input
from sqp_tube.model import thrust_offset
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.tube.constants import lipschitz_disturbance, lipschitz_state
from sqp_tube.tube.contraction import Contraction, contraction_design
from sqp_tube.tube.reach import NominalReach, check_reach, nominal_reach
from sqp_tube.tube.region import Region, reference_ranges

__all__ = [
    "TubeConstantsWarning",
    "TubeDesign",
    "TerminalCheck",
    "design",
    "lipschitz_tightening",
    "longest_horizon",
    "resolve_config",
    "check_tightening",
    "PAPER_L_X",
    "PAPER_L_OMEGA",
    "DESIGN_WINDOW",
    "MAX_HORIZON",
]

#: The paper's constants (TubeMPCConfig's defaults): documented as below the honest
#: ones and accepted silently (the reproduction uses them).
PAPER_L_X, PAPER_L_OMEGA = 1.8, 0.001
#: Time window (s) over which the path's reference ranges are taken when no run
#: length is known (the controller's construction).
DESIGN_WINDOW = 60.0
#: Longest horizon the design searches.
MAX_HORIZON = 40


class TubeConstantsWarning(UserWarning):
    """Declared Lipschitz constants are below the ones computed from the model."""


def lipschitz_tightening(L_x: float, L_omega: float, omega_bar: np.ndarray, dt: float, n: int) -> np.ndarray:
    """``μ_k = L_ω ‖ω̄‖₂ kδ e^{L_x kδ}``, k = 0 … n (design §9, paper eq. 28)."""
    tk = dt * np.arange(n + 1)
    with np.errstate(over="ignore"):  # a huge L_x: μ_k = inf, which no horizon fits
        return L_omega * float(np.linalg.norm(omega_bar)) * tk * np.exp(L_x * tk)


def longest_horizon(mu: np.ndarray, S_max: float) -> int:
    """The largest N with ``μ_k ≤ S̄`` for every k ≤ N (μ_0 = 0: at least 0).

    With ``S(0)`` chosen as the smallest tube from which ``S_k ≥ μ_k`` can hold
    under ``γ ≤ γ̄`` (``initial_tube_size="auto"``), ``μ_k ≤ S̄`` is exactly what the
    tightened constraints ``‖X_k − Z̄_k‖_Q̄ ≤ S_k − μ_k`` with ``S_k ≤ S̄`` need.
    """
    bad = np.flatnonzero(~(np.asarray(mu) <= S_max))
    return int(mu.size - 1 if bad.size == 0 else bad[0] - 1)


@dataclass(frozen=True)
class TerminalCheck:
    """One check of Assumptions 2–3: a number, the limit it must respect, pass/fail."""

    name: str
    value: float
    limit: float
    passed: bool
    how: str


@dataclass(frozen=True)
class TubeDesign:
    """Everything the tube of one scenario rests on (see :func:`design`)."""

    region: Region
    omega_bar: np.ndarray
    dt: float
    S_max: float
    gamma_max: float
    L_x: float
    L_x_thrust: float
    L_omega: float
    declared_L_x: float
    declared_L_omega: float
    contraction: Contraction | None
    terminal: tuple[TerminalCheck, ...]
    max_horizon: int = MAX_HORIZON
    mu: dict[str, np.ndarray] = field(default_factory=dict)
    #: Problem 1's reach from the run's initial error (None if none was given)
    reach: NominalReach | None = None

    def __post_init__(self) -> None:
        n = self.max_horizon
        mu = {
            "lipschitz (declared)": lipschitz_tightening(self.declared_L_x, self.declared_L_omega,
                                                         self.omega_bar, self.dt, n),
            "lipschitz (computed)": lipschitz_tightening(self.L_x, self.L_omega, self.omega_bar, self.dt, n),
            "lipschitz (computed, thrust hold)": lipschitz_tightening(self.L_x_thrust, self.L_omega,
                                                                      self.omega_bar, self.dt, n),
        }
        if self.contraction is not None:
            mu["contraction"] = self.contraction.tightening(n)
        self.mu.update(mu)

    def longest_horizons(self) -> dict[str, int]:
        """Per tightening, the longest N2 ≤ :attr:`max_horizon` whose μ fits under S̄."""
        return {name: longest_horizon(mu, self.S_max) for name, mu in self.mu.items()}

    def working_horizons(self) -> dict[str, tuple[int, int]]:
        """Per tightening, the working ``(N2, N1)``: the longest N2 of :meth:`longest_horizons`
        and the shortest N1 ≥ N2 that reaches the terminal set (:attr:`reach`; N1 = N2 without
        one). ``(0, 0)`` where the tightening admits no N2 or no N1 ≤ :attr:`max_horizon`
        reaches the set."""
        n1_min = 1 if self.reach is None else self.reach.horizon
        out = {}
        for name, n2 in self.longest_horizons().items():
            out[name] = (n2, max(n2, n1_min)) if n1_min > 0 and n2 > 0 else (0, 0)
        return out

    def initial_tube(self, kind: str, n2: int) -> float:
        """The auto S(0) = clip(max_k (μ_k − kδγ̄), 0, S̄) of tightening ``kind`` at N2 = ``n2``."""
        mu = self.mu[kind][: n2 + 1]
        need = float(np.max(mu - self.dt * self.gamma_max * np.arange(mu.size)))
        return float(np.clip(need, 0.0, self.S_max))

    def to_dict(self) -> dict:
        """A JSON-ready summary."""
        horizons = self.longest_horizons()
        out = {
            "region": {"radius": self.region.radius, "r_m": list(self.region.r_m), "speed": self.region.speed,
                       "accel": self.region.accel, "t_range": list(self.region.t_range)},
            "omega_bar": [float(v) for v in self.omega_bar],
            "dt": self.dt, "S_max": self.S_max, "gamma_max": self.gamma_max,
            "constants": {"L_x": self.L_x, "L_x_thrust_hold": self.L_x_thrust, "L_omega": self.L_omega,
                          "declared_L_x": self.declared_L_x, "declared_L_omega": self.declared_L_omega},
            "tightenings": {
                name: {"longest_horizon": horizons[name],
                       "initial_tube": self.initial_tube(name, max(horizons[name], 0)),
                       "mu": [float(v) for v in mu]}
                for name, mu in self.mu.items()
            },
            "terminal_checks": [vars(c) | {"passed": bool(c.passed)} for c in self.terminal],
        }
        if self.reach is not None:
            out["nominal_reach"] = self.reach.to_dict()
            out["working_horizons"] = {name: {"n2": n2, "n1": n1} for name, (n2, n1) in self.working_horizons().items()}
        if self.contraction is not None:
            c = self.contraction
            out["contraction"] = {"rate": c.rate, "log_norm_rate": c.log_norm_rate,
                                  "step_disturbance": c.step_disturbance, "to_qbar": c.to_qbar,
                                  "samples": c.samples, "metric_P": (c.metric.T @ c.metric).tolist()}
        return out


# ---------------------------------------------------------------------- terminal set
def terminal_checks(params: AUVParams, path: Path, config: TubeMPCConfig, region: Region,
                    samples: int, rng: np.random.Generator) -> tuple[TerminalCheck, ...]:
    """Assumptions 2–3 on the terminal set ``‖Z‖ ≤ σ`` under the local law ``V = K Z``, sampled.

    * invariance: the largest ``‖Φ(Z, K Z)‖ / σ`` over Z on the sphere ``‖Z‖ = σ``
      (one RK4 step of the prediction, random stage times of the run) — ≤ 1 keeps
      the set invariant where the largest growth is on the boundary;
    * thrust: the largest ``|F0(Z, t) + M K Z| / (α F_lim)`` per axis and sign over
      Z in the ball ``‖Z‖ ≤ σ`` and t of the run — ≤ 1 keeps the law inside α 𝕍.
    """
    K, sigma, dt = np.asarray(config.local_gain), config.sigma, config.dt
    d = rng.standard_normal((samples, 6))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    Z = sigma * d
    t = rng.uniform(*region.t_range, size=samples)
    r_half = np.asarray(path.reference(np.stack([t, t + 0.5 * dt, t + dt], axis=1).ravel()).r_m).reshape(-1, 3)
    zn = np.empty_like(Z)  # one RK4 step per sample: each has its own stage times
    for i in range(samples):
        zn[i] = rk4_error_input(Z[i:i + 1], Z[i:i + 1] @ K.T, r_half[i], dt, sensitivities=False)[0][0]
    growth = float(np.max(np.linalg.norm(zn, axis=1)) / sigma)
    scale = np.where(rng.random(samples) < 0.5, 1.0, rng.random(samples) ** (1.0 / 6.0))
    Zb = Z * scale[:, None]
    F = thrust_offset(Zb, path.reference(t), params) + params.mass_matrix_diag * (Zb @ K.T)
    hi, lo = config.alpha * params.tau_max, config.alpha * params.tau_min
    usage = float(np.max(np.maximum(F / hi, F / lo)))
    return (
        TerminalCheck("terminal invariance max ‖Φ(Z, KZ)‖/σ on ‖Z‖ = σ", growth, 1.0, growth <= 1.0,
                      f"sampled, {samples} points"),
        TerminalCheck("local law thrust max (F0 + M K Z)/(α F_lim), per axis and sign, on ‖Z‖ ≤ σ",
                      usage, 1.0, usage <= 1.0, f"sampled, {samples} points"),
    )


# ---------------------------------------------------------------------------- design
def design(
    params: AUVParams,
    path: Path,
    config: TubeMPCConfig | None = None,
    *,
    region_radius: float | None = None,
    t_range: tuple[float, float] = (0.0, DESIGN_WINDOW),
    with_contraction: bool = True,
    samples: int = 20_000,
    seed: int = 0,
    initial_error=None,
) -> TubeDesign:
    """The :class:`TubeDesign` of ``config`` (ω̄, δ, Q̄, S̄, γ̄, K, σ, α) on ``path``.

    Parameters
    ----------
    region_radius : float, optional
        Radius of the ball ``‖Z‖_Q̄ ≤ ρ`` the constants must hold on; default
        ``config.design_radius``, or the state set ς (``config.varsigma``, design §8).
    t_range : (float, float)
        The run's time interval: the reference ranges are taken over it plus one
        horizon.
    with_contraction : bool
        Also compute the contraction certificate (seconds, cached per region).
    samples : int
        Samples of the sampled checks (contraction rate, terminal set).
    initial_error : array_like, shape (6,), optional
        The error state the run starts from (``Z_nom(0)``): with it, the design also finds the
        shortest N1 whose Problem 1 reaches its terminal set (:attr:`TubeDesign.reach`,
        :func:`~sqp_tube.tube.reach.nominal_reach`) and the working horizons.
    """
    config = TubeMPCConfig() if config is None else config
    if region_radius is None:
        region_radius = config.varsigma if config.design_radius is None else config.design_radius
    radius = float(region_radius)
    region = reference_ranges(path, t_range[0], t_range[1] + config.n1 * config.dt, radius)
    rng = np.random.default_rng(seed)
    declared = [v if v != "auto" else math.nan for v in (config.L_x, config.L_omega)]
    cont = None
    if with_contraction:
        cont = contraction_design(params, config.local_gain, config.Qbar, config.omega_bar, path, region,
                                  config.dt, samples, seed)
    return TubeDesign(
        region=region, omega_bar=np.array(config.omega_bar, float), dt=config.dt, S_max=config.S_max,
        gamma_max=config.gamma_max,
        L_x=lipschitz_state(params, config.Qbar, region, "error_input"),
        L_x_thrust=lipschitz_state(params, config.Qbar, region, "thrust"),
        L_omega=lipschitz_disturbance(params, config.Qbar, config.omega_bar),
        declared_L_x=declared[0], declared_L_omega=declared[1], contraction=cont,
        terminal=terminal_checks(params, path, config, region, min(samples, 5000), rng),
        reach=None if initial_error is None else nominal_reach(params, path, config, initial_error,
                                                               t0=t_range[0], cap=MAX_HORIZON),
    )


# ------------------------------------------------------------------ config validation
def check_tightening(config: TubeMPCConfig) -> None:
    """Raise ``ValueError`` if the tightened tube cannot hold: ``μ_k > S̄`` for a k ≤ N2.

    The message names the fields, the μ that fails and the longest horizon that works.
    """
    mu = config.tightening()
    n_ok = longest_horizon(mu, config.S_max)
    if n_ok >= config.n2:
        return
    k = n_ok + 1
    if config.tightening_kind == "contraction":
        what = (f"tightening_kind='contraction' (contraction_rate={config.contraction_rate:.6g}, "
                f"contraction_step={config.contraction_step:.6g})")
    else:
        what = f"tightening_kind='lipschitz' (L_x={config.L_x:.6g}, "
        what += f"L_omega={config.L_omega:.6g})"
    raise ValueError(
        f"TubeMPCConfig: the tightened tube cannot hold: with {what}, "
        f"omega_bar={[float(v) for v in config.omega_bar]}, "
        f"dt={config.dt:g}, μ_{k} = {mu[k]:.4g} exceeds S_max = {config.S_max:g} "
        f"within n2 = {config.n2}; "
        f"the longest horizon that works is n2 = {n_ok}"
    )


def resolve_config(config: TubeMPCConfig, params: AUVParams, path: Path, initial_error=None) -> TubeMPCConfig:
    """``config`` with its ``"auto"`` constants computed, validated by :func:`check_tightening`
    and, given the run's ``initial_error`` (``Z_nom(0)``), by
    :func:`~sqp_tube.tube.reach.check_reach` (Problem 1 reaches its terminal set within N1).

    Declared (numeric) ``L_x``/``L_omega`` other than the paper's defaults are compared
    with the computed ones and a :class:`TubeConstantsWarning` names both when one is
    below. The paper's defaults (1.8, 0.001) are below the computed ones for the Falcon
    on the state set ς; they are accepted silently, since the reproduction uses them
    (the design and the report show the difference).
    """
    auto_lip = "auto" in (config.L_x, config.L_omega)
    explicit = config.L_x != PAPER_L_X or config.L_omega != PAPER_L_OMEGA
    auto_cont = config.tightening_kind == "contraction" and "auto" in (config.contraction_rate,
                                                                     config.contraction_step)
    if auto_cont and config.prediction_hold == "thrust":
        raise ValueError("TubeMPCConfig: tightening_kind='contraction' with contraction_rate/contraction_step='auto' "
                         "is computed for prediction_hold='error_input' only; give the numbers")
    if auto_lip or explicit or auto_cont:
        d = design(params, path, config, with_contraction=auto_cont)
        lip = {"L_x": d.L_x_thrust if config.prediction_hold == "thrust" else d.L_x, "L_omega": d.L_omega}
        changes = {name: value for name, value in lip.items() if getattr(config, name) == "auto"}
        for name, value in lip.items():
            declared = getattr(config, name)
            if declared != "auto" and explicit and declared < value:
                warnings.warn(
                    f"TubeMPCConfig.{name} = {declared:g} is below the {value:.4g} computed from the model "
                    f"on ‖Z‖_Q̄ ≤ {d.region.radius:g} (prediction_hold={config.prediction_hold!r})",
                    TubeConstantsWarning, stacklevel=3,
                )
        if auto_cont:
            c = d.contraction
            if not c.contracts:
                raise ValueError(f"TubeMPCConfig: tightening_kind='contraction': the error dynamics under "
                                 f"local_gain do not contract on ‖Z‖_Q̄ ≤ {d.region.radius:g} (ρ = {c.rate:.4g})")
            if config.contraction_rate == "auto":
                changes["contraction_rate"] = c.rate
            if config.contraction_step == "auto":
                changes["contraction_step"] = c.step_disturbance_qbar
        if changes:
            config = config.replace(**changes)
    check_tightening(config)
    if initial_error is not None:
        check_reach(config, params, path, initial_error)
    return config
