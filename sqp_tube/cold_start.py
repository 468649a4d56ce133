"""The cold start of the tube MPC outside the loop and across a step budget (design §10.4).

The cold start is Problem 1 of the first instant from the local-law roll-out: a plan that
must reach the terminal set within N1 δ under the scaled thrust limits, which the optimum
does with bang-bang thrust. :class:`ColdStartSolver` solves it by SQP with the norms as
exact second-order cones, whatever the controller's own back-end and norm treatment: the
solution is the same KKT point (at a converged plan the cut of the linearised treatment is
the cone), and with exact cones the SQP needs no homotopy of the terminal radius. Its QPs
go to the compiled stage-structured interior point
(:class:`~sqp_tube.ocp.cone_ipm.ConeInteriorPoint`, 7–14 iterations a QP warm-started within
a solve at 13–25 µs each, 0.1–0.4 ms a QP), and to Clarabel (:data:`COLD_BACKEND`, a
dependency of the package: 10–15 iterations, 0.5–0.8 ms a QP) where that does not end at
the optimum. Measured (``docs/results/cold-start.md``): a usable plan of paper-w1 /
paper-w2's first instant after 5 / 13 line-searched SQP iterations on either, against 17
QPs and 7000 ADMM iterations (≈ 30 ms) / no convergence (a QP at ``max_iter``) for the
default schedule on OSQP, whose QPs there need 50–2700 ADMM iterations each.

A plan is *usable* (taken up) once the L1 violation of its rows is below :data:`VIOL_TOL`
and it lies inside its sets (:meth:`NominalProblem.set_excess` ≤ ``nominal_reiterate_tol``)
or its excess no longer moves (:data:`STALL_TOL`: under ω2 the terminal set cannot be
reached from the first state, and the plan keeps the slack a converged one keeps). From
there the real-time iterations finish the convergence.

Without a budget the first step runs it (``TubeMPCConfig.cold_start="converge"``, the
default), and :meth:`ColdStartSteps.initialize` runs it before the loop: Problem 1 to a
usable plan, then Problem 2, on the first step with exact cones as well
(:class:`AncillaryColdStart`, where the controller's own Problem 2 has the linearised
norms; ``initialize()`` falls back on it). With ``cold_start="schedule"``
the first step runs ``cold_start_iterations`` on the controller's own back-end instead.
Without ``initialize()``, a controller with a step budget runs it across the first steps as a real-time
iteration with as many SQP iterations per step as fit: each step poses Problem 1 at its
own measured error state (the nominal state starts afresh from the measurement at every
step of the cold start), warm-started by the last step's iterate shifted one stage. The
vehicle follows the current iterate meanwhile — Problem 2 around it if the time left
allows, else the local law around it, ``U = V̄_0 + K (X̃ − Z̄_0)`` — so that the problem
each step poses is the one the last iterate predicted, and the SQP converges in 2–5 steps
on the paper's scenarios. Once the plan is usable, Problem 1 takes it up: the tube MPC
starts from that instant, its nominal state evolving from there as the design's, and that
step looks ahead as the unbudgeted first step does, as far as its budget holds. What the
unbudgeted steps do beyond that — the re-iteration by this solver, the first Problem 2 with
exact cones — the budgeted ones do too wherever their measured time is left, so that a
budget that does not bind runs as no budget.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from sqp_tube import ancillary_start as _start
from sqp_tube.ancillary import AncillaryProblem
from sqp_tube.budget import SAFETY, TAIL_SHARE, RollingMax, time_left
from sqp_tube.kernels import model as _km
from sqp_tube.kernels import step as _kstep
from sqp_tube.model import error_state
from sqp_tube.nominal import NominalProblem
from sqp_tube.ocp.active_lq import ActiveSetLQ
from sqp_tube.ocp.norms import NormMode
from sqp_tube.records import StepRecord
from sqp_tube.steptime import HorizonReference

__all__ = ["COLD_BACKEND", "VIOL_TOL", "STALL_TOL", "AncillaryColdStart", "ColdStartSolver", "ColdStartSteps"]

#: The back-end of the cold start's own Problem 1 (with exact cones; its QPs go to the
#: compiled interior point first, :class:`~sqp_tube.ocp.cone_ipm.ConeInteriorPoint`) …
COLD_BACKEND = "clarabel"
#: … and its settings: the KKT solves refined to 1e-8 instead of 1e-13/1e-12 and no
#: equilibration (the problem is scaled already: slacks stored as κ s) take 10–13
#: interior-point iterations instead of 13–16 and about 0.55 against 0.9 ms per QP on the
#: paper's first problems, the solutions within 2e-7. (Without any refinement a QP takes
#: 0.47 ms, but paper-w1's second SQP QP then fails numerically.)
COLD_OPTIONS = {"iterative_refinement_reltol": 1e-8, "iterative_refinement_abstol": 1e-8, "equilibrate_enable": False}
#: A plan is usable once the L1 violation of its dynamics and thrust rows is below this …
VIOL_TOL = 1e-2
#: … and it is inside its sets, or its set excess moved less than this in one iteration.
STALL_TOL = 1e-3
#: Problem 2 runs in a cold step if this share of the budget (or its measured reserve, if
#: less) is left after the SQP; else the local law around the iterate applies.
COLD_P2_SHARE = 0.2
#: First guess (s) of a cold step's local law around the iterate and of its roll-out, replaced by
#: the first measurement (kept as a floor for a whole window, it made the SQP skip every second
#: or third cold step: take-up at steps 13–21 instead of 5–12 on paper-w2, OSQP 2 ms).
COLD_FEEDBACK_S = 150e-6
#: An SQP iteration starts inside a budget only if this multiple of the longest of the last
#: RECENT iterations fits …
ITERATION_MARGIN = 1.1
#: … or after this many steps without one (the estimate may be stale).
MAX_SKIPS = 2
RECENT = 3
#: A budgeted cold start whose SQP iterations were lost this many times in a row (each QP
#: it started ran out of the step's time: an interior-point QP cut short gives no iterate)
#: is starved: its plan is taken up unconverged, and Problem 1's real-time iterations on the
#: controller's own back-end go on from it. Without that, a cold start that never fits kept
#: the controller on its local law around the first iterate for good: measured with every
#: cold-start QP running out of time on a 2 ms budget (OSQP), paper-w2's vehicle diverged
#: (tracking after 2 s 6.8 against 0.18, all 200 steps fallbacks); on a slow machine the
#: same happened without faults in 2 of 5 runs.
STARVED_LOSSES = 3
#: A budgeted re-iteration by the cold start's solver (``nominal_reiterate_tol``) is expected
#: to take at least this many of its SQP iterations (its minimum per call,
#: :meth:`ColdStartSolver.advance`) until re-iterations are measured.
REITERATE_MIN_ITERATIONS = 2
#: A budgeted first Problem 2 with exact cones (:class:`AncillaryColdStart`) is expected to
#: take this many of its real-time iterations' time (``rti_s``) until one is measured: the
#: 4–7 SQP iterations measured on the paper's first instants, rounded up.
P2_COLD_ITERATIONS = 8
#: A budgeted first Problem 2 by the Riccati start (exact-cone controllers) cut short after
#: this many SQP iterations is taken up: its first thrust was then within 1.4e-5 / 9.6e-4
#: of the actuator range of the converged solve's (paper-w1 / paper-w2; after 3: 4.9e-3 /
#: 1.0e-2), where the solve converges in 8. It runs only where this many of its measured
#: iterations fit (:data:`~sqp_tube.budget.SAFETY` times).
P2_FIRST_MIN_ITERATIONS = 4
#: Under a step budget, Problem 1 of a controller with the linearised norms is handed over to
#: the cold start's problem (exact cones, interior point) after a plan taken up from it,
#: until this many of its real-time iterations in a row were usable (measured:
#: ``docs/results/cold-start.md``, "Hand-over"). Not after an own QP that ran out of time:
#: with faults that spend the whole time limit, the hand-overs then took Problem 2's time
#: and paper-w2's tracking did not recover after a 1 s burst (RMS 1.53 against 0.070).
HANDOVER_STEPS = 3
#: A hand-over runs only if twice its measured time is left before Problem 2's reserve: a
#: hand-over QP cut short, followed by a Problem 2 cut short, lets the vehicle leave its
#: tube, where OSQP's Problem 2 fails for many steps (measured: a 2 ms budget on paper-w1
#: with a margin of 1.1 did that in about 1 run in 30–90; see docs/results/cold-start.md).
HANDOVER_MARGIN = 2.0
#: Under a step budget, after a Problem 2 solve of the own back-end that failed with the
#: vehicle outside its tube, Problem 2 is a real-time iteration with exact cones until this
#: many in a row were usable (if its measured time is left; Problem 1 leaves it
#: :data:`ITERATION_MARGIN` times that): outside its tube OSQP's Problem 2 fails for ~130
#: steps (its slacks at 1e3–1e4 in the scaled variables; ``docs/results/cold-start.md``).
P2_HANDOVER_STEPS = 3
#: ... and only where its reserve is at most this share of the budget.
P2_HANDOVER_SHARE = 0.7
#: Where it is not, the tube carried to the next step is re-sized to contain the vehicle:
#: ``S = TUBE_RESIZE_MARGIN · d + max_k (μ_k − k δ γ̄)`` (at most ``S_max``), with ``d`` the
#: vehicle's distance from the nominal — the smallest tube from which the tightened tube
#: constraints can hold with the vehicle that far out (the ``initial_tube_size="auto"``
#: rule, shifted by ``d``). Outside its tube OSQP's Problem 2 does not converge (none in
#: 200 000 ADMM iterations on the QPs of such a step); in a tube that holds it, it does,
#: and its own tube dynamics shrink the tube again (docs/results/cold-start.md).
TUBE_RESIZE_MARGIN = 1.1


def _timed_rti(prob, w: np.ndarray) -> float:
    """One real-time iteration (linearisation + QP) of ``prob`` from ``w``, timed (s); its
    QP's time per interior-point iteration becomes ``prob``'s first estimate of a time
    limit's overshoot (for a budget)."""
    t = time.perf_counter_ns()
    info = prob.solve_from(w, None, iterations=1)
    prob._qp_overshoot_s = info.wall_time_s / max(info.iterations, 1)  # (one IPM iteration)
    return (time.perf_counter_ns() - t) * 1e-9


