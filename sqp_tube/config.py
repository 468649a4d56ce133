"""Configuration of the tube MPC (design §7–10): every default in one dataclass."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

__all__ = ["ConfigTypeError", "TubeMPCConfig"]


def _diag(*values: float):
    return field(default_factory=lambda: np.diag(np.array(values, dtype=float)))


class ConfigTypeError(TypeError, ValueError):
    """A field of the wrong type: both a ``TypeError`` and a ``ValueError`` (bad input)."""


def _real(cfg, name: str, what: str = "a real number") -> float:
    """The field as a float; a ``TypeError`` naming it for bool, str, None and non-numbers."""
    v = getattr(cfg, name)
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        raise ConfigTypeError(f"TubeMPCConfig.{name} must be {what}, got {v!r}")
    object.__setattr__(cfg, name, float(v))
    return float(v)


def _array(cfg, name: str) -> np.ndarray:
    """The field as a float array; a ``ValueError`` naming it if it is not numeric."""
    v = getattr(cfg, name)
    try:
        arr = np.array(v, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"TubeMPCConfig.{name} must be a numeric array, got {v!r}") from exc
    return arr


#: Fields that take ``"auto"`` (computed from the model by :mod:`sqp_tube.tube`).
_AUTO_FIELDS = ("L_x", "L_omega", "contraction_rate", "contraction_step")


def _local_gain() -> np.ndarray:
    return np.hstack([0.5 * np.eye(3), -np.eye(3)])


@dataclass(frozen=True)
class TubeMPCConfig:
    """Settings of :class:`sqp_tube.TubeMPC`; defaults are design §8–9 (the paper's §V-A).

    Matrices may be given as arrays or nested lists; they are converted to
    float arrays and validated at construction (``ValueError`` naming the field).

    Attributes
    ----------
    dt : float
        Sampling interval δ (s).
    n1 : int
        Horizon N1 of Problem 1 (nominal MPC).
    n2 : int
        Horizon N2 of Problem 2 (ancillary tube MPC); N2 ≤ N1.
    Q : ndarray
        Stage weight on the nominal error state Z (6×6, positive definite).
    R : ndarray
        Stage weight on the nominal error input V (3×3, positive semidefinite).
    terminal_weight : ndarray
        Q_f of Problem 1's terminal cost ``½ Z_Nᵀ Q_f Z_N`` (not multiplied by δ).
    sigma : float
        Radius σ of the terminal set ``‖Z_N‖ ≤ σ``.
    varsigma : float
        Radius ς of the state set ``‖Z_k‖ ≤ ς``.
    alpha : float
        Scaling α ∈ (0, 1] of the nominal thrust limits (Remark 1: 𝕍_e = α 𝕌_e).
    local_gain : ndarray
        Local controller ``V^L = K Z`` (3×6), ``K = [0.5 I3, −I3]``; extends the plan.
    Q2 : ndarray
        Q' of Problem 2: weight on ``X_k − Z̄_k`` (6×6, positive definite).
    R2 : ndarray
        R' of Problem 2: weight on U (3×3, positive semidefinite).
    P_tube : ndarray
        P' of Problem 2: weight on ``E_k = [S_k, γ_k]`` (2×2, positive definite).
    Qbar : ndarray
        Shape Q̄ of the tube ``‖X − Z̄‖_Q̄ ≤ S`` and of 𝕏_e (6×6, positive definite).
    L_x : float or {'auto'}
        Lipschitz constant L_x of Assumption 1; ``"auto"``: computed by the tube design
        (:func:`sqp_tube.tube.design`) over ``design_radius``.
    L_omega : float or {'auto'}
        Lipschitz constant L_ω of Assumption 1 (per unit of force); ``"auto"``: computed.
    omega_bar : ndarray
        Declared disturbance bound ω̄ per axis (N, N, N m); default ω̄1.
    S_max : float
        Upper bound S̄ of the tube size.
    gamma_max : float
        Upper bound γ̄ of the tube growth rate γ = Ṡ (γ has no lower bound).
    c : float
        Radius c of the set 𝕏_e = {‖X − Z̄_{N2}‖_Q̄ ≤ c}.
    initial_tube_size : float or {'auto'}
        S(0): ``"auto"`` = clip(μ_{N2} − N2 δ γ̄, 0, S̄) (design §9), or a number (0 = paper).
    prediction_hold : {'error_input', 'thrust'}
        What the prediction holds over an interval: the paper's error input V, or the thrust
        τ as the vehicle does (design §7).
    rk4_substeps : int
        RK4 steps per stage of Problem 2's thrust-hold prediction
        (``prediction_hold="thrust"``); 1 = one step of δ (design §7). With the plant's own 10
        the one-step prediction matches the undisturbed plant to ≈1e-8; one step to ≈1e-3 on
        the paper's scenario. Values > 1 evaluate the path at the substep times
        (``AncillaryProblem(..., path=...)``).
    slack_l1 : float
        Exact L1 penalty weight of soft-constraint slacks.
    slack_l2 : float
        L2 penalty weight of soft-constraint slacks.
    norm_mode : {'auto', 'linearized', 'soc'}
        Norm constraints as cut + box (``"linearized"``, any back-end) or exact second-order
        cones (``"soc"``, Clarabel); ``"auto"``: exact cones where the back-end takes them
        (the controller's ``config`` then holds the choice made).
    sqp_iterations : int
        1 = real-time iteration; > 1 = full SQP with merit line search (for RTI studies).
    sqp_tol : float
        Step-size tolerance that ends a full SQP early.
    cold_start : {'converge', 'schedule'}
        How Problem 1's cold start (the first step after construction or ``reset()``) is
        solved without a ``step_budget``. ``"converge"`` (default): by the cold start's own
        solver (:class:`sqp_tube.cold_start.ColdStartSolver`: SQP with exact cones on
        Clarabel, up to ``cold_start_converge_iterations`` iterations) until its plan is
        usable, as :meth:`TubeMPC.initialize` does, whatever the controller's back-end; if
        it finds none, the schedule below follows; a re-iteration of Problem 1
        (``nominal_reiterate_tol``) is the same solver's too. ``"schedule"``: ``cold_start_iterations``
        SQP iterations on the controller's own back-end (the behaviour before 2026-12-20:
        on OSQP it left the first plan outside its sets by 0.097 / 0.216 on paper-w1 / w2,
        and the closed loop, which keeps that plan, cost 18.9 % / 16.4 % less than the
        converged NLP's; ``docs/results/cold-start.md``). Under a ``step_budget`` the cold
        start runs across the first steps either way.
    cold_start_iterations : int
        SQP iterations on a cold start with ``cold_start="schedule"`` (or after the cold
        start's solver found no usable plan), and when Problem 1 or 2 re-iterates:
        RTI needs a good guess, and the first nominal plan is kept for good.
    nominal_reiterate_tol : float or None
        Problem 1 takes ``cold_start_iterations`` SQP iterations instead of one QP when its
        previous plan left its state or terminal set by more than this, ``max(‖Z̄_N‖ − σ,
        ‖Z̄_k‖ − ς)`` (``None``: always one QP). Such a plan either needed slack (the set
        was out of reach: once it comes within reach the optimum jumps — under ω2 the
        nominal cost is 880 at t = 0 and 22 at t = δ — and one linearisation cannot follow)
        or is not converged. The default, 0.3 % of σ, lets pass the lag of the linearised
        cut (RTI plans leave the terminal set by ~1e-4). Problem 1 runs in the preparation
        phase: no feedback latency. With ``cold_start="converge"`` and no budget the
        re-iteration is the cold start's solver's (exact cones, from the local-law roll-out)
        if its plan is inside its sets, else (and under a budget) the SQP iterations on
        the controller's back-end: under ω2, from the converged first plan, OSQP's first
        QP of that step needs 6 600–21 900 ADMM iterations (25–56 ms, a rescue when it
        reaches ``qp_max_iter``), the cold start's solver 7 interior-point QPs.
    qp_eps_abs : float
        Absolute QP tolerance.
    qp_eps_rel : float
        Relative QP tolerance.
    qp_max_iter : int
        Iteration cap of each QP solve. 10 000 (OSQP's own default is 4 000): the time
        limit, not the cap, is meant to bound a solve — feasible Problem 2 QPs of the
        tube design's short-horizon configurations need up to ~6 900 ADMM iterations
        (about 30 ms, inside the 50 ms limit; docs/results/tube-horizons.md).
    qp_time_limit : float or None
        Time limit (s) of each QP solve, or ``None``; bounds the step latency.
    qp_options : dict
        Extra back-end options (passed through to the solver).
    p2_qp_start : {'solver', 'shifted'}
        Where Problem 2's QP of each instant starts. ``"solver"`` (default): from the
        back-end's own last iterate, the previous instant's solution, where the back-end
        keeps it (OSQP; :attr:`solvers.base.QPBackend.continues_from_last`) and the
        controller took it (a solution, or a cut-short iterate taken up under a budget);
        otherwise (after a fallback, another solver's plan, a line search) and with
        ``"shifted"``, warm-started from the shifted solution the preparation linearised at
        (design §10). The QP is the same either way. On OSQP its ADMM iterations were 25 / 30
        (median) from the solver's iterate against 40 / 50 from the shifted one on paper-w1 /
        paper-w2, at the same closed-loop cost, and 25 / 25 with Problem 2's one
        equilibration pass (``docs/results/hot-path-limits.md``). Problem 1, whose QP does not
        see the measurement, is always warm-started from its shifted solution (10 ADMM
        iterations against 15 from the solver's iterate).
    on_bad_measurement : {'raise', 'hold'}
        Bad input to ``step``: raise ``ValueError``, or hold the last safe thrust and flag.
    history_size : int
        Capacity of ``controller.history`` (a ring buffer of step records).
    degraded_after : int
        Consecutive fallbacks after which a second :class:`~sqp_tube.health.ControllerDegraded`
        warning is issued (the first comes at the onset of fallbacks; design §10.5).
    hold_limit_s : float
        With ``on_bad_measurement="hold"``: a thrust held longer than this (consecutive held
        steps × δ) is replaced by zero thrust, with a ControllerDegraded warning, until a good
        step.
    on_time_gap : {'raise', 'reanchor'}
        A step time off the grid ``t_last + δ`` (beyond 1e-6 δ, e.g. a 5 s gap or 0 → 0.137):
        ``"raise"`` a ValueError naming ``t`` and the expected time, or ``"reanchor"``: the
        nominal state restarts from the measurement and the step is flagged
        (``StepRecord.off_grid``). In hold mode an off-grid time is always re-anchored (holding
        would never catch up).
    tightening_kind : {'lipschitz', 'contraction'}
        μ_k of the tube: the paper's ``L_ω ‖ω̄‖ kδ e^{L_x kδ}`` or the contraction-based ``w̄ (1
        − ρ^k)/(1 − ρ)`` (:mod:`sqp_tube.tube.contraction`).
    contraction_rate : float or {'auto'}
        ρ ∈ (0, 1) of the contraction tightening; ``"auto"``: computed.
    contraction_step : float or {'auto'}
        w̄ (Q̄-norm) of the contraction tightening; ``"auto"``: computed.
    design_radius : float or None
        Radius of the ball ``‖Z‖_Q̄ ≤ ρ`` on which ``"auto"`` constants are computed
        (:func:`sqp_tube.tube.design`); ``None``: the state set ς.
    step_budget : float or None
        Longest a call may take (s), measurement in to thrust out: ``step()``, or each of
        ``prepare()`` and ``feedback()`` when the phases are split; ``None``: no budget (design
        §10.4). QP time limits and SQP iterations then come from the time left, a solve that
        runs out keeps its last usable iterate or falls back (flagged ``cut_short``, reason
        ``budget``), and without :meth:`TubeMPC.initialize` the cold start runs across the first
        steps while the vehicle follows its current iterate (:mod:`sqp_tube.cold_start`). Needs
        back-ends that stop a solve at a time limit (OSQP, Clarabel).
    cold_start_converge_iterations : int
        At most this many SQP iterations of the cold start's own solver
        (:class:`sqp_tube.cold_start.ColdStartSolver`), before the loop
        (:meth:`TubeMPC.initialize`) or across the first steps under a ``step_budget``; it
        ends once its plan is usable. Problem 2's converged solve in ``initialize()`` too.
    p1_rescue : bool
        Without a ``step_budget``, a Problem 1 solve that fails (its QP at ``max_iter``,
        infeasible, a numerical error) is solved again by the cold start's own solver
        (exact cones on Clarabel, up to ``cold_start_converge_iterations`` SQP iterations)
        from the local-law roll-out before the step falls back; a plan it finds usable and
        inside its sets (set excess ≤ ``nominal_reiterate_tol``: not one whose terminal set
        is out of reach) is taken up and the step is flagged ``p1_rescued`` (the record's
        ``p1_status`` stays the failed solve's). It costs milliseconds, once: under ω2 the
        QP of the step after a converged first plan needs 21 875 ADMM iterations and
        otherwise falls back for good (``docs/results/cold-start.md``). Under a budget there is no time for it: the
        shifted plan applies. ``degraded_after`` rescued steps in a row raise one
        ``ControllerDegraded`` warning. ``False``: the fallback of design §10 at once.
    p2_rescue : bool
        Without a ``step_budget``, a Problem 2 solve on a back-end without cones that fails
        is solved again with exact cones on Clarabel
        (:class:`sqp_tube.cold_start.AncillaryColdStart`, from the cold guess along the
        nominal plan) before the step falls back; its solution is taken up and the step
        flagged ``p2_rescued`` (``p2_status`` stays the failed solve's). Around a plan that
        keeps a terminal slack (N1 below the terminal set's reach: N1 = 5, 6 on paper-w1)
        OSQP's Problem 2 reports primal infeasibility, falsely (Clarabel solves those QPs):
        with the rescue 6 steps of 200 are rescued and 1 falls back at N1 = N2 = 5, against
        199 fallbacks without it. ``degraded_after`` rescued steps in a row raise one
        ``ControllerDegraded`` warning. ``False``: the fallback of design §10 at once.
    cut_short_tol : float
        Under a ``step_budget``, a Problem 2 QP that its time limit cut short is taken up —
        its last iterate, the step flagged ``cut_short`` but not a fallback — if the solver's
        own primal and dual residuals of that iterate (∞-norm; OSQP reports them, other
        back-ends do not, and theirs are never taken) are both at most this; else the
        step falls back (shifted plan). 0: never. The default 1e-2 (the rows are in m,
        rad, N and tube units) took up 0–3 iterates a run on paper-w1 / paper-w2 at 2 ms
        after ``initialize()`` and moved the closed-loop cost from 4.28–7.04 / 5.73–14.7 to
        4.19–4.75 / 5.65–5.70 (8 interleaved runs each; the converged NLP: 4.49 / 5.81);
        taking every cut-short iterate instead (residuals up to 19) made it worse
        (``docs/results/cold-start.md``).
    initialize_lookahead : int
        :meth:`TubeMPC.initialize` also solves Problem 1 for this many sampling instants
        after ``t0``, as the loop's steps would (Problem 1 never reads a measurement: its
        nominal state evolves by its own plan), and the steps at those instants take the
        plans up instead of solving them — as long as they come at ``t0 + kδ`` with the
        nominal state the look-ahead predicted (else it is dropped and Problem 1 solves
        again). The run is the same as without it; what moves out of the loop are Problem
        1's re-iterations and slow first real-time QPs of the approach stage (8.6 ms at
        t = δ on paper-w2), so that under a ``step_budget`` Problem 2 has the budget to
        itself there. The records of those steps carry ``p1_ahead``, Problem 1's status and
        iterations of the look-ahead and no QP time. Default 20 (2 s: the nominal reaches
        its terminal set in about 2 s on the paper's scenarios); 0: none. Without
        ``initialize()`` and without a ``step_budget``, the first step's cold start
        (``cold_start="converge"``) looks ahead the same way: that step is longer (the
        look-ahead's time is its ``p1_feedback_s``), the steps of the approach are not.
        Measured on OSQP (3 s runs): the first step 14–15 → 18–24 ms on paper-w1 and
        26 → 37–51 ms on paper-w2; the slowest later step 2.8–2.9 → 0.7–1.1 ms and
        8.9–9.2 → 1.7 ms (the re-iteration at t = δ, before the latency's p99). While
        steps take plans up, Problem 1's QP data (``TubeMPC.p1.ws``) is the last instant
        solved ahead, not the step's (its plan ``p1.z`` is the step's); the next Problem 1
        solve writes its own.
    p1_lq_solve : bool
        Problem 1's QP is first solved without the back-end: one Riccati recursion on the
        initial-state and dynamics rows, the slacks at zero, and a small active set of the
        other rows added and dropped one at a time
        (:class:`sqp_tube.ocp.active_lq.ActiveSetLQ`). Its solution is taken — exact, the
        back-end neither updated nor called — when it meets the QP's KKT conditions (every
        row and cone satisfied, multipliers of the right signs, slacks at zero); else the
        back-end solves as before. Problem 1's nominal state decays towards the reference:
        after the approach its QPs have no active inequality, and in the approach a few
        (thrust rows at their limits, the terminal set's cut). The steps that take it are
        marked ``p1_lq`` (0 back-end iterations, no QP time: the recursion's time is the
        controller's own). With exact cones (``norm_mode="soc"``) a QP it does not solve (a
        cone active: the approach) goes next to the compiled stage-structured interior point
        (:class:`sqp_tube.ocp.cone_ipm.ConeInteriorPoint`, the cold start's), then to the
        back-end where that does not end at the optimum; its solves count as a QP solver's
        (``StepRecord.p1_qp_wall_s``, its iterations). ``False``: the back-end solves every
        QP.
    p2_lq_solve : bool
        Problem 2's QP is first solved the same way, with the linearised norms (cut + box
        rows). With exact cones (the Riccati solution, which cannot hold a cone, left the
        tube's cones on all 200 steps of paper-w1 and paper-w2) the first instant's is
        converged with the linearised norms by a Problem 2 of its own
        (:mod:`sqp_tube.ancillary_start`), whose solution the exact cones' then go on from,
        and every later QP goes first to the compiled stage-structured interior point
        (:class:`sqp_tube.ocp.tube_ipm.TubeInteriorPoint`, ``Q̄ = I``; ``StepRecord.p2_ipm``),
        then to the back-end where it does not end at the optimum; its solves count as a QP
        solver's. With the linearised norms, the terminal equality pins ``X_N``, and the
        tube's rows there then all bound ``S_N`` alone: their multipliers are not unique.
        The recursion's are replaced by the least-norm ones
        (:func:`sqp_tube.kernels.lq.last_stage_min_norm`), which the next linearisation's
        curvature reads, as an interior-point or ADMM solver spreads them (the recursion's
        own moved the closed loop: RMS after 2 s +6 % on paper-w1, +18 % on paper-w2; with
        the least-norm ones cost and RMS within 0.1 % of OSQP's, ``bench/p2_riccati_duals.py``).
        The feedback phase then runs no back-end (a joining row that makes the active rows
        dependent takes the place of one whose multiplier reaches zero, as right after the
        cold start; a QP it cannot solve is the back-end's, as before). Steps that take it are
        marked ``p2_lq``. ``False``: the back-end solves every QP (the behaviour before
        2026-12-24).
    """

    dt: float = 0.1
    n1: int = 7
    n2: int = 7
    Q: np.ndarray = _diag(1, 1, 1, 1, 1, 1)
    R: np.ndarray = _diag(0.1, 0.1, 0.1)
    terminal_weight: np.ndarray = _diag(1, 1, 1, 1, 1, 1)
    sigma: float = 0.33
    varsigma: float = 5.0
    alpha: float = 0.95
    local_gain: np.ndarray = field(default_factory=_local_gain)
    Q2: np.ndarray = _diag(1, 1, 1, 1, 1, 1)
    R2: np.ndarray = _diag(0.1, 0.1, 0.1)
    P_tube: np.ndarray = _diag(0.8, 0.2)
    Qbar: np.ndarray = _diag(1, 1, 1, 1, 1, 1)
    L_x: float | Literal["auto"] = 1.8
    L_omega: float | Literal["auto"] = 0.001
    tightening_kind: Literal["lipschitz", "contraction"] = "lipschitz"
    contraction_rate: float | Literal["auto"] = "auto"
    contraction_step: float | Literal["auto"] = "auto"
    design_radius: float | None = None
    omega_bar: np.ndarray = field(default_factory=lambda: np.array([90.0, 250.0, 10.0]))
    S_max: float = 2.0
    gamma_max: float = 0.1
    c: float = 5.0
    initial_tube_size: float | Literal["auto"] = "auto"
    prediction_hold: Literal["error_input", "thrust"] = "error_input"
    rk4_substeps: int = 1
    slack_l1: float = 1e4
    slack_l2: float = 1.0
    norm_mode: Literal["auto", "linearized", "soc"] = "auto"
    sqp_iterations: int = 1
    sqp_tol: float = 1e-8
    cold_start: Literal["converge", "schedule"] = "converge"
    cold_start_iterations: int = 10
    nominal_reiterate_tol: float | None = 1e-3
    qp_eps_abs: float = 1e-5
    qp_eps_rel: float = 1e-5
    qp_max_iter: int = 10000
    qp_time_limit: float | None = 0.05
    qp_options: dict = field(default_factory=dict)
    p2_qp_start: Literal["solver", "shifted"] = "solver"
    on_bad_measurement: Literal["raise", "hold"] = "raise"
    history_size: int = 10_000
    degraded_after: int = 5
    hold_limit_s: float = 3.0
    on_time_gap: Literal["raise", "reanchor"] = "raise"
    step_budget: float | None = None
    cold_start_converge_iterations: int = 100
    p1_rescue: bool = True
    p2_rescue: bool = True
    cut_short_tol: float = 1e-2
    initialize_lookahead: int = 20
    p1_lq_solve: bool = True
    p2_lq_solve: bool = True

    def __post_init__(self) -> None:
        self._check_matrices()
        wb = _array(self, "omega_bar")
        if wb.shape != (3,) or not np.all(np.isfinite(wb)) or np.any(wb < 0):
            raise ValueError(f"TubeMPCConfig.omega_bar must be 3 finite non-negative numbers, got {self.omega_bar!r}")
        wb.setflags(write=False)
        object.__setattr__(self, "omega_bar", wb)
        for name in ("n1", "n2", "rk4_substeps", "sqp_iterations", "cold_start_iterations", "qp_max_iter",
                     "history_size", "degraded_after"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise ValueError(f"TubeMPCConfig.{name} must be a positive integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        if self.n2 > self.n1:
            raise ValueError(f"TubeMPCConfig: N2 ({self.n2}) must not exceed N1 ({self.n1}) (paper §IV-B)")
        for name in ("dt", "sigma", "varsigma", "S_max", "c", "gamma_max", "qp_eps_abs", "slack_l1",
                     "hold_limit_s"):
            v = _real(self, name)
            if not math.isfinite(v) or v <= 0.0:
                raise ValueError(f"TubeMPCConfig.{name} must be positive and finite, got {v!r}")
        for name in ("L_x", "L_omega", "contraction_step", "slack_l2", "qp_eps_rel", "sqp_tol"):
            if name in _AUTO_FIELDS and getattr(self, name) == "auto":
                continue
            v = _real(self, name, "'auto' or a number" if name in _AUTO_FIELDS else "a real number")
            if not math.isfinite(v) or v < 0.0:
                raise ValueError(f"TubeMPCConfig.{name} must be non-negative and finite, got {v!r}")
        if self.design_radius is not None:
            dr = _real(self, "design_radius", "a positive number or None")
            if not (math.isfinite(dr) and dr > 0.0):
                raise ValueError(f"TubeMPCConfig.design_radius must be positive and finite, or None; got {dr!r}")
        if self.contraction_rate != "auto":
            rate = _real(self, "contraction_rate", "'auto' or a number")
            if not (0.0 < rate < 1.0):
                raise ValueError(f"TubeMPCConfig.contraction_rate must be 'auto' or in (0, 1), got {rate!r}")
        alpha = _real(self, "alpha")
        if not (0.0 < alpha <= 1.0):
            raise ValueError(f"TubeMPCConfig.alpha must lie in (0, 1], got {alpha!r}")
        if self.sigma >= self.varsigma:
            raise ValueError(f"TubeMPCConfig.sigma ({self.sigma}) must be smaller than varsigma ({self.varsigma})")
        if self.initial_tube_size != "auto":
            s0 = _real(self, "initial_tube_size", "'auto' or a number")
            if not (0.0 <= s0 <= self.S_max):
                raise ValueError(f"TubeMPCConfig.initial_tube_size must be 'auto' or in [0, S_max], got {s0}")
        for name, allowed in (("prediction_hold", ("error_input", "thrust")),
                              ("tightening_kind", ("lipschitz", "contraction")),
                              ("norm_mode", ("auto", "linearized", "soc")),
                              ("on_bad_measurement", ("raise", "hold")),
                              ("on_time_gap", ("raise", "reanchor")),
                              ("cold_start", ("converge", "schedule")),
                              ("p2_qp_start", ("solver", "shifted"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"TubeMPCConfig.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.step_budget is not None:
            sb = _real(self, "step_budget", "a number of seconds or None")
            if not (math.isfinite(sb) and sb > 0.0):
                raise ValueError(f"TubeMPCConfig.step_budget must be positive and finite, or None; got {sb!r}")
        for name in ("p1_rescue", "p2_rescue", "p1_lq_solve", "p2_lq_solve"):
            v = getattr(self, name)
            if not isinstance(v, bool | np.bool_):
                raise ValueError(f"TubeMPCConfig.{name} must be True or False, got {v!r}")
            object.__setattr__(self, name, bool(v))
        v = self.initialize_lookahead
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 0:
            raise ValueError(f"TubeMPCConfig.initialize_lookahead must be a non-negative integer, got {v!r}")
        object.__setattr__(self, "initialize_lookahead", int(v))
        v = self.cold_start_converge_iterations
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
            raise ValueError(f"TubeMPCConfig.cold_start_converge_iterations must be a positive integer, got {v!r}")
        if self.qp_time_limit is not None:
            tl = _real(self, "qp_time_limit", "a number of seconds or None")
            if not (math.isfinite(tl) and tl > 0.0):
                raise ValueError(f"TubeMPCConfig.qp_time_limit must be positive and finite, or None; got {tl!r}")
        ct = _real(self, "cut_short_tol", "a non-negative number")
        if not (math.isfinite(ct) and ct >= 0.0):
            raise ValueError(f"TubeMPCConfig.cut_short_tol must be non-negative and finite, got {ct!r}")
        object.__setattr__(self, "cut_short_tol", ct)
        if self.nominal_reiterate_tol is not None:
            rs = _real(self, "nominal_reiterate_tol", "a non-negative number or None")
            if not (math.isfinite(rs) and rs >= 0.0):
                raise ValueError(
                    f"TubeMPCConfig.nominal_reiterate_tol must be non-negative and finite, or None; got {rs!r}"
                )
        if not isinstance(self.qp_options, dict):
            raise ConfigTypeError(f"TubeMPCConfig.qp_options must be a dict, got {type(self.qp_options).__name__}")

    def _check_matrices(self) -> None:
        mats = {
            "Q": (6, 6, "pd"), "R": (3, 3, "psd"), "terminal_weight": (6, 6, "psd"), "local_gain": (3, 6, None),
            "Q2": (6, 6, "pd"), "R2": (3, 3, "psd"), "P_tube": (2, 2, "pd"), "Qbar": (6, 6, "pd"),
        }
        for name, (r, c, kind) in mats.items():
            arr = _array(self, name)
            if arr.shape != (r, c) or not np.all(np.isfinite(arr)):
                raise ValueError(f"TubeMPCConfig.{name} must be a finite {r}x{c} matrix, got shape {arr.shape}")
            if kind is not None:
                if not np.allclose(arr, arr.T):
                    raise ValueError(f"TubeMPCConfig.{name} must be symmetric")
                lo = float(np.min(np.linalg.eigvalsh(arr)))
                if (kind == "pd" and lo <= 0.0) or (kind == "psd" and lo < -1e-12):
                    what = "positive definite" if kind == "pd" else "positive semidefinite"
                    raise ValueError(f"TubeMPCConfig.{name} must be {what} (smallest eigenvalue {lo:.3g})")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    # -- derived ------------------------------------------------------------------------
    def _resolved(self, *names: str) -> None:
        unresolved = [n for n in names if getattr(self, n) == "auto"]
        if unresolved:
            raise ValueError(
                f"TubeMPCConfig.{', '.join(unresolved)} = 'auto' must be resolved from the model first "
                "(sqp_tube.tube.resolve_config; TubeMPC does it at construction)"
            )

    def tightening(self) -> np.ndarray:
        """μ_k, k = 0 … N2: ``L_ω ‖ω̄‖₂ (kδ) e^{L_x kδ}`` (design §9.2) or, for
        ``tightening_kind="contraction"``, ``w̄ (1 − ρ^k)/(1 − ρ)``."""
        if self.tightening_kind == "contraction":
            self._resolved("contraction_rate", "contraction_step")
            k = np.arange(self.n2 + 1, dtype=float)
            return self.contraction_step * (1.0 - self.contraction_rate**k) / (1.0 - self.contraction_rate)
        self._resolved("L_x", "L_omega")
        tk = self.dt * np.arange(self.n2 + 1)
        return self.L_omega * float(np.linalg.norm(self.omega_bar)) * tk * np.exp(self.L_x * tk)

    def tube_floor(self, mu: np.ndarray | None = None) -> float:
        """The smallest tube size from which ``S_k ≥ μ_k`` can hold with ``γ ≤ γ̄`` over the
        horizon, ``max_k (μ_k − k δ γ̄)`` clipped to ``[0, S̄]``.

        Parameters
        ----------
        mu : ndarray, shape (N2 + 1,), optional
            The tightening μ_k; default :meth:`tightening`.
        """
        mu = self.tightening() if mu is None else mu
        need = float(np.max(mu - self.dt * self.gamma_max * np.arange(mu.size)))
        return float(np.clip(need, 0.0, self.S_max))

    def initial_tube(self) -> float:
        """S(0) from ``initial_tube_size``; ``"auto"``: the smallest S(0) from which S_k ≥ μ_k
        can hold with ``γ ≤ γ̄`` (for the convex Lipschitz μ_k, ``μ_{N2} − N2 δ γ̄``)."""
        if self.initial_tube_size == "auto" and self.tightening_kind == "contraction":
            return self.tube_floor()
        if self.initial_tube_size == "auto":
            mu_n = float(self.tightening()[-1])
            return float(np.clip(mu_n - self.n2 * self.dt * self.gamma_max, 0.0, self.S_max))
        return float(self.initial_tube_size)

    def qp_settings(self) -> dict:
        """Settings for :func:`solvers.get`."""
        return {
            "eps_abs": self.qp_eps_abs,
            "eps_rel": self.qp_eps_rel,
            "max_iter": self.qp_max_iter,
            "time_limit": self.qp_time_limit,
            "options": dict(self.qp_options),
        }

    def replace(self, **changes) -> TubeMPCConfig:
        """A copy with some fields changed (validated): :func:`dataclasses.replace`.

        Parameters
        ----------
        **changes
            Field values to change, by name.
        """
        return dataclasses.replace(self, **changes)
