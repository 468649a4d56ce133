"""The cold start of the tube MPC outside the loop and across a step budget (design §10.4).

:meth:`ColdStartSteps.initialize` iterates Problem 1 (then Problem 2) to convergence
before the loop, outside any budget. Without it, a controller with a step budget
runs its cold start across the first steps' budgets: the SQP solves Problem 1 of the
instant it began at (:class:`ColdStart`: that instant's nominal state and reference,
kept, so that the SQP converges on a fixed problem; an ADMM QP cut short goes on at
the next step), while the vehicle gets the local law around the re-timed current
iterate; once converged the plan is re-timed to the current instant and taken up.
"""

from __future__ import annotations

import time

import numpy as np

from sqp_tube.kernels import model as _km
from sqp_tube.kernels import step as _kstep
from sqp_tube.model import error_state
from sqp_tube.records import StepRecord
from sqp_tube.steptime import HorizonReference

__all__ = ["BUDGETED_COLD_TOL", "ColdStart", "ColdStartSteps"]

#: Step size that ends the SQP of a cold start spread over sampling instants (what the
#: first RTI step needs; the strict ``sqp_tol`` is for :meth:`TubeMPC.initialize`).
BUDGETED_COLD_TOL = 1e-4


class ColdStart:
    """A budgeted cold start in progress: the instant it solves Problem 1 for (``t0``, its
    reference and nominal state), the steps since (``offset``) and the current iterate."""

    def __init__(self, t0: float, ref: HorizonReference, z0: np.ndarray) -> None:
        self.t0 = t0
        self.ref = HorizonReference(t0, ref.table.copy())  # the window's buffers are reused
        self.z0 = z0.copy()
        self.offset = 0
        self.iterate: np.ndarray | None = None

    def resume(self, p1) -> tuple[np.ndarray, np.ndarray | None]:
        """Problem 1 back on the cold start's own instant, from its last iterate."""
        p1.set_instant(self.ref, self.z0)
        w = p1.z if p1.z is not None else self.iterate
        return w.copy(), p1.y


class ColdStartSteps:
    """The cold-start methods of :class:`sqp_tube.TubeMPC` (a mixin: it uses the
    controller's problems, reference window, budget and work arrays)."""

    def initialize(self, t0: float, x0) -> None:
        """Cold start before the loop, outside any budget, for a first step at ``t0`` from the
        measured state ``x0``: Problem 1 iterated to convergence (up to
        ``cold_start_converge_iterations`` SQP iterations, ending at ``sqp_tol``), then
        Problem 2 at ``x0``, and the controller is left prepared for ``t0``. The first
        ``step(t0, x)`` then runs only Problem 2's warm feedback QP.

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
        w1, y1 = p1.prepare(ref, self.nominal_state, True)
        p1.start_cold(w1, self._iterations(True), cfg.cold_start_converge_iterations)
        p1.advance_cold(w1, y1)
        if p1.cold_result is None or not p1.cold_result.usable:  # the first step cold-starts as without it
            p1.reset_warm_start()
            return
        self._cold1 = False
        p1.cancel_cold()
        z_bar, v_bar = p1.unpack(p1.z)
        w2, y2 = p2.prepare(ref, z_bar, v_bar, self.tube_size, True)
        p2.insert_measurement(w2, error_state(x0, ref.grid.at(0)))
        p2.solve_from(w2, y2, linearized=True, iterations=cfg.cold_start_converge_iterations)
        rec = self._rec
        rec.set_solve(1, p1.timing)
        rec.p1_fallback = False
        if p2.timing.usable:
            self._cold2 = False
            self._w2, self._y2 = p2.prepare_again()
        else:
            p2.reset_warm_start()
            self._w2, self._y2 = p2.prepare(ref, z_bar, v_bar, self.tube_size, True)
        self._prepared_t = t0

    # -- state -------------------------------------------------------------------------

    def _prepare_cold(self, t, ref, w1, y1, deadline_ns: int, reserve_s: float) -> None:
        """One step of the budgeted cold start (design §10.4). The cold start solves Problem 1
        of the instant it began at (its nominal state and reference kept, so its SQP converges
        on a fixed problem); meanwhile the vehicle gets the local law around that instant's
        current iterate. Once converged, the plan is re-timed to this instant (shifted by the
        steps that passed, extended by the local law) and taken up."""
        p1, budget = self.p1, self._budget
        if not p1.cold_pending:
            p1.start_cold(w1, self._iterations(True), self.config.cold_start_converge_iterations)
            self._cold_start = ColdStart(t, ref, self.nominal_state)
        tail = budget.reserve_for_tail() if reserve_s > 0.0 else 0.0
        n_sqp = self._iterations(True) - self._iterations(True) // 2  # as many as the default cold start
        done = p1.advance_cold(w1, y1, deadline_ns, tail, tol=BUDGETED_COLD_TOL, done_when_inside=n_sqp)
        cs = self._cold_start
        cs.offset = int(round((t - cs.t0) / self.config.dt))
        info = p1.cold_result
        if done and info is not None and info.usable:  # take the plan up at this instant
            p1.adopt(p1.retime(p1.z, cs.offset, cs.t0, ref, self.path))
            p1.set_instant(ref, p1.first_stage()[0].copy())
            self.nominal_state = p1.z_nom0.copy()
            self._cold1 = False
            # without the time for Problem 2 in this call, the plan's local law applies once more
            self._cold_phase = reserve_s > 0.0 and budget.left(deadline_ns) < reserve_s
            return
        if done:  # a failed cold start begins again at the next instant
            p1.cancel_cold()
        self._cold_phase = True
        cs.iterate = p1.z if p1.z is not None else w1

    def _feedback_cold(self, t, x_err, rec: StepRecord, t_start: int, t0: int, prepared_here: bool) -> np.ndarray:
        """A step of the budgeted cold start: no plan yet, so the local law ``U = K X̃`` is
        applied (saturated) and the nominal state follows ``Z⁺ = Φ(Z, K Z)``; flagged."""
        cfg, p1 = self.config, self.p1
        _km.thrust_offset_row(self._x_err2d, 0, self._ref.table, 0, self._P, self._F0_2d, 0)
        z_nom = self.nominal_state
        K = cfg.local_gain
        if self._cold1:  # the local law around the cold start's iterate, at this step's stage
            cs = self._cold_start
            plan = p1.retime(cs.iterate, cs.offset, cs.t0, self._ref, self.path)  # the iterate, re-timed
            z_k, v_k = p1.first_stage(plan)
            u0, v0 = v_k + K @ (x_err - z_k), None
            self.nominal_state = z_nom = z_k.copy()  # where the cold start's plan has the nominal
            reason = "budget: cold start in progress (local law around its iterate)"
        else:  # the plan is ready, Problem 2 not yet: U = V̄_0 + K (X̃ − Z̄_0)
            z_bar0, v0 = p1.first_stage()
            u0 = v0 + K @ (x_err - z_bar0)
            reason = "budget: plan ready, Problem 2 from the next step (local law around the plan)"
        saturated, _ = _kstep.saturated_thrust(
            self._F0_2d[0], self._mass, u0, self._tau_min, self._tau_max, self._tau_safe, self._tau, self._tau_sat
        )
        t2 = time.perf_counter_ns()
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