class Handover:
    """A problem's hand-over to the cold start's exact-cone problem under a step budget:
    the steps it has left, and how long one takes (the longest of the last :data:`RECENT`,
    at first ``solver.rti_s``, timed at construction).

    Parameters
    ----------
    solver : ColdStartSolver or AncillaryColdStart or None
        The solver whose problem takes over (None: the controller has none, and never
        hands over).
    """

    def __init__(self, solver) -> None:
        self.solver = solver
        self.left = 0
        self._recent = RollingMax(0.0, RECENT)

    def estimate(self) -> float:
        """The time (s) one hand-over is expected to take."""
        return max(self._recent.value(), self.solver.rti_s)

    def took(self, start_ns: int) -> None:
        """Record a hand-over that started at ``start_ns`` (``perf_counter_ns``)."""
        self._recent.add((time.perf_counter_ns() - start_ns) * 1e-9)


class ColdStartSolver:
    """Problem 1 of one instant solved by SQP with exact cones, at once or across steps.

    Parameters
    ----------
    p1 : NominalProblem
        The controller's Problem 1: the solver's own problem has its configuration, with
        ``norm_mode="soc"`` on :data:`COLD_BACKEND` with :data:`COLD_OPTIONS`.
    ref0 : HorizonReference
        A reference to set the solver's problem up with (construction only).
    """

    def __init__(self, p1: NominalProblem, ref0: HorizonReference) -> None:
        cfg = p1.cfg
        # its own problem even for a controller on Clarabel with cones: its own settings
        # (the controller's qp_options are for the controller's back-end)
        own_cfg = cfg.replace(norm_mode=NormMode.SOC.value, qp_options=dict(COLD_OPTIONS))
        self.prob = NominalProblem(p1.params, own_cfg, COLD_BACKEND)
        self.prob.setup(ref0)
        if cfg.step_budget is not None:  # per-solve limits on our clock from now on
            self.prob.ws.set_time_limit(self.prob._qp_limit)
        # its QPs by the compiled interior point, Clarabel where that does not end at the
        # optimum (ConeInteriorPoint): a QP 3-5 times faster, more of them in a budgeted step
        # — and the same numbers with or without a budget (a budget that does not bind runs
        # as no budget)
        self.prob.use_interior_point()
        self.set_tol = cfg.nominal_reiterate_tol if cfg.nominal_reiterate_tol is not None else 1e-3
        self.max_iterations = int(cfg.cold_start_converge_iterations)
        self._iter_s: list[float] = []
        #: At most this many SQP iterations per budgeted step (None: as many as fit). Tests
        #: and benchmarks set it to make a cold start that spans steps independent of the
        #: machine's speed.
        self.per_step: int | None = None
        #: SQP iterations in a row lost to a deadline (:attr:`starved`).
        self.losses = 0
        #: One real-time iteration (linearisation + QP) from the construction data, timed by
        #: :meth:`measure` (0 before): the first estimate of a budgeted hand-over.
        self.rti_s = 0.0
        self.t0: float | None = None
        self.w: np.ndarray | None = None

    # -- the run ---------------------------------------------------------------------
    def start(self, t0: float, ref: HorizonReference, z0: np.ndarray) -> None:
        """Begin the cold start of instant ``t0`` (reference ``ref``, nominal state ``z0``)
        from the local-law roll-out."""
        self.t0 = float(t0)
        self.ref = HorizonReference(t0, ref.table.copy())  # a reference window's buffers are reused
        self.z0 = np.array(z0, dtype=float)
        self.prob.set_instant(self.ref, self.z0)
        self.w = self.prob.cold_guess(self.z0)
        self.y: np.ndarray | None = None
        if self.prob.lq is not None:  # (nothing carried over from an earlier cold start)
            self.prob.lq.reset()
        self.iterations = 0
        self.usable = self.failed = False
        self._prev_excess: float | None = None
        self._skips = self._qp_failures = self.losses = 0

    def move_to(self, t: float, ref: HorizonReference, z0: np.ndarray, path) -> None:
        """Go on at the instant ``t`` (reference ``ref``, initial state ``z0``, e.g. the
        measured error state): the iterate re-timed to ``t`` (shifted, extended by the local
        law; :meth:`NominalProblem.retime`) with ``Z_0 = z0``, as a real-time iteration's
        warm start. The SQP iterations done so far count on."""
        m = int(round((t - self.t0) / self.prob.cfg.dt))
        w = self.prob.retime(self.w, m, self.t0, ref, path) if m > 0 else self.w.copy()
        self.t0 = float(t)
        self.ref = HorizonReference(t, ref.table.copy())
        self.z0 = np.array(z0, dtype=float)
        w[self.prob.Z[0]] = self.z0
        self.w, self.y = w, None
        self.prob.set_instant(self.ref, self.z0)
        self._prev_excess = None

    @property
    def done(self) -> bool:
        """The plan is usable (or the iterations are used up with a usable iterate)."""
        return self.usable

    @property
    def starved(self) -> bool:
        """The last :data:`STARVED_LOSSES` SQP iterations started were all lost to the
        deadline (:attr:`losses` counts them; a usable iteration resets it)."""
        return self.losses >= STARVED_LOSSES

    def iteration_s(self) -> float:
        """The longest of the last :data:`RECENT` SQP iterations' wall times (0 before the
        first): a machine that slows down is followed at once."""
        return max(self._iter_s[-RECENT:]) if self._iter_s else 0.0

    def advance(self, deadline_ns: int | None = None, reserve_s: float = 0.0) -> bool:
        """SQP iterations until the plan is usable, the iterations run out or (with a
        ``deadline_ns``) the next one would not fit before ``reserve_s`` ahead of it.
        Returns :attr:`done`; :attr:`failed` if a QP failed (the cold start must begin
        again); ``self.prob.timing`` sums this call's solves."""
        prob = self.prob
        prob.set_instant(self.ref, self.z0)
        timing = prob.timing
        self._budgeted = deadline_ns is not None
        if deadline_ns is not None:
            left = time_left(deadline_ns, reserve_s)
            if left < ITERATION_MARGIN * self.iteration_s() and self._skips < MAX_SKIPS:
                self._skips += 1  # an interior-point QP cut short is lost: wait for a step with time
                self.skip()
                return False
        self._skips = 0
        self._hit = False
        self._call_iterations = 0
        self._t_iter = time.perf_counter_ns()
        # (at least 2: one iteration alone would be a full step without the line search)
        n = max(2, self.max_iterations - self.iterations)
        ipm = prob.interior_point
        if ipm is not None:  # a cold start across steps: its first QP warm from the last step's
            ipm.carry_warm = deadline_ns is not None and self.iterations > 0
        try:
            info = prob.solve_from(
                self.w, self.y, iterations=n, deadline_ns=deadline_ns, reserve_s=reserve_s, until=self._until
            )
        finally:
            if ipm is not None:
                ipm.carry_warm = False
        if not info.usable:  # no iterate accepted in this call
            self.failed = not timing.cut_short
            if timing.cut_short:  # lost to the deadline (with no time for a QP at all, too)
                self.losses += 1
                if timing.iterations:  # a QP cut short: at least that long
                    self._iter_s.append((time.perf_counter_ns() - self._t_iter) * 1e-9)
            return False
        self.losses = 0
        self.w, self.y = prob.z, prob.y
        self.iterations += timing.sqp_iterations
        if info.error:  # a later QP failed (the iterate before it is kept): twice in a row, begin again
            self._qp_failures += 1
            self.failed = self._qp_failures >= 2
            return False
        self._qp_failures = 0
        converged = not self._hit and not timing.cut_short and self._call_iterations < timing.sqp_iterations
        if converged or self.iterations >= self.max_iterations:  # (or the iterations are used up)
            self.usable = True
        return self.usable

    def run(self, deadline_ns: int | None = None, reserve_s: float = 0.0) -> bool:
        """:meth:`advance` until the plan is usable, a QP failed or the iterations are used
        up; returns :attr:`done`. With a ``deadline_ns`` the same iterations run, each QP
        limited to the time left before ``reserve_s`` ahead of it (:meth:`advance`; no
        :attr:`per_step` cap): if the deadline cuts any of them short (or leaves no time
        for the next), the run stops and returns False — a plan found that way would not be
        the one the run without a deadline finds."""
        per_step, self.per_step = self.per_step, None
        try:
            while not self.done and not self.failed and self.iterations < self.max_iterations:
                self.advance(deadline_ns, reserve_s)
                if deadline_ns is not None and self.prob.timing.cut_short:
                    return False
        finally:
            self.per_step = per_step
        return self.done

    def skip(self) -> None:
        """No SQP iteration in this call (``self.prob.timing`` says so)."""
        self.prob.timing.skipped(self.w is not None)

    def _until(self, w: np.ndarray, k: int) -> bool:
        """After each SQP iteration: its time, and whether the plan ``w`` is usable."""
        now = time.perf_counter_ns()
        self._iter_s.append((now - self._t_iter) * 1e-9)
        self._t_iter = now
        prob = self.prob
        excess = prob.set_excess(w)
        stalled = self._prev_excess is not None and abs(excess - self._prev_excess) <= STALL_TOL
        self._prev_excess = excess
        inside = excess <= self.set_tol or stalled
        viol = prob.accepted_violation  # the line search's value at w (None if it did not finish)
        if inside and viol is None:
            viol = prob.constraint_violation(w)
        self._hit = self.usable = bool(inside and viol <= VIOL_TOL)
        self._call_iterations += 1
        per_step = self.per_step is not None and self._budgeted and self._call_iterations >= self.per_step
        return self._hit or per_step or self.iterations + self._call_iterations >= self.max_iterations

    def copy_timing(self, p1: NominalProblem, cut_short: bool = False) -> None:
        """The timing of the last :meth:`advance` as Problem 1's (for the step record);
        ``cut_short``: the step budget ended this step's share of the cold start (the
        record's reason is then ``budget``)."""
        p1.timing.copy_from(self.prob.timing)
        p1.timing.cut_short = p1.timing.cut_short or cut_short

    def measure(self) -> None:
        """Time one SQP iteration of the solver's problem from the construction data (the
        first estimate of :meth:`iteration_s` for a budget)."""
        prob = self.prob
        prob.warm_up(prob.cold_guess(np.zeros(6)))  # (its line search's kernels too)
        self.rti_s = _timed_rti(prob, prob.cold_guess(np.zeros(6)))
        self._iter_s.append(self.rti_s)
        prob.reset_warm_start()


