"""The improved tube-based NMPC (paper Algorithm 1) as an embedded-style controller.

:class:`TubeMPC` runs, at every sampling instant, Problem 1 (the nominal MPC,
:mod:`sqp_tube.nominal`) and Problem 2 (the ancillary tube MPC,
:mod:`sqp_tube.ancillary`), each as one real-time iteration of SQP, and returns
the thrust ``τ = F0(X̃_e, t0) + M U_0`` (eq. 10) to hold for one interval δ.

The real-time iteration is split in two phases (design §10):

* :meth:`TubeMPC.prepare` — before the measurement: all of Problem 1 (its
  initial state is the nominal state, which never sees a measurement) and the
  preparation of Problem 2 (shift, linearise, send the QP data);
* :meth:`TubeMPC.feedback` — measurement → thrust: the error state, one warm
  started QP of Problem 2, the thrust map and saturation.

:meth:`TubeMPC.step` does both. A failing QP never stops the controller: the
shifted previous plan is applied (re-saturated), the step is flagged and the
warm start is reset. The thrust that leaves the controller is always finite
and inside the actuator limits.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

import numpy as np

from sqp_tube.ancillary import AncillaryProblem
from sqp_tube.budget import NO_BUDGET, SAFETY, RollingMax, StepBudget, freeze_heap, time_left
from sqp_tube.cold_start import HANDOVER_MARGIN, ColdStartSteps
from sqp_tube.config import TubeMPCConfig
from sqp_tube.control_base import ControllerBase, PathError, check_sample_time
from sqp_tube.feasibility import (
    check_disturbance_margin,
    check_duration,
    check_feedforward,
    check_sampling_interval,
    check_time_limit,
)
from sqp_tube.kernels import model as _km
from sqp_tube.kernels import rk4 as _krk4
from sqp_tube.kernels import step as _kstep
from sqp_tube.kernels.tiny import TINY, flush_tiny
from sqp_tube.lookahead import NominalLookahead
from sqp_tube.nominal import NominalProblem
from sqp_tube.ocp.norms import NormMode, with_resolved_norm_mode
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.records import StepRecord
from sqp_tube.steptime import REFERENCE_CHUNK, HorizonReference, ReferenceWindow
from sqp_tube.tube import resolve_config

# check_sample_time: the shared step contract's, importable from here as before
__all__ = ["TubeMPC", "BackendSpec", "DEFAULT_BACKEND", "make_backends", "check_sample_time"]

BackendSpec = str | Callable[[], object] | Sequence[object]

#: The default QP back-end. Clarabel (interior point) solves every QP of the paper's
#: scenarios in 10–30 iterations. OSQP (ADMM) is available but, with the exact-penalty
#: slacks of design §9.4, needs thousands of iterations on the cold first step and
#: on some warm steps (see the README's back-end notes), so it is not the default.
DEFAULT_BACKEND = "clarabel"


#: The least a step spends after Problem 2's QP (the thrust, the record, the nominal
#: update: 30–60 µs measured): with Problem 2's QP, the floor below which a budget is refused.
TAIL_FLOOR_S = 30e-6
#: After a Problem 2 QP cut short by the step budget (a fallback), this many budgeted steps'
#: Problem 1 solves no QP (its shifted plan): Problem 2 has the budget to itself there. Not
#: after a cold step's or the cold start's take-up step's (the approach follows, where Problem
#: 1's optimum moves most: with those yields a 4 ms budget on Clarabel took paper-w1's
#: closed-loop cost to +45.8 % of the converged NLP's and its vehicle out of the tube at 4
#: steps, without them +6.6 % and none; ``docs/results/cold-start.md``).
P1_YIELD_STEPS = 3
#: Under a budget, the path's next chunk is evaluated ahead after a step's thrust only where
#: this share of the step's budget is left (and SAFETY times the longest prefetch measured) …
PREFETCH_SHARE = 0.5
#: … the first estimate of a prefetch being this multiple of one timed at construction
#: (measured: a refill of 1 000 instants inside a step 0.5–0.8 ms, against 0.24 ms alone).
PREFETCH_FIRST_FACTOR = 3.0


def make_backends(backend: BackendSpec, count: int) -> list:
    """Resolve ``backend`` into ``count`` independent back-end specs.

    A registry name (``"osqp"``, ``"clarabel"``, ``"qpsolvers:proxqp"``) is used for
    every problem; a callable is called once per problem (a factory, e.g. a
    fault-injecting wrapper); a sequence gives one back-end instance per problem.
    Anything else is a ``TypeError`` naming ``backend``.

    Parameters
    ----------
    backend : str, callable or sequence of back-ends
        A registry name, a factory, or one instance per problem.
    count : int
        Number of problems (back-ends) wanted.
    """
    if isinstance(backend, str):
        return [backend] * count
    if callable(backend):
        return [backend() for _ in range(count)]
    if not isinstance(backend, Sequence) or isinstance(backend, bytes):
        raise TypeError(
            "backend must be a back-end name (str, e.g. 'clarabel'), a factory (callable) or "
            f"{count} back-end instances, got {type(backend).__name__}"
        )
    items = list(backend)
    if len(items) != count:
        raise ValueError(
            f"backend: expected {count} back-end instances (one per problem), got {len(items)}"
        )
    return items


def _name_of(spec) -> str:
    return spec if isinstance(spec, str) else getattr(spec, "name", type(spec).__name__)


class TubeMPC(ColdStartSteps, ControllerBase):
    """Improved tube-based nonlinear MPC for AUV trajectory tracking.

    Parameters
    ----------
    path : sqp_tube.paths.Path
        The path to track (``p_m(t)``, three times differentiable).
    params : AUVParams, optional
        Vehicle model (Falcon defaults).
    config : TubeMPCConfig, optional
        Horizons, weights, tube parameters, QP settings (design §8–9 defaults).
    backend : str, callable or pair of back-ends
        QP back-end: a :func:`solvers.get` name (default :data:`DEFAULT_BACKEND`,
        ``"clarabel"``), a factory called once per problem, or two instances
        (Problem 1, Problem 2).
    duration : float, optional
        Time span of the run (s; default :data:`DEFAULT_DURATION`, 60 s): the path's
        feed-forward thrust, the sampling interval and the disturbance bound are checked
        over ``[0, duration]`` at construction (:mod:`sqp_tube.feasibility`).
    initial_error : array_like, shape (6,), optional
        The error state ``X̃_e(0)`` the run starts from, if known at construction (the
        nominal state starts there): Problem 1 must then reach its terminal set from it
        within ``n1`` steps, else a ``ValueError`` names the shortest ``n1`` that does
        (:func:`sqp_tube.tube.check_reach`; about 0.1 s). Without it that is not checked.

    Raises
    ------
    ValueError
        For a ``config.step_budget`` that cannot be kept: shorter than the CPU time of
        Problem 2's QP alone on its construction data (the less of two solves), or on a
        back-end that cannot stop a solve at a time limit.

    Attributes
    ----------
    config : TubeMPCConfig
        The configuration in use; ``norm_mode="auto"`` is replaced by the choice made
        (``"soc"`` if both back-ends take second-order cones, else ``"linearized"``).
    last : StepRecord
        Record of the latest step (timings, QP statuses, tube size, plans, fallback).
    history : History
        The last ``config.history_size`` records (scalars, vectors, plans); ``to_pandas()``.

    Examples
    --------
    >>> from sqp_tube import TubeMPC, paths
    >>> from sqp_tube.scenarios import paper_w1
    >>> ctrl = TubeMPC(paths.Sinusoid())
    >>> tau = ctrl.step(0.0, paper_w1().initial_state())
    >>> tau.shape
    (3,)
    """

    name = "tube"
    config_type = TubeMPCConfig

    def __init__(
        self,
        path: Path,
        params: AUVParams | None = None,
        config: TubeMPCConfig | None = None,
        backend: BackendSpec = DEFAULT_BACKEND,
        duration: float | None = None,
        initial_error=None,
    ) -> None:
        super().__init__(path, params, config)  # argument checks, history
        params, config = self.params, self.config
        span = check_duration(duration)
        check_feedforward(path, params, config.alpha, span)
        check_sampling_interval(path, params, config.dt, span, "TubeMPCConfig")
        check_disturbance_margin(path, params, config.omega_bar, span, "TubeMPCConfig")
        # "auto" constants; the tightened tube must fit (and Problem 1 reach its terminal set)
        config = resolve_config(config, params, path, initial_error)
        b1, b2 = make_backends(backend, 2)
        # "auto": the choice made is what the config shows
        self.config = config = with_resolved_norm_mode(config, (b1, b2))
        self.backend_name = _name_of(b1)
        if config.norm_mode == NormMode.SOC.value:
            self.backend_name += "+soc"
        self.p1 = NominalProblem(params, config, b1)
        if config.norm_mode == NormMode.SOC.value and config.p1_lq_solve:
            self.p1.use_interior_point()  # (its QPs with an active cone before the back-end)
        self.p2 = AncillaryProblem(params, config, b2, path=path)
        self._mass = params.mass_matrix_diag
        self._chol_qbar = np.linalg.cholesky(config.Qbar).T
        ref0 = HorizonReference.evaluate(path, 0.0, config.dt, config.n1)
        self.p1.setup(ref0)
        if config.qp_time_limit is not None and isinstance(b1, str):  # one solve of the first QP must fit
            probe = NominalProblem(params, config.replace(qp_time_limit=None), b1)
            probe.setup(ref0)
            start = probe.cold_guess(np.zeros(6))
            check_time_limit(probe, start, config.qp_time_limit, b1, "TubeMPCConfig")
        z_bar, v_bar = self.p1.unpack(self.p1.cold_guess(np.zeros(6)))
        self.p2.setup(ref0, z_bar, v_bar, config.initial_tube())
        # a path that is a fixed function of time is evaluated REFERENCE_CHUNK instants ahead at once
        self._refs = ReferenceWindow(path, config.dt, config.n1, chunk=REFERENCE_CHUNK if path.precomputable else 1)
        fill_s = 0.0
        if path.precomputable:  # (the first chunk's evaluation is not the first step's, nor the
            self._refs.prefill(0.0)  # second's; the path's own one-off work is in the first)
            self._refs.prefetch()
            fill_s = self._refs.last_fill_cpu_s  # (the second: a refill's CPU time)
        # a prefetch's time, until prefetches in the steps are measured (inside a step the
        # caches are colder: PREFETCH_FIRST_FACTOR)
        self._prefetch_s = RollingMax(PREFETCH_FIRST_FACTOR * fill_s, provisional=True)
        self._L_qbar = np.ascontiguousarray(self._chol_qbar)
        self._P = params.kernel_vector
        # work arrays of the feedback phase and the step record
        self._x2d = np.empty((1, 6))
        self._x_err2d = np.empty((1, 6))
        self._tau = np.empty(3)
        self._tau_sat = np.empty(3)
        self._z_next = np.empty((1, 6))
        self._no_sens6, self._no_sens3 = np.empty((0, 6, 6)), np.empty((0, 6, 3))
        self._F0_2d = np.empty((1, 3))
        self._warm_up_kernels(ref0)
        n1, n2 = config.n1, config.n2  # the record's rows, allocated now rather than in the first step
        self.history.reserve({
            "tau": (3,), "error_state": (6,), "nominal_state": (6,), "nominal_plan": (n1 + 1, 6),
            "nominal_inputs": (n1, 3), "ancillary_plan": (n2 + 1, 6), "ancillary_inputs": (n2, 3),
            "tube_plan": (n2 + 1,),
        })  # fmt: skip
        # the cold start's own solver (exact cones): built here for a budget or cold_start="converge",
        # else on first use (initialize() or a rescue)
        self._backends = (self.p1.ws.backend, self.p2.ws.backend)  # (+ the cold start's solvers', once built)
        self._cold_solver = self._cold2_solver = self._p2_riccati = None
        if config.step_budget is not None or config.cold_start == "converge":
            self._cold_solver_for(ref0, measure=True)  # (its setup is not the first step's)
            self._cold2_solver_for(ref0)  # (Problem 2 with exact cones: the rescue, the hand-over)
            self._p2_riccati_for(ref0)  # (an exact-cone Problem 2's first instant)
        self._p2_prep_first_s = 0.0  # (timed by _make_budget under a budget)
        self._use_budget(None if config.step_budget is None else self._make_budget(config.step_budget))
        self.reset()

    def _run_ahead(self, t0: float, steps: int, deadline_ns: int | None = None, reserve_s: float = 0.0) -> None:
        """Problem 1 of the instants ``t0 + kδ``, ``k = 1 … steps``, solved now as the steps
        would without a budget, each from the nominal state its predecessor's plan leads to
        (:mod:`sqp_tube.lookahead`); for :meth:`initialize` and the cold start's step, once
        the instant ``t0`` is prepared. It stops early at an instant whose reference cannot
        be evaluated (a path that ends) or whose plan falls back. The controller is left as
        it was, prepared for ``t0``, with Problem 1's state of the last instant solved kept
        for the step that takes that plan up.

        With a ``deadline_ns`` (the budgeted cold start's step that takes its plan up) each
        instant is solved under it, ``reserve_s`` kept: an instant starts only if
        :data:`~sqp_tube.budget.SAFETY` times the longest instant so far is left (at first
        the cold start's measured SQP iteration), and the look-ahead ends, without that
        instant, where the deadline cut a solve short or left a re-iteration to the own
        back-end (:meth:`_adopt_converged`). The instants kept are solved as
        without a budget, so the steps that take them up run as the unbudgeted ones; no
        hand-over to exact cones follows them (their own back-end's QPs are warm)."""
        p1, dt = self.p1, self.config.dt
        ref0, z_nom0 = self._ref, self.nominal_state
        z0, y0, timing0, instant0 = p1.z, p1.y, dataclasses.replace(p1.timing), (p1.ref, p1.z_nom0)
        handover = self._p1_handover.left
        self._p1_handover.left = 0  # (the instants ahead are solved as without a budget)
        longest: float | None = None  # (the longest instant ahead so far, under a deadline)
        try:
            for k in range(1, steps + 1):
                t_k = time.perf_counter_ns()
                if deadline_ns is not None:
                    expected = self._cold_solver.iteration_s() if longest is None else longest
                    if time_left(deadline_ns, reserve_s, t_k) < SAFETY * expected:
                        break
                self._advance_nominal(p1.z[p1.V][:1])  # (with the previous instant's reference)
                t = t0 + k * dt
                try:
                    # (an array of its own: the window's buffers hold the prepared instant's)
                    self._ref = ref = self._horizon_reference(t, own=True)
                except ValueError:
                    break
                rec = StepRecord()
                self._reiteration_skipped = False
                self._solve_problem1(t, ref, rec, deadline_ns, reserve_s)
                if deadline_ns is not None:
                    # (not the unbudgeted plan — a solve cut short, or a re-iteration the budget
                    # left to the own back-end: the step at that instant solves it itself)
                    if p1.timing.cut_short or self._reiteration_skipped:
                        break
                    longest = max(longest or 0.0, (time.perf_counter_ns() - t_k) * 1e-9)
                self._ahead.add(ref, self.nominal_state, p1, rec)
                if rec.p1_fallback:  # (a step solves from there again, with its own data)
                    break
        finally:
            self._ref, self.nominal_state, self._cold_phase = ref0, z_nom0, False
            self._p1_handover.left = 0 if self._ahead else handover
            p1.z, p1.y = z0, y0
            p1.set_instant(*instant0)
            p1.timing.copy_from(timing0)

    def _warm_up_kernels(self, ref: HorizonReference) -> None:
        """Compile (or load from the on-disk cache) every kernel of the step with the argument
        types of the hot path, at construction, so that no step pays for it. No back-end is
        touched: what this writes into the QP arrays the first preparation rewrites."""
        p1, p2, x0 = self.p1, self.p2, np.zeros(6)
        p1.warm_up(p1.cold_guess(x0))
        p2.warm_up(p2.cold_guess(self.config.initial_tube()))
        w1 = p1.cold_guess(x0)
        p1.extend_last_stage(w1, w1.copy())  # (the shift's last stage: p1.ref is the reference set up)
        p2.lin.insert_measurement(x0, 0.0, ref.table, p2.cold_guess(0.0))
        self._x2d[0] = 0.0
        _km.error_state_row(self._x2d, 0, ref.table, 0, self._x_err2d, 0)
        _km.thrust_offset_row(self._x_err2d, 0, ref.table, 0, self._P, self._F0_2d, 0)
        _kstep.saturated_thrust(
            self._F0_2d[0], self._mass, x0[:3], self._tau_min, self._tau_max, x0[:3], self._tau, self._tau_sat
        )
        _kstep.tube_summary(x0, x0, x0, self._L_qbar)
        self._ref, self.nominal_state = ref, x0
        self._advance_nominal(np.zeros((1, 3)))

    def _make_budget(self, seconds: float) -> StepBudget:
        """The step budget, refused for back-ends that cannot stop a solve at a time limit;
        its first reserves are measured on one solve of each problem (from the
        construction's data: the warm start is reset before the first step)."""
        for label, prob in (("Problem 1", self.p1), ("Problem 2", self.p2)):
            backend = prob.ws.backend
            if not backend.supports_time_limit:
                raise ValueError(
                    f"TubeMPCConfig.step_budget={seconds}: the back-end of {label}, {backend.name!r}, cannot "
                    "stop a solve at a time limit; a budget needs 'osqp' or 'clarabel'"
                )
        # per-solve limits from now on (a back-end may rebuild once, here); solves without a
        # deadline (initialize()) keep the configured qp_time_limit
        for prob in (self.p1, self.p2):
            prob.ws.set_time_limit(prob._qp_limit)
        # Problem 2's QP cut short by the budget: its last iterate, if close to the solution
        self.p2.ws.cut_short_tol = self.config.cut_short_tol
        z2 = self.p2.cold_guess(self.tube_size if hasattr(self, "tube_size") else self.config.initial_tube())
        start = time.perf_counter_ns()
        self.p2._linearize(z2)
        self.p2._push()
        # Problem 2's preparation as timed here: the first estimate of the budgeted cold
        # start's look-ahead (:meth:`_lookahead_reserve`)
        self._p2_prep_first_s = (time.perf_counter_ns() - start) * 1e-9
        self.p2.ws.warm_start(z2, None)
        cpu = time.thread_time_ns()
        info = self.p2.ws.solve()
        qp_cpu = [(time.thread_time_ns() - cpu) * 1e-9] if info.usable else []
        p2_s = (time.perf_counter_ns() - start) * 1e-9
        # a solver stops at a limit after the iteration in progress: the first budgeted QP
        # already plans for one (measured here, then over the solves; design of solve_from)
        self.p2._qp_overshoot_s = info.wall_time_s / max(info.iterations, 1)
        # the floor: the CPU time of the same QP, the less of two
        self._refuse_short_budget(
            seconds, self.p2.ws, lambda: self.p2.ws.warm_start(z2, None), TAIL_FLOOR_S, "Problem 2's QP",
            "Problem 1 and the step record", "with 'sqp-tube bench latency --backend ...'", timed=tuple(qp_cpu),
            solves=1,
        )  # fmt: skip
        freeze_heap()
        return StepBudget(seconds, p2_initial=p2_s)

    def reset(self) -> None:
        """Forget the run: nominal state, tube size, warm starts, history and the QP solvers'
        state carried over from the run (OSQP's adapted ρ): the next run repeats a freshly
        built controller's (to rounding: 1e-10 N on paper-w1 with OSQP, exactly on Clarabel)."""
        super().reset()

    def _reset_state(self) -> None:
        if self.path.precomputable and not self._refs.covers(0.0):  # (a run from t = 0 again)
            self._refs.prefill(0.0)
        self.nominal_state: np.ndarray | None = None
        self.tube_size = self.config.initial_tube()
        self._cold1 = self._cold2 = True
        # the steps Problem 2's last plan can still give a fallback its thrust (shifted): none
        # before its first usable solve (nor after a budgeted cold start's take-up: its plans
        # tracked the cold start's iterates), N after each
        self._p2_plan_left = 0
        self._p1_yields = 0  # budgeted steps left whose Problem 1 leaves the budget to Problem 2
        self._took_up_now = False  # this step took the budgeted cold start's plan up
        self._cold_phase = False  # a budgeted cold start still running across steps
        self._unrecorded = False  # the last step's record is to be completed (_complete_record)
        self._reset_cold()
        self._deadline_ns: int | None = None
        self._ahead = NominalLookahead()  # Problem 1's plans solved by initialize()
        self.p1.reset_warm_start()
        self.p2.reset_warm_start()

    def _horizon_reference(self, t: float, own: bool = False) -> HorizonReference:
        """The reference over the horizon from ``t``, checked finite (a bad path must not
        reach the QP data); ``own``: in an array of its own (:meth:`ReferenceWindow.at`)."""
        try:
            return self._refs.at(t, own)
        except ValueError as exc:
            cfg = self.config
            raise PathError(f"path reference on [{t}, {t + cfg.n1 * cfg.dt}] s: {exc}") from exc

    # -- phases ------------------------------------------------------------------------
    def prepare(self, t: float | None = None) -> None:
        """Preparation phase for the sampling instant ``t`` (default: last t + δ).

        Solves Problem 1 and prepares Problem 2. Before the first measurement
        there is no nominal state yet; the first :meth:`feedback` then prepares
        itself. With ``on_bad_measurement="hold"`` a bad ``t`` or path does not raise
        here: :meth:`feedback` then holds the thrust and flags the step.

        Parameters
        ----------
        t : float, optional
            The sampling instant being prepared (s); default the last one plus δ.
        """
        self._prepared_t = None
        budget = self._budget
        start = time.perf_counter_ns()
        # this call's own budget; Problem 2's preparation follows Problem 1
        with budget or NO_BUDGET:
            self._complete_pending()  # (the last step's record: its time is that record's)
            try:
                t = self.expected_time if t is None else self._check_time(t)
                if t is None or self.nominal_state is None:
                    return
                deadline = None if budget is None else budget.deadline(start)
                reserve = 0.0 if budget is None else budget.reserve_for_tail()
                self._prepare(t, self._rec, deadline, reserve)
                self._rec.prepare_call_s = (time.perf_counter_ns() - start) * 1e-9
            except ValueError:
                if not self._holds_bad_steps():
                    raise

    def _prepare(self, t: float, rec: StepRecord, deadline_ns: int | None = None, reserve_s: float = 0.0) -> None:
        t_start = time.perf_counter_ns()
        self._took_up_now = False
        if deadline_ns is not None and self._p2_handover.left > 0:  # Problem 2's recovery first
            reserve_s = max(reserve_s, self._p2_handover_reserve())
        self._ref = ref = self._horizon_reference(t)
        p1 = self.p1
        # this step's Problem 1: solved ahead by initialize(), left out for Problem 2's sake
        # (P1_YIELD_STEPS; a step solved ahead counts as one), or solved now
        yields = deadline_ns is not None and self._p1_yields > 0 and not self._cold1
        ahead = self._ahead.take(t, self.nominal_state, p1, rec)
        if ahead:
            self._cold_phase = False
        elif yields:
            self._yield_problem1(ref, rec)
        else:
            cold_ahead = self._cold1 and self.config.cold_start == "converge"
            self._solve_problem1(t, ref, rec, deadline_ns, reserve_s)
            if (
                cold_ahead and not (self._cold1 or rec.p1_fallback or self._cold_phase)
                and self.config.initialize_lookahead > 0
            ):  # fmt: skip
                # the cold start looks ahead as initialize() does: the re-iterations of the
                # approach are this step's, not the next ones' (under a budget, those that fit)
                t_ahead = time.perf_counter_ns()
                keep = reserve_s if deadline_ns is None else self._lookahead_reserve(reserve_s)
                self._run_ahead(t, self.config.initialize_lookahead, deadline_ns, keep)  # (the first P2 first)
                rec.p1_feedback_s += (time.perf_counter_ns() - t_ahead) * 1e-9
        if ahead or yields:
            self._p1_yields = max(self._p1_yields - 1, 0)
        t3 = time.perf_counter_ns()
        # Problem 2: preparation (none while the cold start runs: there is no plan to track)
        if not self._cold_phase:
            z_bar, v_bar = p1.unpack(p1.z)
            self._w2, self._y2 = self.p2.prepare(ref, z_bar, v_bar, self.tube_size, self._cold2)
        t4 = time.perf_counter_ns()
        rec.p2_preparation_s = (t4 - t3) * 1e-9
        if deadline_ns is not None:  # (for a hand-over's reserve)
            self._p2_prep_s.add(rec.p2_preparation_s)
        rec.preparation_s = (t4 - t_start) * 1e-9
        self._prepared_t = t

    def _solve_problem1(
        self, t: float, ref: HorizonReference, rec: StepRecord, deadline_ns: int | None, reserve_s: float
    ) -> None:
        """Problem 1 of instant ``t``: its preparation and solve (warm, cold, the budgeted cold
        start's, a hand-over's or a rescue's), the fallback if it fails, the record's fields."""
        # Problem 1: preparation ...
        t1 = time.perf_counter_ns()
        cold1 = self._cold1
        p1 = self.p1
        budgeted_cold = cold1 and deadline_ns is not None
        handed_over = False
        if not budgeted_cold:  # (the budgeted cold start solves a problem of its own)
            w1, y1 = p1.prepare(ref, self.nominal_state, cold1)
        t2 = time.perf_counter_ns()
        # ... and feedback (its initial state is the nominal state: known already)
        self._cold_phase = False
        if budgeted_cold:  # the cold start, spread over the steps' budgets
            self._prepare_cold(t, ref, deadline_ns, reserve_s)
        elif cold1:  # converged by the cold start's own solver, or the schedule on ours
            if not (self.config.cold_start == "converge" and self._adopt_converged(t, ref)):
                p1.solve_cold(w1, y1, self._iterations(True))
        else:
            handed_over = self._solve_problem1_warm(t, ref, w1, y1, deadline_ns, reserve_s)
        if deadline_ns is None and not p1.timing.usable and self.config.p1_rescue:
            rec.p1_rescued = self._rescue_p1(t, ref)  # (the cold start's own solver; no budget)
        rec.p1_handed_over = bool(handed_over)
        self.health.record_rescue(t, rec.p1_rescued, p1.timing.status, p1.timing.qp_wall_s)
        timing1 = p1.timing
        if self._cold_phase or budgeted_cold:  # Problem 1 is the cold start's (its iterate, or a
            # local law without the time for Problem 2; or a starved cold start's roll-out, taken up)
            rec.p1_fallback = self._cold1 or self._cold_solver.starved
        elif timing1.usable:
            self._cold1 = False
            rec.p1_fallback = False
        else:  # keep the shifted plan, reset the warm start (zero duals: OSQP keeps its own
            # on y=None); go warm: a cold retry needs cold_start_iterations clean solves in a row
            p1.reject(w1, y1, own_qp=not handed_over)
            self._cold1 = False
            p1.cancel_cold()
            rec.p1_fallback = True
        t3 = time.perf_counter_ns()
        rec.p1_preparation_s = (t2 - t1) * 1e-9
        rec.p1_feedback_s = (t3 - t2) * 1e-9
        rec.set_solve(1, timing1)

    def _solve_problem1_warm(
        self, t: float, ref: HorizonReference, w1: np.ndarray, y1: np.ndarray | None, deadline_ns: int | None,
        reserve_s: float,
    ) -> bool:  # fmt: skip
        """Problem 1 of a warm step from its prepared ``(w1, y1)``, as the step without a
        budget solves it wherever the budget leaves the time: a re-iteration
        (``nominal_reiterate_tol``) converged by the cold start's solver, else the own
        back-end's real-time iteration. Under a budget the re-iteration runs only where its
        measured time and the own solve's after it are left; after a take-up from the cold
        start (its :class:`~sqp_tube.cold_start.Handover` pending) the own back-end's solve
        goes first only where the hand-over's :data:`~sqp_tube.cold_start.HANDOVER_MARGIN`
        times its measured time is left after it, and the hand-over follows a solve that was
        not usable (or runs alone). Returns whether Problem 1 was handed over."""
        p1, handover = self.p1, self._p1_handover
        reiterate = p1.reiterates()
        budgeted = deadline_ns is not None
        pending = budgeted and handover.left > 0  # (a take-up's hand-over; its time is kept for it)
        keep = reserve_s + (HANDOVER_MARGIN * handover.estimate() if pending else 0.0)
        own_s = SAFETY * self._p1_own_s.value() if budgeted and (reiterate or pending) else 0.0
        if reiterate and self.config.cold_start == "converge" and self._adopt_converged(
            t, ref, True, deadline_ns, keep + own_s
        ):
            handover.left = 0
            return False
        if not budgeted:
            p1.solve_warm(w1, y1, reiterate=reiterate)
            return False
        own_first = not pending or time_left(deadline_ns, keep) >= own_s
        if own_first:
            self._solve_own_problem1(w1, y1, deadline_ns, keep, reiterate)
            if not pending or p1.timing.usable:
                handover.left = 0
                return False
        if self._p1_handed_over(t, ref, w1, deadline_ns, reserve_s):
            return True
        if not own_first:  # (no time for the hand-over: the own back-end in what is left)
            self._solve_own_problem1(w1, y1, deadline_ns, reserve_s, reiterate)
        return False

    def _solve_own_problem1(
        self, w1: np.ndarray, y1: np.ndarray | None, deadline_ns: int, reserve_s: float, reiterate: bool
    ) -> None:
        """Problem 1's own back-end from ``(w1, y1)`` under the deadline, its time measured."""
        t_own = time.perf_counter_ns()
        self.p1.solve_warm(w1, y1, deadline_ns, reserve_s, reiterate=reiterate)
        self._p1_own_s.add((time.perf_counter_ns() - t_own) * 1e-9)

    def _yield_problem1(self, ref: HorizonReference, rec: StepRecord) -> None:
        """Problem 1 of a budgeted step that leaves the budget to Problem 2 (after a Problem 2
        cut short by the budget: :data:`P1_YIELD_STEPS`): no QP, its plan shifted one stage
        (the last stage extended by the local law, the first state the nominal state) with
        its shifted multipliers; flagged ``p1_yielded`` (the step ``cut_short``), not a
        fallback: no solve failed, and Problem 2 tracks that plan."""
        t1 = time.perf_counter_ns()
        p1 = self.p1
        p1.set_instant(ref, self.nominal_state)
        w1, y1 = p1.shifted_guess()
        w1[p1.Z[0]] = self.nominal_state
        p1.adopt(w1, y1)
        p1.timing.skipped(False)
        self._cold_phase = False
        rec.p1_yielded, rec.p1_fallback = True, False
        rec.p1_preparation_s, rec.p1_feedback_s = (time.perf_counter_ns() - t1) * 1e-9, 0.0
        rec.set_solve(1, p1.timing)

    def feedback(self, t: float, x) -> np.ndarray:
        """Feedback phase: measured vehicle state ``x`` at time ``t`` → thrust (3,).

        ``x = [x, y, ψ, u, v, r]`` with ψ as the vehicle reports it (wrapped or
        not). If :meth:`prepare` was not called for ``t``, it is run first (its
        time is then part of this step's preparation time).

        Parameters
        ----------
        t : float
            Sampling instant (s); times must increase.
        x : array_like, shape (6,)
            Measured vehicle state ``[x, y, ψ, u, v, r]``.
        """
        t_start = time.perf_counter_ns()
        budget = self._budget
        if budget is None:
            return self._feedback_call(t, x, t_start, None)
        with budget:
            return self._feedback_call(t, x, t_start, budget.deadline(t_start))

    def _feedback_call(self, t, x, t_start: int, deadline_ns: int | None) -> np.ndarray:
        self._complete_in_call()
        rec = self._rec
        try:
            t, x = self._check_step(t, x)
            if rec.off_grid:  # accepted off the grid: the nominal restarts from the measurement
                self.nominal_state = None
            rec.reprepared = self._prepared_t is not None and abs(self._prepared_t - t) > 1e-9
            prepared_here = False
            if (
                self.nominal_state is None
                or self._prepared_t is None
                or abs(self._prepared_t - t) > 1e-9
            ):
                self._start_if_needed(t, x)
                reserve = 0.0 if deadline_ns is None else self._budget.reserve_for_p2()
                self._prepare(t, rec, deadline_ns, reserve)
                prepared_here = True
        except ValueError as exc:
            if self._t_last is None:  # no step completed yet: the run starts at the first good one
                self.nominal_state = None
            return self._bad_step(t, exc, t_start)
        self._deadline_ns = deadline_ns
        return self._feedback(t, x, rec, t_start, prepared_here)

    # -- internals ---------------------------------------------------------------------
    def _start_if_needed(self, t: float, x: np.ndarray) -> None:
        if self.nominal_state is None or self._cold_reanchors():  # (a budgeted cold start's steps)
            self._x2d[0] = x
            _km.error_state_row(self._x2d, 0, self._horizon_reference(t).table, 0, self._x_err2d, 0)
            self.nominal_state = self._x_err2d[0].copy()  # Z_nom(0) = X̃_e(0)
            self.tube_size = self.config.initial_tube()

    def _feedback(
        self, t: float, x: np.ndarray, rec: StepRecord, t_start: int, prepared_here: bool
    ) -> np.ndarray:
        cfg, p1, p2 = self.config, self.p1, self.p2
        t0 = time.perf_counter_ns()
        table = self._ref.table
        self._x2d[0] = x
        _km.error_state_row(self._x2d, 0, table, 0, self._x_err2d, 0)  # X̃_e(t0)
        x_err = self._x_err2d[0]
        if self._cold_phase:
            return self._feedback_cold(t, x_err, rec, t_start, t0, prepared_here)
        w2, y2 = self._w2, self._y2
        F0 = p2.insert_measurement(w2, x_err)
        deadline = self._deadline_ns
        reserve = 0.0 if deadline is None else self._budget.reserve_for_tail()
        cold2 = self._cold2 and not self._cold_reanchors()  # (one QP a step during a cold start)
        p2_handed = False
        if cold2 and deadline is None and cfg.cold_start == "converge":  # converged first
            self._solve_p2_cold(w2, y2, self._iterations(True), first_step=True)
        elif cold2 and cfg.cold_start == "converge" and self._p2_cold_within(w2, y2, deadline, reserve):
            pass  # (the same, under a budget that holds it)
        elif not (
            p2_handed := deadline is not None
            and self._p2_handover.left > 0
            and self._p2_handed_over(t, w2, deadline, reserve)
        ):
            p2.solve_from(
                w2, y2, linearized=True, iterations=self._iterations(cold2), deadline_ns=deadline, reserve_s=reserve
            )
            if deadline is not None and not p2.timing.usable:  # outside its tube: exact cones next
                self._begin_p2_handover(t, x_err)
        rec.p2_handed_over = bool(p2_handed)
        if deadline is None and not p2.timing.usable and cfg.p2_rescue and not cold2:
            rec.p2_rescued = self._rescue_p2()  # (exact cones; no budget)
        self.health.record_rescue(t, rec.p2_rescued, p2.timing.status, p2.timing.qp_wall_s, problem=2)
        timing2 = p2.timing
        if timing2.usable:
            u0 = p2.first_input()
            s_next = p2.next_tube_size()
            rec.p2_fallback = False
            self._cold2 = False
            self._p2_plan_left = p2.N
        else:  # shifted previous plan (if it has one), re-saturated; warm start reset
            # Problem 2 first in the next steps — not after the cold start's steps or its take-up:
            # they begin the approach, where Problem 1 must solve (P1_YIELD_STEPS)
            if deadline is not None and timing2.cut_short and not (self._took_up_now or self._cold_reanchors()):
                self._p1_yields = P1_YIELD_STEPS
            if self._p2_plan_left > 0 and not self._cold_reanchors():
                u0 = p2.first_input(w2)
                self._p2_plan_left -= 1
            else:  # the plan is used up, or Problem 2 has none of this nominal plan's (a cold
                # start's iterate, the first solves, a plan just taken up from the cold start):
                # local feedback around the nominal, U = V̄_0 + K (X̃ − Z̄_0)
                z_bar0, v_bar0 = p1.first_stage()
                u0 = v_bar0 + cfg.local_gain @ (x_err - z_bar0)
            s_next = self.tube_size
            p2.reject(w2, y2, own_qp=not p2_handed)
            self._cold2 = False  # as Problem 1: staying cold under faults rarely recovers
            rec.p2_fallback = True
        saturated, finite = _kstep.saturated_thrust(
            F0, self._mass, u0, self._tau_min, self._tau_max, self._tau_safe, self._tau, self._tau_sat
        )
        if not finite:
            rec.p2_fallback = True
        t2 = time.perf_counter_ns()
        if self._tube_resize is not None:  # (outside its tube, no recovery in the budget)
            s_next, self._tube_resize = self._tube_resize, None
            rec.tube_resized = True
        rec.t, rec.saturated = t, bool(saturated)
        rec.p2_feedback_s = rec.feedback_s = (t2 - t0) * 1e-9
        rec.tube_size, rec.tube_size_next = self.tube_size, s_next
        rec.fallback = bool(rec.p1_fallback or rec.p2_fallback)
        rec.fallback_reason = _fallback_reason(rec, p1.timing, timing2)  # (with the thrust: health reads them)
        self._unrecorded = True  # (the rest of the record and the nominal's advance: _complete_record)
        self.tube_size = s_next
        if self._budget is not None:
            self._budget.p2.add(rec.p2_preparation_s + (t2 - t0) * 1e-9)
        return self._finish_step(t, rec, t_start, t2, prepared_here)

    def _advance_nominal(self, v0: np.ndarray) -> None:
        """``Z_nom(t0+δ) = Φ(Z_nom, V_0)`` with the reference of this instant."""
        _krk4.rk4_error_input_into(
            self._nominal.reshape(1, 6), np.ascontiguousarray(v0), self._ref.r_half(1), self.config.dt,
            self._z_next, self._no_sens6, self._no_sens3, False,
        )  # fmt: skip
        self._nominal = self._z_next[0].copy()
        flush_tiny(self._nominal, TINY)  # it decays to the origin: never into subnormals

    def _after_step(self, t: float) -> float:
        """The path's next chunk evaluated ahead (:meth:`ReferenceWindow.prefetch`) when it is
        due and, under a budget, only where this step has the time left for it —
        :data:`PREFETCH_SHARE` of the budget and :data:`~sqp_tube.budget.SAFETY` times the
        longest prefetch measured (the thread's CPU time of the last prefetches, or of a refill
        the step had to do itself) — so that a refill never takes a step's QP time (measured:
        with 1 000 instants a chunk, the refill inside a budgeted step cut Problem 1 short at
        one refill in nine). It is after the thrust and outside the budget's measured tail;
        its time is the step's (:meth:`ControllerBase._complete_step` adds it)."""
        refs = self._refs
        if refs.refill_cpu_s is not None:  # this step's reference was evaluated in the step (no
            # prefetch had had the time): the same work, measured — else a first estimate too
            # high for any step's time left would never be replaced
            self._prefetch_s.add(refs.refill_cpu_s)
            refs.refill_cpu_s = None
        if not refs.due(t + self.config.dt):
            return 0.0
        budget = self._budget
        if budget is not None:
            left = budget.left(self._deadline_ns)
            if left < PREFETCH_SHARE * budget.budget or left < SAFETY * self._prefetch_s.value():
                return 0.0  # (a later step of the margin, or the refill at the chunk's end)
        t0 = time.perf_counter_ns()
        refs.prefetch()
        spent = (time.perf_counter_ns() - t0) * 1e-9
        # the estimate takes the thread's CPU time: a prefetch during which the virtual CPU
        # stalled would otherwise keep its successors out of the steps for a whole window
        self._prefetch_s.add(refs.last_fill_cpu_s)
        return spent

    def _finish_step(self, t: float, rec: StepRecord, t_start: int, t_thrust: int, prepared_here: bool) -> np.ndarray:
        cut = self.p1.timing.cut_short or self.p2.timing.cut_short
        return self._complete_step(t, rec, self._tau_sat.copy(), t_start, t_thrust, prepared_here, cut)

    @property
    def nominal_state(self) -> np.ndarray | None:
        """The nominal error state ``Z_nom`` of the next step (None before the first): advanced
        by the last step's first nominal input after its thrust, when its record is completed
        (:meth:`_complete_record`)."""
        if self._pending is not None:  # (read inside every step: no call where none is pending)
            self._complete_pending()
        return self._nominal

    @nominal_state.setter
    def nominal_state(self, value: np.ndarray | None) -> None:
        self._nominal = value

    def _complete_record(self, rec: StepRecord) -> None:
        """After the thrust of a step that solved Problem 2: the record's fields (:meth:`_record`),
        Problem 2's least-norm multipliers and the nominal state's advance. The next call does
        them first, or the first read of the record or of :attr:`nominal_state`
        (:meth:`ControllerBase._complete_pending`)."""
        if not self._unrecorded:  # (the step's record is complete: a cold step's)
            return
        self._unrecorded = False
        self.p2.finish_multipliers()  # (the next linearisation reads them, the thrust does not)
        self._record(rec, self._x_err2d[0], self._nominal)
        # advance the nominal system exactly: Z_nom(t0+δ) = Φ(Z_nom, V̄_0)
        self._advance_nominal(self.p1.z[self.p1.V[:1]])

    def _record(self, rec: StepRecord, x_err: np.ndarray, z_nom: np.ndarray) -> None:
        """The step record's fields that the thrust does not need (after it: not part of the
        feedback latency), from the error state ``x_err`` and nominal state ``z_nom`` of the step,
        the tube size its record holds and the plans and Problem 2 solve it left."""
        cfg, p1, p2 = self.config, self.p1, self.p2
        z1, w = p1.z, p2.z
        tube_size = rec.tube_size
        rec.tau = self._tau_sat.copy()
        rec.bad_measurement = False
        rec.set_solve(2, p2.timing)
        rec.error_state = x_err.copy()
        rec.nominal_state = z_nom.copy()
        rec.nominal_plan, rec.nominal_inputs = z1[p1.Z], z1[p1.V]
        rec.ancillary_plan, rec.ancillary_inputs = w[p2.X], w[p2.U]
        rec.tube_plan = w[p2.S]
        dist, set0, state0 = _kstep.tube_summary(x_err, z_nom, rec.nominal_plan[p2.N], self._L_qbar)
        rec.tube_distance = dist
        rec.tube_violation = dist - tube_size
        rec.max_slack_excl0 = max(p1.max_slack(z1), p2.max_slack(w), 0.0)
        # Stage 0 is fixed by data (its norm rows are not in the QPs): its slacks are the
        # violations of the measured/nominal initial states themselves.
        rec.max_slack = max(
            rec.max_slack_excl0,
            rec.tube_violation,  # tube at k = 0 (μ_0 = 0)
            set0 - cfg.c,  # 𝕏_e at k = 0
            state0 - cfg.varsigma,  # Problem 1's state set at k = 0
        )
        rec.nominal_cost = p1.cost(z1)

    def _iterations(self, cold: bool) -> int:
        """SQP iterations for this solve: ``sqp_iterations``, or more on a cold start."""
        cfg = self.config
        return max(cfg.sqp_iterations, cfg.cold_start_iterations) if cold else cfg.sqp_iterations


def _reason(timing) -> str:
    """A failed solve's reason for the record: ``budget`` if the step budget cut it short."""
    return "budget" if timing.cut_short else timing.status


def _fallback_reason(rec: StepRecord, timing1, timing2) -> str:
    """The record's ``fallback_reason``: which problem fell back and why (``""`` if neither)."""
    p1 = "P1 " + _reason(timing1) + " " if rec.p1_fallback else ""
    return (p1 + ("P2 " + _reason(timing2) if rec.p2_fallback else "")).strip()
