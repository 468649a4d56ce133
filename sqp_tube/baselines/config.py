"""Settings of the comparison controllers (design §12): one frozen dataclass each.

Every default is design §12's (for MPC1 and MPC2, "weights as Problem 1", i.e.
design §8–9). Matrices may be given as arrays or nested lists; they are
converted to read-only float arrays and validated at construction, with a
``ValueError`` naming the class and the field.

* :class:`ErrorModelMPCConfig` — MPC1 (Shen, Shi, Buckham 2017);
* :class:`AncillaryTubeNMPCConfig` — MPC2 (Mayne, Kerrigan, van Wyk, Falugi 2011);
* :class:`LyapunovMPCConfig` — LMPC (Shen, Shi, Buckham 2018);
* :class:`LyapunovMPCESOConfig` — MPC3, LMPC with an extended state observer.

The QP and SQP settings shared by all four live in :class:`SolverSettings`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Literal

import numpy as np

from sqp_tube.config import TubeMPCConfig

__all__ = [
    "SolverSettings",
    "ErrorModelMPCConfig",
    "AncillaryTubeNMPCConfig",
    "LyapunovMPCConfig",
    "LyapunovMPCESOConfig",
]


def _diag(*values: float):
    return field(default_factory=lambda: np.diag(np.array(values, dtype=float)))


def _local_gain() -> np.ndarray:
    return np.hstack([0.5 * np.eye(3), -np.eye(3)])


def _matrix(obj: Any, name: str, shape: tuple[int, int], kind: str | None) -> None:
    """Convert field ``name`` to a read-only float array and check shape/definiteness."""
    cls = type(obj).__name__
    try:
        arr = np.array(getattr(obj, name), dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{cls}.{name} must be a numeric {shape[0]}x{shape[1]} matrix") from exc
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise ValueError(f"{cls}.{name} must be a finite {shape[0]}x{shape[1]} matrix, got shape {arr.shape}")
    if kind is not None:
        if not np.allclose(arr, arr.T):
            raise ValueError(f"{cls}.{name} must be symmetric")
        lo = float(np.min(np.linalg.eigvalsh(arr)))
        if (kind == "pd" and lo <= 0.0) or (kind == "psd" and lo < -1e-12):
            what = "positive definite" if kind == "pd" else "positive semidefinite"
            raise ValueError(f"{cls}.{name} must be {what} (smallest eigenvalue {lo:.3g})")
    arr.setflags(write=False)
    object.__setattr__(obj, name, arr)


def _positive_int(obj: Any, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
            raise ValueError(f"{type(obj).__name__}.{name} must be a positive integer, got {v!r}")


def _real(obj: Any, names: tuple[str, ...], positive: bool) -> None:
    for name in names:
        v = getattr(obj, name)
        ok = not isinstance(v, bool) and isinstance(v, int | float | np.integer | np.floating)
        if ok:
            v = float(v)
            ok = math.isfinite(v) and (v > 0.0 if positive else v >= 0.0)
        if not ok:
            what = "positive" if positive else "non-negative"
            raise ValueError(f"{type(obj).__name__}.{name} must be {what} and finite, got {getattr(obj, name)!r}")


@dataclass(frozen=True)
class SolverSettings:
    """QP and SQP settings shared by the comparison controllers (design §10).

    Attributes
    ----------
    sqp_iterations : int
        1 = real-time iteration (one QP per step); > 1 = full SQP with a merit line search.
    sqp_tol : float
        Step-size tolerance that ends a full SQP early.
    qp_eps_abs : float
        Absolute QP tolerance.
    qp_eps_rel : float
        Relative QP tolerance.
    qp_max_iter : int
        Iteration cap of each QP solve.
    qp_time_limit : float or None
        Time limit (s) of each QP solve, or ``None``; bounds the step latency.
    qp_options : dict
        Extra back-end options (passed through to the solver).
    on_bad_measurement : {'raise', 'hold'}
        Bad input to ``step``: raise ``ValueError``, or hold the last safe thrust and flag.
    history_size : int
        Capacity of ``controller.history`` (a ring buffer of step records).
    step_budget : float or None
        Longest a call may take (s), as :attr:`sqp_tube.TubeMPCConfig.step_budget`:
        QP time limits and SQP iterations from the time left, cut-short solves flagged
        (reason ``budget``); needs back-ends that stop a solve at a time limit. A budget
        shorter than the step's last QP (measured at construction) is refused there.
    degraded_after : int
        Consecutive fallbacks after which a second :class:`~sqp_tube.health.ControllerDegraded`
        warning is issued (the first comes at the onset of fallbacks).
    hold_limit_s : float
        With ``on_bad_measurement="hold"``: a thrust held longer than this (consecutive held
        steps × δ) is replaced by zero thrust, with a ControllerDegraded warning, until a good
        step.
    on_time_gap : {'raise', 'reanchor'}
        A step time off the grid ``t_last + δ`` (beyond 1e-6 δ): ``"raise"`` a ValueError naming
        ``t`` and the expected time, or ``"reanchor"``: accept it and flag the step
        (``StepRecord.off_grid``). In hold mode an off-grid time is always re-anchored.
    """

    sqp_iterations: int = 1
    """1 = real-time iteration (one QP per step); > 1 = full SQP with a merit line search."""
    sqp_tol: float = 1e-8
    """Step-size tolerance that ends a full SQP early."""
    qp_eps_abs: float = 1e-5
    """Absolute QP tolerance."""
    qp_eps_rel: float = 1e-5
    """Relative QP tolerance."""
    qp_max_iter: int = 4000
    """Iteration cap of each QP solve."""
    qp_time_limit: float | None = 0.05
    """Time limit (s) of each QP solve, or ``None``; bounds the step latency."""
    qp_options: dict = field(default_factory=dict)
    """Extra back-end options (passed through to the solver)."""
    on_bad_measurement: Literal["raise", "hold"] = "raise"
    """Bad input to ``step``: raise ``ValueError``, or hold the last safe thrust and flag."""
    history_size: int = 10_000
    """Capacity of ``controller.history`` (a ring buffer of step records)."""
    degraded_after: int = 5
    hold_limit_s: float = 3.0
    on_time_gap: Literal["raise", "reanchor"] = "raise"
    step_budget: float | None = None
    """Longest a call may take (s); ``None``: no budget (see :attr:`TubeMPCConfig.step_budget`)."""

    def __post_init__(self) -> None:
        _positive_int(self, "sqp_iterations", "qp_max_iter", "history_size", "degraded_after")
        _real(self, ("hold_limit_s",), positive=True)
        if self.on_time_gap not in ("raise", "reanchor"):
            raise ValueError(
                f"{type(self).__name__}.on_time_gap must be 'raise' or 'reanchor', got {self.on_time_gap!r}"
            )
        if self.step_budget is not None:
            _real(self, ("step_budget",), positive=True)
        _real(self, ("qp_eps_abs",), positive=True)
        _real(self, ("qp_eps_rel", "sqp_tol"), positive=False)
        if self.qp_time_limit is not None:
            _real(self, ("qp_time_limit",), positive=True)
        if not isinstance(self.qp_options, dict):
            raise ValueError(f"{type(self).__name__}.qp_options must be a dict, got {self.qp_options!r}")
        if self.on_bad_measurement not in ("raise", "hold"):
            raise ValueError(
                f"{type(self).__name__}.on_bad_measurement must be 'raise' or 'hold', got {self.on_bad_measurement!r}"
            )

    def qp_settings(self) -> dict:
        """Settings for :func:`solvers.get`."""
        return {
            "eps_abs": self.qp_eps_abs,
            "eps_rel": self.qp_eps_rel,
            "max_iter": self.qp_max_iter,
            "time_limit": self.qp_time_limit,
            "options": dict(self.qp_options),
        }

    def _solver_fields(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(SolverSettings)}

    def replace(self, **changes):
        """A copy with some fields changed (validated).

        Parameters
        ----------
        **changes
            Field values to change, by name.
        """
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        unknown = set(changes) - set(values)
        if unknown:
            raise TypeError(f"{type(self).__name__} has no field(s) {sorted(unknown)}")
        values.update(changes)
        return type(self)(**values)

    @classmethod
    def from_tube_config(cls, config: TubeMPCConfig, **changes):
        """This controller's settings taking every field it shares with ``config``
        (a scenario's :class:`~sqp_tube.config.TubeMPCConfig`: δ, weights, QP
        settings …); ``changes`` override. Used by the ``sqp-tube`` factories."""
        if not isinstance(config, TubeMPCConfig):
            raise TypeError(f"config must be a TubeMPCConfig, got {type(config).__name__}")
        names = {f.name for f in fields(cls)}
        values = {k: getattr(config, k) for k in cls._TUBE_FIELDS if k in names}
        values.update(cls._renamed(config))
        values.update(changes)
        return cls(**values)

    #: Fields copied verbatim from a TubeMPCConfig by :meth:`from_tube_config`.
    _TUBE_FIELDS: ClassVar[tuple[str, ...]] = (
        "sqp_iterations",
        "sqp_tol",
        "qp_eps_abs",
        "qp_eps_rel",
        "qp_max_iter",
        "qp_time_limit",
        "qp_options",
        "on_bad_measurement",
        "history_size",
        "degraded_after",
        "hold_limit_s",
        "on_time_gap",
        "step_budget",
        "dt",
    )

    @classmethod
    def _renamed(cls, config: TubeMPCConfig) -> dict:
        return {}


# ------------------------------------------------------------------- Problem 1 fields
@dataclass(frozen=True)
class _NominalSettings(SolverSettings):
    """The Problem 1 formulation (design §8) shared by MPC1 and MPC2: weights, sets, the
    local controller, slacks and the norm treatment, with their validation."""

    dt: float = 0.1
    """Sampling interval δ (s)."""
    Q: np.ndarray = _diag(1, 1, 1, 1, 1, 1)
    """Problem 1 stage weight on the error state (6×6, positive definite)."""
    R: np.ndarray = _diag(0.1, 0.1, 0.1)
    """Problem 1 stage weight on the error input (3×3, positive semidefinite)."""
    terminal_weight: np.ndarray = _diag(1, 1, 1, 1, 1, 1)
    """Q_f of Problem 1's terminal cost ``½ X_Nᵀ Q_f X_N`` (not multiplied by δ)."""
    sigma: float = 0.33
    """Radius σ of the (soft) terminal set ``‖X_N‖ ≤ σ``."""
    varsigma: float = 5.0
    """Radius ς of the (soft) state set ``‖X_k‖ ≤ ς``."""
    local_gain: np.ndarray = field(default_factory=_local_gain)
    """Local controller ``V^L = K X`` (3×6): first guess, plan extension, long-fallback feedback."""
    slack_l1: float = 1e4
    """Exact L1 penalty weight of soft-constraint slacks (slacks stored scaled by it)."""
    slack_l2: float = 1.0
    """L2 penalty weight of soft-constraint slacks."""
    norm_mode: Literal["auto", "linearized", "soc"] = "auto"
    """Problem 1's norm constraints as cut + box (any back-end) or exact second-order cones (Clarabel);
    ``"auto"``: exact cones where the back-end takes them."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _matrix(self, "Q", (6, 6), "pd")
        _matrix(self, "R", (3, 3), "psd")
        _matrix(self, "terminal_weight", (6, 6), "psd")
        _matrix(self, "local_gain", (3, 6), None)
        _real(self, ("dt", "sigma", "varsigma", "slack_l1"), positive=True)
        _real(self, ("slack_l2",), positive=False)
        if self.sigma >= self.varsigma:
            raise ValueError(
                f"{type(self).__name__}.sigma ({self.sigma}) must be smaller than varsigma ({self.varsigma})"
            )
        if self.norm_mode not in ("auto", "linearized", "soc"):
            raise ValueError(
                f"{type(self).__name__}.norm_mode must be 'auto', 'linearized' or 'soc', got {self.norm_mode!r}"
            )

    _TUBE_FIELDS = (
        *SolverSettings._TUBE_FIELDS,
        "Q",
        "R",
        "terminal_weight",
        "sigma",
        "varsigma",
        "local_gain",
        "slack_l1",
        "slack_l2",
        "norm_mode",
    )

    def _nominal_fields(self) -> dict:
        """The fields of Problem 1 as :class:`~sqp_tube.config.TubeMPCConfig` keywords."""
        names = ("dt", "Q", "R", "terminal_weight", "sigma", "varsigma", "local_gain", "slack_l1", "slack_l2",
                 "norm_mode")
        return {name: getattr(self, name) for name in names} | self._solver_fields()


# ----------------------------------------------------------------------------- MPC1
@dataclass(frozen=True)
class ErrorModelMPCConfig(_NominalSettings):
    """Settings of MPC1 (:class:`~sqp_tube.baselines.ErrorModelMPC`): Problem 1's
    formulation (design §8) re-solved each step from the measured error state with
    the actual thrust limits (α = 1). Defaults: design §8 ("weights as Problem 1").

    Attributes
    ----------
    dt : float
        Sampling interval δ (s).
    Q : ndarray
        Problem 1 stage weight on the error state (6×6, positive definite).
    R : ndarray
        Problem 1 stage weight on the error input (3×3, positive semidefinite).
    terminal_weight : ndarray
        Q_f of Problem 1's terminal cost ``½ X_Nᵀ Q_f X_N`` (not multiplied by δ).
    sigma : float
        Radius σ of the (soft) terminal set ``‖X_N‖ ≤ σ``.
    varsigma : float
        Radius ς of the (soft) state set ``‖X_k‖ ≤ ς``.
    local_gain : ndarray
        Local controller ``V^L = K X`` (3×6): first guess, plan extension, long-fallback
        feedback.
    slack_l1 : float
        Exact L1 penalty weight of soft-constraint slacks (slacks stored scaled by it).
    slack_l2 : float
        L2 penalty weight of soft-constraint slacks.
    norm_mode : {'auto', 'linearized', 'soc'}
        Problem 1's norm constraints as cut + box (any back-end) or exact second-order cones
        (Clarabel); ``"auto"``: exact cones where the back-end takes them.
    horizon : int
        Prediction horizon N (stages), Problem 1's N1.
    """

    horizon: int = 7
    """Prediction horizon N (stages), Problem 1's N1."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive_int(self, "horizon")

    @classmethod
    def _renamed(cls, config: TubeMPCConfig) -> dict:
        return {"horizon": config.n1}

    def problem_config(self) -> TubeMPCConfig:
        """The equivalent Problem 1 settings, with α = 1 (the actual thrust limits)."""
        # (the comparison controllers' QPs all go to their back-ends: p1_lq_solve=p2_lq_solve=False)
        return TubeMPCConfig(
            n1=self.horizon, n2=self.horizon, alpha=1.0, p1_lq_solve=False, p2_lq_solve=False, **self._nominal_fields()
        )


