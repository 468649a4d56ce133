"""Problem 1 solved ahead of the loop by :meth:`TubeMPC.initialize` (design §10.4).

Problem 1 never reads a measurement: its initial state is the nominal state, which evolves
by the nominal plan's own first input (``Z_nom(t0+δ) = Z̄_1``). Its plans of the instants
after ``t0`` are therefore known before the loop starts, and ``initialize()`` solves them
there (``TubeMPCConfig.initialize_lookahead`` instants), exactly as the steps would without
a budget. A step at one of those instants takes its plan up instead of solving — Problem 1's
re-iterations and slow first real-time QPs of the approach stage (8.6 ms at ``t = δ`` on
paper-w2) leave the loop, and under a ``step_budget`` Problem 2 has the budget to itself
there. The first step of a run without ``initialize()`` and without a budget does the
same after its cold start. A step off that schedule (another time, or a nominal state that
is not the predicted one: a re-anchored or held step) drops what is left, and Problem 1
solves again from the last plan taken up.

>>> look = NominalLookahead()
>>> len(look), look.take(0.1, np.zeros(6), None, None)
(0, False)
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass

import numpy as np

from sqp_tube.ocp.problem import PhaseTiming
from sqp_tube.records import StepRecord
from sqp_tube.steptime import HorizonReference

__all__ = ["AheadPlan", "NominalLookahead", "TIME_TOL", "STATE_TOL"]

#: A step takes a plan solved ahead if its time is the plan's instant within this (s) …
TIME_TOL = 1e-9
#: … and its nominal state the one the plan starts from within this (∞-norm): the same
#: arithmetic, except the reference evaluated at a time a rounding away.
STATE_TOL = 1e-9


@dataclass(frozen=True, slots=True)
class AheadPlan:
    """Problem 1 of one instant, solved ahead: what a step at that instant takes up.

    Attributes
    ----------
    ref : HorizonReference
        The reference of its instant ``ref.t0`` (a table of its own).
    nominal_state : numpy.ndarray, shape (6,)
        The nominal state ``Z_nom(t)`` the plan starts from.
    z, y : numpy.ndarray
        Problem 1's accepted iterate and multipliers after the solve (``y`` may be None).
    timing : PhaseTiming
        The solve's outcome (status, iterations), without its QP times: no solver runs in
        the step that takes the plan up.
    fallback, rescued : bool
        The record's ``p1_fallback`` and ``p1_rescued`` of that solve.
    """

    ref: HorizonReference
    nominal_state: np.ndarray
    z: np.ndarray
    y: np.ndarray | None
    timing: PhaseTiming
    fallback: bool
    rescued: bool


class NominalLookahead:
    """The plans of Problem 1 solved ahead, oldest first (see the module)."""

    def __init__(self) -> None:
        self._plans: deque[AheadPlan] = deque()

    def __len__(self) -> int:
        return len(self._plans)

    def clear(self) -> None:
        """Forget every plan left."""
        self._plans.clear()

    def add(self, ref: HorizonReference, nominal_state: np.ndarray, p1, rec: StepRecord) -> None:
        """Keep Problem 1's state after its solve of the instant of ``ref`` (a reference
        with a table of its own) from ``nominal_state`` (``p1``: the
        :class:`~sqp_tube.nominal.NominalProblem`; ``rec``: the record that solve wrote)."""
        self._plans.append(
            AheadPlan(
                ref, nominal_state.copy(), p1.z.copy(), None if p1.y is None else p1.y.copy(),
                dataclasses.replace(p1.timing, qp_wall_s=0.0, qp_solver_s=0.0, lq_s=0.0), bool(rec.p1_fallback),
                bool(rec.p1_rescued),
            )
        )

    def take(self, t: float, nominal_state: np.ndarray, p1, rec: StepRecord | None) -> bool:
        """At a step of instant ``t`` from ``nominal_state``: if the next plan is that
        instant's, install it in ``p1`` (instant, iterate, multipliers, timing without QP times) and
        fill ``rec``'s Problem 1 fields (``p1_ahead``); returns whether it did. Any other
        step drops every plan left."""
        if not self._plans:
            return False
        plan = self._plans[0]
        if abs(plan.ref.t0 - t) > TIME_TOL or float(np.max(np.abs(plan.nominal_state - nominal_state))) > STATE_TOL:
            self._plans.clear()
            return False
        self._plans.popleft()
        p1.set_instant(plan.ref, plan.nominal_state)
        p1.z, p1.y = plan.z, plan.y
        p1.timing.copy_from(plan.timing)
        rec.set_solve(1, p1.timing)
        rec.p1_ahead = True
        rec.p1_fallback, rec.p1_rescued = plan.fallback, plan.rescued
        rec.p1_preparation_s = rec.p1_feedback_s = 0.0
        return True