class AncillaryColdStart(_start.OwnProblem2):
    """Problem 2 of the cold start's instant solved by SQP with exact cones on
    :data:`COLD_BACKEND`, for a controller whose own Problem 2 has the linearised norms.

    Its first QP is the tube around a bang-bang plan, with the measured state on it: ADMM
    needs 925 / 1 770 iterations there on paper-w1 / paper-w2 after a converged first plan,
    and more than 10 000 under the thrust hold on paper-w1 (the step fell back), where the
    interior-point QPs take 4–7 SQP iterations of 10–15 iterations each. The solution is
    taken up by the controller's Problem 2, whose real-time iterations go on from it.

    Parameters
    ----------
    p2 : AncillaryProblem
        The controller's Problem 2, set up (its configuration with ``norm_mode="soc"`` and
        :data:`COLD_OPTIONS`).
    ref0, z_bar, v_bar : HorizonReference, ndarray
        As for :class:`~sqp_tube.ancillary_start.OwnProblem2`; the problem is also solved
        once on them (twice, timed: :attr:`rti_s`), so that its QPs' code paths are loaded at
        construction.
    """

    def __init__(self, p2: AncillaryProblem, ref0: HorizonReference, z_bar: np.ndarray, v_bar: np.ndarray) -> None:
        cfg = p2.cfg.replace(norm_mode=NormMode.SOC.value, qp_options=dict(COLD_OPTIONS))
        super().__init__(p2, cfg, COLD_BACKEND, ref0, z_bar, v_bar)
        if cfg.step_budget is not None:  # per-solve limits on our clock from now on
            self.prob.ws.set_time_limit(self.prob._qp_limit)
        #: One real-time iteration from the construction data (s), the faster of two (the
        #: first call of a solver also loads its code paths): the first estimate of a
        #: budgeted hand-over of Problem 2.
        self.rti_s = min(_timed_rti(self.prob, self.prob.cold_guess(self.s0)) for _ in range(2))
        self.prob.reset_warm_start()
        self.max_iterations = int(cfg.cold_start_converge_iterations)

    def solve_into(
        self, p2: AncillaryProblem, iterations: int | None = None, deadline_ns: int | None = None,
        reserve_s: float = 0.0, guess: np.ndarray | None = None,
    ) -> bool:  # fmt: skip
        """Solve the instant ``p2`` was prepared for (its reference, nominal plan, tube size
        and measurement, :meth:`AncillaryProblem.insert_measurement`) from the cold guess;
        if usable, ``p2`` takes the solution up with this solve's timing. Returns whether it
        did (if not, ``p2`` is left as it was). ``iterations`` (default
        ``cold_start_converge_iterations``) SQP iterations; with a ``deadline_ns`` the solve
        ends ``reserve_s`` before it (:meth:`ShootingProblem.solve_from`); from ``guess``
        (e.g. ``p2``'s own prepared iterate) instead of the cold guess if given."""
        w, y = self._pose(p2, guess)
        n = self.max_iterations if iterations is None else int(iterations)
        info = self.prob.solve_from(w, y, linearized=True, iterations=n, deadline_ns=deadline_ns, reserve_s=reserve_s)
        usable = bool(info.usable)
        self._hand_over(p2, usable)
        return usable