# ----------------------------------------------------------------------------- MPC2
@dataclass(frozen=True)
class AncillaryTubeNMPCConfig(_NominalSettings):
    """Settings of MPC2 (:class:`~sqp_tube.baselines.AncillaryTubeNMPC`, Mayne et al.):
    the nominal Problem 1 (design §8) and an ancillary NMPC tracking its plan
    ``min Σ δ(‖X_k − Z̄_k‖²_Q' + ‖U_k − V̄_k‖²_R')`` with the actual thrust limits and
    a soft terminal equality ``X_N2 = Z̄_N2`` (design §12). Defaults: design §8–9.

    Attributes
    ----------
    dt : float
        Sampling interval δ (s).
    Q : ndarray
        Problem 1 stage weight on the error state (6×6, positive definite).
    R : ndarray
        Problem 1 stage weight on the error input (3×3, positive semidefinite).
    terminal_weight : ndarray
        Q_f of Problem 1's terminal cost ``½ X_Nᵀ Q_f X_N`` (not multiplied by δ).
    sigma : float
        Radius σ of the (soft) terminal set ``‖X_N‖ ≤ σ``.
    varsigma : float
        Radius ς of the (soft) state set ``‖X_k‖ ≤ ς``.
    local_gain : ndarray
        Local controller ``V^L = K X`` (3×6): first guess, plan extension, long-fallback
        feedback.
    slack_l1 : float
        Exact L1 penalty weight of soft-constraint slacks (slacks stored scaled by it).
    slack_l2 : float
        L2 penalty weight of soft-constraint slacks.
    norm_mode : {'auto', 'linearized', 'soc'}
        Problem 1's norm constraints as cut + box (any back-end) or exact second-order cones
        (Clarabel); ``"auto"``: exact cones where the back-end takes them.
    n1 : int
        Horizon N1 of the nominal Problem 1.
    n2 : int
        Horizon N2 of the ancillary problem; N2 ≤ N1.
    alpha : float
        Scaling α ∈ (0, 1] of the nominal thrust limits (the scenario's α).
    Q2 : ndarray
        Q' of the ancillary problem: weight on ``X_k − Z̄_k`` (6×6, positive definite).
    R2 : ndarray
        R' of the ancillary problem: weight on ``U_k − V̄_k`` (3×3, positive semidefinite).
    """

    n1: int = 7
    """Horizon N1 of the nominal Problem 1."""
    n2: int = 7
    """Horizon N2 of the ancillary problem; N2 ≤ N1."""
    alpha: float = 0.95
    """Scaling α ∈ (0, 1] of the nominal thrust limits (the scenario's α)."""
    Q2: np.ndarray = _diag(1, 1, 1, 1, 1, 1)
    """Q' of the ancillary problem: weight on ``X_k − Z̄_k`` (6×6, positive definite)."""
    R2: np.ndarray = _diag(0.1, 0.1, 0.1)
    """R' of the ancillary problem: weight on ``U_k − V̄_k`` (3×3, positive semidefinite)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive_int(self, "n1", "n2")
        if self.n2 > self.n1:
            raise ValueError(f"{type(self).__name__}: N2 ({self.n2}) must not exceed N1 ({self.n1})")
        _matrix(self, "Q2", (6, 6), "pd")
        _matrix(self, "R2", (3, 3), "psd")
        if not (0.0 < float(self.alpha) <= 1.0):
            raise ValueError(f"{type(self).__name__}.alpha must lie in (0, 1], got {self.alpha!r}")

    _TUBE_FIELDS = (*_NominalSettings._TUBE_FIELDS, "n1", "n2", "alpha", "Q2", "R2")

    def nominal_config(self) -> TubeMPCConfig:
        """The settings of the nominal Problem 1 (and the shared QP settings)."""
        return TubeMPCConfig(  # (p1_lq_solve=False: as problem_config)
            n1=self.n1, n2=self.n2, alpha=self.alpha, Q2=self.Q2, R2=self.R2, p1_lq_solve=False, p2_lq_solve=False,
            **self._nominal_fields(),
        )


# ----------------------------------------------------------------------------- LMPC
@dataclass(frozen=True)
class LyapunovMPCConfig(SolverSettings):
    """Settings of LMPC (:class:`~sqp_tube.baselines.LyapunovMPC`, Shen, Shi, Buckham 2018).

    The prediction uses the vehicle model in inertial coordinates (state
    ``x = [x, y, ψ, u, v, r]``, input τ); the cost is
    ``Σ_{k<N} (‖x_k − x_ref,k‖²_Q + ‖τ_k‖²_R) + ‖x_N − x_ref,N‖²_{Q_f}`` exactly as
    design §12 writes it (no δ factor, no ½). Defaults: design §12.

    Attributes
    ----------
    dt : float
        Sampling interval δ (s).
    horizon : int
        Prediction horizon N (stages).
    Q : ndarray
        Stage weight on ``x_k − x_ref,k`` (6×6, positive semidefinite).
    R : ndarray
        Stage weight on the thrust τ_k (3×3, positive definite), in (N, N, N m)⁻².
    Q_f : ndarray
        Terminal weight on ``x_N − x_ref,N`` (6×6, positive semidefinite).
    Lambda : ndarray
        Λ of the backstepping law, ``η̇_r = η̇_d − Λ η̃`` (3×3, positive definite).
    K_p : ndarray
        K_p of the backstepping law and of ``V = ½ sᵀM*s + ½ η̃ᵀK_pη̃`` (3×3, positive
        definite).
    K_d : ndarray
        K_d of the backstepping law (3×3, positive definite).
    contraction : bool
        Impose the contraction constraint ``V̇(x, τ_0) ≤ V̇(x, τ_aux(x))`` on the first
        move.
    saturate_auxiliary : bool
        Saturate ``τ_aux`` to the thrust box before it enters the contraction constraint, so
        that the constraint and the box always have a common point (τ_aux itself); without
        it the QP is infeasible whenever the auxiliary law asks for more thrust than exists.
    substeps : int
        RK4 steps per interval of the vehicle prediction (thrust held).
    qp_eps_abs, qp_eps_rel : float
        QP tolerances, 1e-8 (not the tube MPC's 1e-5, and not taken from a
        TubeMPCConfig): under the 10⁵ position weights a 1e-5 solve tracks 1.6–2.3×
        worse than the converged controller; at 1e-8 one QP per step (RTI) tracks as
        the converged SQP does.
    """

    dt: float = 0.1
    """Sampling interval δ (s)."""
    horizon: int = 5
    """Prediction horizon N (stages)."""
    Q: np.ndarray = _diag(1e5, 1e5, 1e3, 1e2, 1e2, 1e2)
    """Stage weight on ``x_k − x_ref,k`` (6×6, positive semidefinite)."""
    R: np.ndarray = _diag(1e-4, 1e-4, 1e-4)
    """Stage weight on the thrust τ_k (3×3, positive definite), in (N, N, N m)⁻²."""
    Q_f: np.ndarray = _diag(1e3, 1e3, 1e2, 10, 10, 10)
    """Terminal weight on ``x_N − x_ref,N`` (6×6, positive semidefinite)."""
    Lambda: np.ndarray = _diag(1, 1, 1)
    """Λ of the backstepping law, ``η̇_r = η̇_d − Λ η̃`` (3×3, positive definite)."""
    K_p: np.ndarray = _diag(1, 1, 1)
    """K_p of the backstepping law and of ``V = ½ sᵀM*s + ½ η̃ᵀK_pη̃`` (3×3, positive definite)."""
    K_d: np.ndarray = _diag(1, 1, 1)
    """K_d of the backstepping law (3×3, positive definite)."""
    contraction: bool = True
    """Impose the contraction constraint ``V̇(x, τ_0) ≤ V̇(x, τ_aux(x))`` on the first move."""
    saturate_auxiliary: bool = True
    """Saturate ``τ_aux`` to the thrust box before it enters the contraction constraint, so
    that the constraint and the box always have a common point (τ_aux itself); without it
    the QP is infeasible whenever the auxiliary law asks for more thrust than exists."""
    substeps: int = 1
    """RK4 steps per interval of the vehicle prediction (thrust held)."""
    qp_eps_abs: float = 1e-8
    """Absolute QP tolerance; tighter than the tube MPC's 1e-5: under the 10⁵ position
    weights a 1e-5 solve leaves the thrust far enough from the optimum that the closed
    loop tracks 1.6–2.3× worse than the converged controller, at 1e-8 one QP per step
    (RTI) tracks as the converged SQP does."""
    qp_eps_rel: float = 1e-8
    """Relative QP tolerance (see ``qp_eps_abs``)."""

    #: The QP tolerances are not taken from a TubeMPCConfig (see ``qp_eps_abs``).
    _TUBE_FIELDS = tuple(f for f in SolverSettings._TUBE_FIELDS if f not in ("qp_eps_abs", "qp_eps_rel"))

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive_int(self, "horizon", "substeps")
        _matrix(self, "Q", (6, 6), "psd")
        _matrix(self, "Q_f", (6, 6), "psd")
        _matrix(self, "R", (3, 3), "pd")
        for name in ("Lambda", "K_p", "K_d"):
            _matrix(self, name, (3, 3), "pd")
        _real(self, ("dt",), positive=True)
        for name in ("contraction", "saturate_auxiliary"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ValueError(f"{type(self).__name__}.{name} must be a bool, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class LyapunovMPCESOConfig(LyapunovMPCConfig):
    """Settings of MPC3 (:class:`~sqp_tube.baselines.LyapunovMPCESO`): LMPC plus a linear
    extended state observer per velocity channel (design §12). Defaults: design §12.

    Attributes
    ----------
    observer_bandwidth : float
        ESO bandwidth ω_o (rad/s): gains ``β1 = 2ω_o``, ``β2 = ω_o²`` (double pole at −ω_o).
    observer_substeps : int
        RK4 steps per interval of the observer (the measured ν interpolated linearly).
    """

    observer_bandwidth: float = 3.0
    """ESO bandwidth ω_o (rad/s): gains ``β1 = 2ω_o``, ``β2 = ω_o²`` (double pole at −ω_o)."""
    observer_substeps: int = 10
    """RK4 steps per interval of the observer (the measured ν interpolated linearly)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _real(self, ("observer_bandwidth",), positive=True)
        _positive_int(self, "observer_substeps")