class ColdStartSteps:
    """The cold-start methods of :class:`sqp_tube.TubeMPC` (a mixin: it uses the
    controller's problems, reference window, budget and work arrays)."""

    def _reset_cold(self) -> None:
        """Forget a cold start in progress (``reset()``)."""
        if self._cold_solver is not None:
            self._cold_solver.t0 = None
        self._cold_feedback = RollingMax(COLD_FEEDBACK_S, provisional=True)  # a cold step's local law, measured
        self._cold_after = RollingMax(COLD_FEEDBACK_S, provisional=True)  # what follows its SQP in Problem 1's phase
        self._p1_handover = Handover(self._cold_solver)  # (budgeted steps only)
        self._p2_handover = Handover(self._cold2_solver)
        self._p2_prep_s = RollingMax(0.0, RECENT)  # Problem 2's preparation under a budget, measured
        self._tube_resize: float | None = None  # the tube size to carry, once (_begin_p2_handover)
        self._reiterate_s = RollingMax(0.0, RECENT)  # budgeted re-iterations by the cold start's solver
        self._reiteration_skipped = False  # the last budgeted one did not run, or was cut short
        self._p1_own_s = RollingMax(0.0, RECENT)  # budgeted warm solves of Problem 1's own back-end
        self._p2_cold_s = RollingMax(0.0, RECENT)  # budgeted cold solves of Problem 2 with exact cones

    def _cold_solver_for(self, ref: HorizonReference, measure: bool = False) -> ColdStartSolver:
        """The cold start's solver, built on first use — at construction (``measure``: one
        SQP iteration timed, the first estimate for a budget, which also loads its kernels
        outside any step) under a budget or with ``cold_start="converge"``, else by
        ``initialize()`` or a rescue — and its back-end added to those whose data updates
        the steps record."""
        if self._cold_solver is None:
            solver = ColdStartSolver(self.p1, ref)
            if measure:
                solver.measure()
            self._cold_solver = solver
            self._backends += (solver.prob.ws.backend,)
        return self._cold_solver

    def _cold2_solver_for(self, ref: HorizonReference) -> AncillaryColdStart | None:
        """Problem 2's cold-start solver (:class:`AncillaryColdStart`), built on first use
        (at construction with ``cold_start="converge"`` or a budget, else by
        ``initialize()``); None for a controller whose Problem 2 has exact cones already."""
        if self._cold2_solver is None and self.p2.cfg.norm_mode != NormMode.SOC.value:
            z_bar, v_bar = self.p1.unpack(self.p1.cold_guess(np.zeros(6)))
            self._cold2_solver = AncillaryColdStart(self.p2, ref, z_bar, v_bar)
            self._backends += (self._cold2_solver.prob.ws.backend,)
        return self._cold2_solver

    def _p2_riccati_for(self, ref: HorizonReference) -> _start.AncillaryRiccatiStart | None:
        """The Riccati start of a controller whose Problem 2 has exact cones
        (:class:`~sqp_tube.ancillary_start.AncillaryRiccatiStart`), built on first use (as
        :meth:`_cold2_solver_for`); None for one with the linearised norms (its own Problem 2
        has the Riccati solve) or with ``p2_lq_solve=False`` (every Problem 2 QP the
        back-end's)."""
        cfg = self.p2.cfg
        if self._p2_riccati is None and cfg.norm_mode == NormMode.SOC.value and cfg.p2_lq_solve:
            z_bar, v_bar = self.p1.unpack(self.p1.cold_guess(np.zeros(6)))
            self._p2_riccati = _start.AncillaryRiccatiStart(self.p2, ref, z_bar, v_bar)
        return self._p2_riccati

    def _solve_p2_cold(self, w2: np.ndarray, y2: np.ndarray | None, iterations: int, first_step: bool) -> None:
        """Problem 2 of a cold start without a deadline: with ``first_step`` (its solution is
        the step's, and the next instant's QP is warm-started from it shifted) converged
        first (:meth:`_p2_first_converged`), else by ``iterations`` SQP iterations on the
        controller's back-end. Without it (``initialize()``: the first step then solves the
        same instant again on the controller's back-end, which goes faster from its own
        solution and multipliers than from one taken up without them: on paper-w1 under a 2
        ms budget OSQP ran out of time from the latter) the controller's back-end first,
        :class:`AncillaryColdStart` only if it finds no usable plan."""
        p2 = self.p2
        lq_s = 0.0
        if first_step:
            taken, lq_s = self._p2_first_converged(w2, y2)
            if taken:
                return
        p2.solve_from(w2, y2, linearized=True, iterations=iterations)
        p2.timing.lq_s += lq_s  # (the Riccati attempt's, declined)
        solver = self._cold2_solver_for(self._ref)
        if not p2.timing.usable and not first_step and solver is not None:
            solver.solve_into(p2)

    def _p2_first_converged(
        self, w2: np.ndarray, y2: np.ndarray | None, deadline_ns: int | None = None, reserve_s: float = 0.0
    ) -> tuple[bool, float]:
        """The first Problem 2 of a run (prepared, with its measurement: ``(w2, y2)``),
        converged by a Riccati solve alone (:meth:`_p2_cold_by_lq`), else with exact cones
        (:class:`AncillaryColdStart`, where the controller's Problem 2 has the linearised
        norms), under ``deadline_ns`` if given. Returns whether ``p2`` took a solution up
        (its timing then counts the declined Riccati attempt's time, ``lq_s``) and, if not,
        that attempt's time."""
        converged, lq_s = self._p2_cold_by_lq(w2, y2, deadline_ns, reserve_s)
        if converged:
            return True, 0.0
        solver = self._cold2_solver_for(self._ref)
        if solver is not None and solver.solve_into(self.p2, deadline_ns=deadline_ns, reserve_s=reserve_s):
            self.p2.timing.lq_s += lq_s
            return True, 0.0
        return False, lq_s

    def _p2_cold_by_lq(
        self, w2: np.ndarray, y2: np.ndarray | None, deadline_ns: int | None = None, reserve_s: float = 0.0
    ) -> tuple[bool, float]:
        """The first Problem 2 of a run (prepared, with its measurement: ``(w2, y2)``)
        converged by a Riccati solve alone (:mod:`sqp_tube.ancillary_start`): the
        controller's own where its Problem 2 has one, else that of
        :class:`~sqp_tube.ancillary_start.AncillaryRiccatiStart` (exact cones), under
        ``deadline_ns`` if given. Returns whether it converged (the solution then taken up)
        and the Riccati solves' time (s, ``lq_s``). If it did not, ``p2`` is left as it was —
        its iterate, its QP linearised at ``w2`` again, its Riccati solve without a last
        active set (the next preparation guesses the equality rows, as after the exact
        cones)."""
        p2 = self.p2
        if not isinstance(p2.lq, ActiveSetLQ):  # (no Riccati solve of its own: exact cones, or none)
            aux = self._p2_riccati_for(self._ref)
            return (False, 0.0) if aux is None else aux.solve_into(p2, deadline_ns, reserve_s)
        z, y = p2.z, p2.y
        if _start.converge_by_lq(p2, w2, y2, deadline_ns, reserve_s):
            return True, p2.timing.lq_s
        p2.z, p2.y = z, y
        p2.lq.reset()
        p2.linearize_at(w2, y2)  # (as its preparation posed it)
        return False, p2.timing.lq_s

    def _p2_cold_within(self, w2: np.ndarray, y2: np.ndarray | None, deadline_ns: int, reserve_s: float) -> bool:
        """The first Problem 2 of a budgeted run, prepared and with its measurement
        (``(w2, y2)``), before the own back-end's solve, if what it needs
        (:meth:`_p2_first_need`) is left before ``reserve_s``; taken up if usable. Returns
        whether it was (if not, the caller solves on the own back-end in the time left).

        * A controller with exact cones: the Riccati start
          (:class:`~sqp_tube.ancillary_start.AncillaryRiccatiStart`), converged or cut short
          by the deadline after :data:`P2_FIRST_MIN_ITERATIONS` SQP iterations (its last
          iterate, flagged ``cut_short``). The own back-end's SQP iteration with exact cones
          took 0.8–1.2 ms and left the first thrust 3–11 % of the range from the converged
          one's (a +6.87 % closed-loop cost on paper-w1 at 4 ms).
        * With the linearised norms: solved as the step without a budget solves it
          (:meth:`_p2_first_converged`), Problem 2's own measured time kept (so that the own
          back-end's solve still fits if it fails). That solve is the same Riccati solve,
          each QP it declines sent to the back-end."""
        need = self._p2_first_need()
        if need is None or time_left(deadline_ns, reserve_s) < need:
            return False
        riccati = self._p2_riccati_for(self._ref)
        if riccati is not None:
            usable, _ = riccati.solve_into(self.p2, deadline_ns, reserve_s, P2_FIRST_MIN_ITERATIONS)
            return usable
        t_start = time.perf_counter_ns()
        usable, _ = self._p2_first_converged(w2, y2, deadline_ns, reserve_s + self._budget.p2.value())
        self._p2_cold_s.add((time.perf_counter_ns() - t_start) * 1e-9)
        return usable

    def _p2_first_need(self) -> float | None:
        """The time (s) :meth:`_p2_cold_within` needs before its reserve, None if the
        controller has no such solve: :data:`~sqp_tube.budget.SAFETY` times
        :data:`P2_FIRST_MIN_ITERATIONS` of the Riccati start's SQP iterations as timed at
        construction (exact-cone controllers); else Problem 2's own measured time and SAFETY
        times the exact cones' expected time (:data:`P2_COLD_ITERATIONS` of their real-time
        iterations as timed at construction, or the longest budgeted solve since, if more)."""
        riccati = self._p2_riccati_for(self._ref)
        if riccati is not None:
            return SAFETY * P2_FIRST_MIN_ITERATIONS * riccati.rti_s
        solver = self._cold2_solver_for(self._ref)
        if solver is None:
            return None
        return self._budget.p2.value() + SAFETY * max(self._p2_cold_s.value(), P2_COLD_ITERATIONS * solver.rti_s)

    def _lookahead_reserve(self, reserve_s: float) -> float:
        """What the budgeted cold start's look-ahead keeps before the deadline (s): its
        caller's ``reserve_s`` — and, in the step whose first Problem 2 the Riccati start
        solves (exact-cone controllers, :meth:`_p2_cold_within`), the tail's reserve and
        :data:`~sqp_tube.budget.SAFETY` times Problem 2's preparation and
        :data:`P2_COLD_ITERATIONS` of the Riccati start's SQP iterations (as measured): the
        instants ahead run only in the time beyond the first Problem 2's converged solve.
        Without it the look-ahead took that time, and the first Problem 2 was one exact-cone
        SQP iteration of the own back-end (measured: Clarabel at 8 ms on paper-w1, +6.87 %
        closed-loop cost against the NLP's where 6 ms gave −0.02 %)."""
        riccati = self._p2_riccati_for(self._ref) if self._cold2 else None
        if riccati is None:
            return reserve_s
        prep = max(self._p2_prep_s.value(), self._p2_prep_first_s)
        need = self._budget.reserve_for_tail() + SAFETY * (prep + P2_COLD_ITERATIONS * riccati.rti_s)
        return max(reserve_s, need)

    def initialize(self, t0: float, x0) -> None:
        """Cold start before the loop, outside any budget, for a first step at ``t0`` from the
        measured state ``x0``: Problem 1 solved by the cold start's SQP with exact cones
        (:class:`ColdStartSolver`, up to ``cold_start_converge_iterations`` iterations)
        until its plan is usable, the plan taken up by the controller's Problem 1, then
        Problem 2 at ``x0`` (on the controller's back-end, or if that fails with exact cones,
        :class:`AncillaryColdStart`); the controller is left prepared for ``t0``. The first
        ``step(t0, x)`` then runs only Problem 2's warm feedback QP. Then Problem 1 of the
        next ``initialize_lookahead`` instants is solved too, as the steps would solve it
        without a budget (:mod:`sqp_tube.lookahead`): the steps at those instants take
        those plans up (``StepRecord.p1_ahead``) and solve only Problem 2.

        Parameters
        ----------
        t0 : float
            The first sampling instant (s).
        x0 : array_like, shape (6,)
            The measured vehicle state at ``t0``.

        Raises
        ------
        ValueError
            For a bad ``t0`` or ``x0``, or if the controller has already stepped.
        """
        if self._t_last is not None:
            raise ValueError("initialize() is for before the first step: call reset() first")
        t0, x0 = self._check_step(t0, x0)
        cfg, p1, p2 = self.config, self.p1, self.p2
        self._start_if_needed(t0, x0)
        self._ref = ref = self._horizon_reference(t0)
        if not self._adopt_converged(t0, ref):  # the first step cold-starts as without it
            p1.reset_warm_start()
            self._update_mark = self._update_wall()
            return
        self._cold1 = False
        z_bar, v_bar = p1.unpack(p1.z)
        w2, y2 = p2.prepare(ref, z_bar, v_bar, self.tube_size, True)
        p2.insert_measurement(w2, error_state(x0, ref.grid.at(0)))
        self._solve_p2_cold(w2, y2, cfg.cold_start_converge_iterations, first_step=False)
        rec = self._rec
        rec.set_solve(1, p1.timing)
        rec.p1_fallback = False
        if p2.timing.usable:
            self._cold2 = False
            self._p2_plan_left = p2.N
            self._w2, self._y2 = p2.prepare_again()
        else:
            p2.reset_warm_start()
            self._w2, self._y2 = p2.prepare(ref, z_bar, v_bar, self.tube_size, True)
        self._prepared_t = t0
        # Problem 1 of the next instants; without plans solved ahead, the first real-time QPs
        # after the take-up are the steps' (the look-ahead keeps the hand-over only then)
        self._begin_handover()
        self._run_ahead(t0, cfg.initialize_lookahead)
        self._update_mark = self._update_wall()  # (its updates are not the first step's)

    def _adopt_converged(
        self, t: float, ref: HorizonReference, inside_only: bool = False, deadline_ns: int | None = None,
        reserve_s: float = 0.0,
    ) -> bool:  # fmt: skip
        """Problem 1 of instant ``t`` solved by the cold start's solver from the local-law
        roll-out at the nominal state; its plan taken up by Problem 1 (with the solver's
        timing) if usable — with ``inside_only``, only if it is also inside its sets.
        Returns whether it was taken up. For :meth:`initialize`, the first step of
        ``cold_start="converge"``, the rescue of a failed Problem 1 and the re-iteration.

        With a ``deadline_ns`` (a budgeted re-iteration) it runs only if :data:`~sqp_tube.budget.SAFETY`
        times its measured time (:meth:`_reiteration_estimate`) is left before ``reserve_s``
        ahead of the deadline, and its plan is taken up only if no iteration was cut short:
        then it is the plan the step without a budget takes up. Otherwise Problem 1 is left
        as it was and the caller's own real-time iteration goes on in the time left."""
        p1 = self.p1
        solver = self._cold_solver_for(ref)
        if deadline_ns is not None:
            t_start = time.perf_counter_ns()
            if time_left(deadline_ns, reserve_s, t_start) < SAFETY * self._reiteration_estimate():
                self._reiteration_skipped = True
                return False
        solver.start(t, ref, self.nominal_state)
        usable = solver.run(deadline_ns, reserve_s)
        if deadline_ns is not None:
            self._reiterate_s.add((time.perf_counter_ns() - t_start) * 1e-9)  # (a run cut short: at least that)
            self._reiteration_skipped = solver.prob.timing.cut_short
        excess = solver.prob.set_excess(solver.w) if usable else 0.0
        usable = usable and not (inside_only and excess > solver.set_tol)
        if usable:
            p1.set_instant(ref, self.nominal_state)
            p1.adopt(solver.w.copy(), None)
            solver.copy_timing(p1)
            if not inside_only and excess > solver.set_tol:  # (the first plan of a run)
                self.health.first_plan_outside(t, excess, self.config.n1)
        solver.t0 = None  # (no cold start in progress across steps)
        return usable

    def _rescue_p2(self) -> bool:
        """Problem 2 of this instant after its own solve failed, without a budget
        (``TubeMPCConfig.p2_rescue``): solved with exact cones (:class:`AncillaryColdStart`)
        and taken up if usable. Returns whether it was; on success the timing keeps the
        failed solve's status and adds the rescue's QP times and iterations to it (nothing
        to do for a controller whose Problem 2 has exact cones already)."""
        p2 = self.p2
        solver = self._cold2_solver_for(self._ref)
        if solver is None:
            return False
        failed = dataclasses.replace(p2.timing)
        if not solver.solve_into(p2):  # (p2 left as it was: the step falls back)
            return False
        p2.timing.after_failed(failed)
        return True

    def _rescue_p1(self, t: float, ref: HorizonReference) -> bool:
        """Problem 1 of instant ``t`` after its own solve failed, without a budget
        (``TubeMPCConfig.p1_rescue``): solved by the cold start's solver from the local-law
        roll-out at the nominal state, and its plan taken up if usable. Returns whether it
        was; if not, Problem 1's timing is left the failed solve's (the step falls back).
        On success the timing keeps the failed solve's status and adds the rescue's QP
        times and iterations to it."""
        p1 = self.p1
        failed = dataclasses.replace(p1.timing)
        # a plan that still leaves its sets (the terminal set out of reach from this nominal
        # state: its slack active) is not taken up: the design's fallback applies
        if not self._adopt_converged(t, ref, inside_only=True):
            return False
        p1.cancel_cold()
        p1.timing.after_failed(failed)
        return True

    def _reiteration_estimate(self) -> float:
        """The time (s) a budgeted re-iteration by the cold start's solver is expected to
        take: the longest of the last :data:`RECENT` (including those cut short), and at
        least :data:`REITERATE_MIN_ITERATIONS` of its SQP iterations as measured
        (:meth:`ColdStartSolver.iteration_s`)."""
        return max(self._reiterate_s.value(), REITERATE_MIN_ITERATIONS * self._cold_solver.iteration_s())

    # -- state -------------------------------------------------------------------------

    def _cold_reanchors(self) -> bool:
        """During a budgeted cold start every step starts from its measured error state."""
        return self._cold1 and self._budget is not None

    def _prepare_cold(self, t, ref, deadline_ns: int, reserve_s: float) -> None:
        """Problem 1 of one step of the budgeted cold start (design §10.4): SQP iterations
        from this instant's nominal state — the measured error state, during the cold start
        (:meth:`_cold_reanchors`) — as many as fit before ``reserve_s`` (Problem 2 and the
        record) ahead of the deadline, warm-started by the last step's iterate re-timed: a
        real-time iteration with more SQP iterations per step. Problem 2 tracks the current
        iterate meanwhile (the step is flagged); once the plan is usable, Problem 1 takes it
        up and the nominal state evolves from here on as the design's (never reset again)."""
        p1, budget, solver = self.p1, self._budget, self._cold_solver
        z0 = self.nominal_state
        if solver.t0 is None or solver.failed:  # begin (again) at this instant
            solver.start(t, ref, z0)
        else:
            solver.move_to(t, ref, z0, self.path)
        # the cold start's progress first: its SQP leaves only what a step without Problem 2
        # needs after it (the local law around the iterate, the record); Problem 2 gets what
        # is left, if that is enough
        after = SAFETY * (self._cold_after.value() + self._cold_feedback.value())
        done = solver.advance(deadline_ns, budget.reserve_for_tail() + min(after, TAIL_SHARE * budget.budget))
        t_after = time.perf_counter_ns()
        solver.copy_timing(p1, cut_short=not done)
        p1.set_instant(ref, z0)
        # the plan Problem 2 tracks: the usable one, once done; before, the iterate's inputs
        # rolled out from z0 (an unconverged iterate breaks its dynamics, and a tube around
        # a trajectory that jumps is what ADMM cannot solve in a budget)
        p1.adopt(solver.w.copy() if done else p1.rollout(solver.w), None)
        if done:  # take the plan up at this instant
            self._cold1 = False
            self._took_up_now = True
            self._p2_plan_left = 0  # (Problem 2's plans so far tracked the iterates)
            self._p1_yields = 0  # (set by a cold step's Problem 2 cut short: not for the approach)
            solver.t0 = None
            self._begin_handover()
            excess = solver.prob.set_excess(solver.w)
            if excess > solver.set_tol:
                self.health.first_plan_outside(t, excess, self.config.n1)
        elif solver.starved:  # its QPs do not fit the budget: the roll-out is the plan from here
            self._cold1 = False  # (this step's Problem 1 is flagged a fallback: solver.starved)
            self.health.cold_start_starved(t, solver.losses, budget.budget)
            solver.t0 = None
        self._cold_after.add((time.perf_counter_ns() - t_after) * 1e-9)  # (the roll-out, mostly)
        # without the time for Problem 2 in this call, a local law around the plan applies
        self._cold_phase = reserve_s > 0.0 and budget.left(deadline_ns) < min(reserve_s, COLD_P2_SHARE * budget.budget)

    def _begin_handover(self) -> None:
        """After a plan taken up from the cold start's solver: hand Problem 1 over to the
        cold start's problem for the next budgeted steps (:data:`HANDOVER_STEPS`) — for a
        controller with a budget whose Problem 1 has the linearised norms (on exact cones
        it is that problem already). Without a budget the re-iteration and the rescue do
        the same without a limit.

        Why: the first real-time QPs after a plan taken up from the cold start (no
        multipliers for the own back-end, a bang-bang plan) are those ADMM needs hundreds
        of iterations for (332–420 on paper-w2 after ``initialize()``), while an
        interior-point QP takes 8–10 whatever the guess."""
        if self._budget is not None and self.p1.cfg.norm_mode != NormMode.SOC.value:
            self._p1_handover.left = HANDOVER_STEPS

    def _p1_handed_over(self, t, ref, w1: np.ndarray, deadline_ns: int, reserve_s: float) -> bool:
        """Problem 1 of a budgeted step on the cold start's problem (exact cones, interior
        point: 8–15 iterations per QP whatever the guess) for the steps left in its
        :class:`Handover`
        after a take-up from the cold start: one real-time iteration from Problem 1's
        shifted plan ``w1`` at the nominal state, its QP's time limit from the time left
        before ``reserve_s`` (Problem 2 keeps its share: a Problem 1 that fails keeps the
        shifted plan, a Problem 2 that fails lets the vehicle leave its tube); its solution
        taken up by Problem 1 with its timing. If it fails, Problem 1's timing says so and
        the step falls back. Once enough of them in a row were usable, Problem 1 goes back
        to its own back-end (:meth:`_begin_handover`).

        Returns False, doing nothing, if the time left before ``reserve_s`` is less than
        :data:`HANDOVER_MARGIN` times the longest of its recent iterations (at first the
        one timed at construction): an interior-point QP cut short is lost, and with it the
        time of the step's Problem 2; the own back-end's solve then goes on as without the
        hand-over."""
        p1, handover = self.p1, self._p1_handover
        t_start = time.perf_counter_ns()
        if time_left(deadline_ns, reserve_s, t_start) < HANDOVER_MARGIN * handover.estimate():
            return False
        prob = handover.solver.prob
        prob.set_instant(ref, self.nominal_state)
        prob.solve_from(w1, None, deadline_ns=deadline_ns, reserve_s=reserve_s)
        handover.took(t_start)
        p1.timing.copy_from(prob.timing)
        if prob.timing.usable:
            p1.adopt(prob.z.copy(), None)
            handover.left -= 1
        else:
            handover.left = HANDOVER_STEPS
        prob.reset_warm_start()
        return True

    def _begin_p2_handover(self, t: float, x_err: np.ndarray) -> None:
        """After a budgeted Problem 2 solve that failed at ``t`` with the vehicle (error state
        ``x_err``) outside its tube: the next steps' Problem 2 with exact cones
        (:data:`P2_HANDOVER_STEPS`), for a controller whose Problem 2 has the linearised
        norms — if the budget can hold it: its reserve at most :data:`P2_HANDOVER_SHARE` of
        the budget (on a 2 ms budget here it is not: 1.2–2.3 ms, and reserving it anyway left
        Problem 1 no time on every step). If it cannot, the tube carried to the next step
        is re-sized to hold the vehicle (:data:`TUBE_RESIZE_MARGIN`, pending in
        ``_tube_resize``; the step's record says so) and a :class:`NoTubeRecovery`
        warning says it once per run. Inside the tube the fallback recovers by itself,
        and a hand-over there made the tracking under 10 % faults 11 % worse than without
        faults (the own back-end's warm start lost at every hand-over)."""
        if self._p2_handover.solver is None:
            return
        dist = _kstep.tube_summary(x_err, self.nominal_state, self.nominal_state, self._L_qbar)[0]
        if dist <= self.tube_size:
            return
        reserve, limit = self._p2_handover_reserve(), P2_HANDOVER_SHARE * self._budget.budget
        if reserve <= limit:
            self._p2_handover.left = P2_HANDOVER_STEPS
        else:  # no room for the exact-cone recovery: a tube that contains the vehicle
            cfg = self.config
            self._tube_resize = min(cfg.S_max, TUBE_RESIZE_MARGIN * dist + cfg.tube_floor(self.p2.mu))
            self.health.no_tube_recovery(t, reserve, limit, self._budget.budget, self._tube_resize)

    def _p2_handover_reserve(self) -> float:
        """What Problem 1 must leave while Problem 2 is handed over (s): Problem 2's
        preparation, the hand-over's measured time with :data:`ITERATION_MARGIN`, and what
        follows it (all measured) — a Problem 1 cut
        short keeps its shifted plan, a Problem 2 that fails lets the vehicle leave its
        tube."""
        est = self._p2_handover.estimate()
        return ITERATION_MARGIN * est + self._p2_prep_s.value() + self._budget.reserve_for_tail()

    def _p2_handed_over(self, t: float, w2: np.ndarray, deadline_ns: int, reserve_s: float) -> bool:
        """Problem 2 of this budgeted step (prepared and with its measurement) as one
        real-time iteration with exact cones from Problem 2's own prepared iterate ``w2``,
        its QP limited to the time left before ``reserve_s``, taken up if usable
        (:meth:`AncillaryColdStart.solve_into`). Returns False, doing nothing, if its
        measured time is not left (Problem 1 left :data:`ITERATION_MARGIN` times that,
        :meth:`_p2_handover_reserve`; not Problem 1's :data:`HANDOVER_MARGIN`: after a
        failure, a hand-over cut short costs this step what the own back-end's solve would
        have, which failed the last time)."""
        handover = self._p2_handover
        t_start = time.perf_counter_ns()
        if time_left(deadline_ns, reserve_s, t_start) < handover.estimate():
            return False
        solver = handover.solver
        usable = solver.solve_into(self.p2, iterations=1, deadline_ns=deadline_ns, reserve_s=reserve_s, guess=w2)
        handover.took(t_start)
        if usable:
            handover.left -= 1
        else:  # (the step's record says what this solve did; again only if it still fits)
            self.p2.timing.copy_from(solver.prob.timing)
            handover.left = 0
            self._begin_p2_handover(t, self.p2.x0)
        return True

    def _feedback_cold(self, t, x_err, rec: StepRecord, t_start: int, t0: int, prepared_here: bool) -> np.ndarray:
        """A step of the budgeted cold start without the time for Problem 2 (flagged): the
        local law around the plan, ``U = V̄_0 + K (X̃ − Z̄_0)`` (saturated) — before it is
        usable, around the current iterate (the next step starts from its own measurement
        again); once taken up, the nominal state follows the plan from here."""
        cfg, p1 = self.config, self.p1
        _km.thrust_offset_row(self._x_err2d, 0, self._ref.table, 0, self._P, self._F0_2d, 0)
        z_nom = self.nominal_state
        K = cfg.local_gain
        if self._cold1:  # the local law around the cold start's iterate: its first input
            z_0, v_0 = p1.first_stage()  # (Z̄_0 = X̃ but in prepare(), where it is predicted)
            u0, v0 = v_0 + K @ (x_err - z_0), None
            reason = "budget: cold start in progress (local law around its iterate)"
        else:  # the plan is ready, Problem 2 not yet: U = V̄_0 + K (X̃ − Z̄_0)
            z_bar0, v0 = p1.first_stage()
            u0 = v0 + K @ (x_err - z_bar0)
            reason = "budget: plan ready, Problem 2 from the next step (local law around the plan)"
        saturated, _ = _kstep.saturated_thrust(
            self._F0_2d[0], self._mass, u0, self._tau_min, self._tau_max, self._tau_safe, self._tau, self._tau_sat
        )
        t2 = time.perf_counter_ns()
        self._cold_feedback.add((t2 - t0) * 1e-9)
        rec.saturated = bool(saturated)
        rec.t, rec.tau = t, self._tau_sat.copy()
        rec.fallback = rec.p2_fallback = True
        rec.fallback_reason = reason
        rec.bad_measurement = False
        rec.p2_status, rec.p2_iterations, rec.p2_sqp_iterations = "unsolved", 0, 0
        rec.p2_feedback_s = rec.feedback_s = (t2 - t0) * 1e-9
        rec.p2_qp_wall_s = rec.p2_qp_solver_s = 0.0
        rec.error_state, rec.nominal_state = x_err.copy(), z_nom.copy()
        rec.tube_size = rec.tube_size_next = self.tube_size
        rec.tube_distance, _, _ = _kstep.tube_summary(x_err, z_nom, z_nom, self._L_qbar)
        rec.tube_violation = rec.tube_distance - self.tube_size
        rec.cut_short = True
        if v0 is not None:  # the plan is taken up: the nominal follows it
            self._advance_nominal(v0[None])
        return self._finish_step(t, rec, t_start, t2, prepared_here)
