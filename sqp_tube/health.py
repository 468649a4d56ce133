"""Controller health: a controller that has stopped controlling says so (design §10).

A step *falls back* when a QP failed (the shifted plan or the local law was applied),
the thrust was not finite, or the input was bad and the last safe thrust was held. The
thrust that leaves the controller is finite and inside the limits either way, so a
run that falls back on most steps looks like a working run unless someone says so:

* :class:`Health` counts the fallbacks of a run (``fallbacks``, ``consecutive``,
  ``last_reason``) and issues a :class:`ControllerDegraded` warning **once at the onset**
  of each run of fallbacks (the first fallback after a good step) and **once more** when
  ``degraded_after`` steps in a row have fallen back (the config field of that name);
  a hold that lasts longer than the config's ``hold_limit_s`` warns once when the
  controller gives up holding (:meth:`Health.hold_expired`).
* A first plan that keeps a slack (its sets out of reach within the horizon from the
  first state) is taken up, as the converged NLP's would be, with a
  :class:`PlanOutsideSets` warning (:meth:`Health.first_plan_outside`).
* A vehicle outside its tube under a step budget too short for Problem 2's exact-cone
  recovery is told once per run with a :class:`NoTubeRecovery` warning
  (:meth:`Health.no_tube_recovery`).
* :func:`is_degraded` is the run-level verdict used by the metrics, the report, the
  command line and the campaigns: a run whose fallback share is above
  :data:`DEGRADED_SHARE` did not run the tube MPC and its containment figures are not
  the tube MPC's.

>>> import warnings
>>> h = Health("tube", degraded_after=3)
>>> with warnings.catch_warnings(record=True) as seen:
...     warnings.simplefilter("always")
...     for fb in (False, True, True, True, True, False):
...         h.record(0.0, fb, "P2 max_iter" if fb else "")
>>> len(seen), h.fallbacks, h.consecutive, h.longest, h.last_reason
(2, 4, 0, 4, 'P2 max_iter')
"""

from __future__ import annotations

import os
import sys
import warnings
from dataclasses import dataclass, field

__all__ = ["ControllerDegraded", "DEGRADED_SHARE", "Health", "NoTubeRecovery", "PlanOutsideSets", "is_degraded"]

#: Fallback share of a run above which it is flagged *degraded* (metrics, report, CLI,
#: campaigns). The paper's runs with the default settings have none; 5 % of a 200-step
#: run is 10 steps on which the tube MPC did not solve its problem.
DEGRADED_SHARE = 0.05


class ControllerDegraded(RuntimeWarning):
    """The controller is not running its control law: its QPs fail (it applies the
    shifted plan or the local law), or it holds a thrust because its input is bad."""


class NoTubeRecovery(UserWarning):
    """The vehicle is outside its tube and the step budget cannot hold Problem 2's recovery:
    on the linearised norms (OSQP) Problem 2 fails there, and the exact-cone QP that
    recovers it (the hand-over, design §10.3) does not fit the budget. The controller then
    re-sizes the tube to hold the vehicle (``StepRecord.tube_resized``): the tube MPC runs
    on, its containment figures are for the re-sized tube. With the tube kept, the vehicle
    stayed on the fallback law for good in 1 of 10 runs of paper-w1 at 2 ms after
    ``initialize()`` on a 2-core AMD EPYC (none of 12 at 3 ms). A longer budget, or exact
    cones (``norm_mode="soc"`` on Clarabel), avoids the situation."""


class PlanOutsideSets(UserWarning):
    """The cold start's converged first plan keeps a slack: its sets (the terminal set
    ``‖Z_N1‖ ≤ σ``, the state set) cannot be reached from the first state within the
    horizon, so the tube MPC runs without the guarantee that assumes them. The horizon
    that reaches them: ``sqp-tube tube design``."""


def is_degraded(fallback_share: float, threshold: float = DEGRADED_SHARE) -> bool:
    """Whether a run with this share of fallback steps is *degraded* (share > threshold).

    >>> is_degraded(0.0), is_degraded(0.5)
    (False, True)
    """
    return bool(fallback_share > threshold)


def _advice(reason: str) -> str:
    """What to try for a fallback reason."""
    if reason.startswith("bad measurement"):
        return "check the measurement and the sampling times passed to step()"
    if reason.startswith("bad path"):
        return "check the path: its reference must be finite over every horizon of the run"
    if "budget" in reason:  # (the step budget's: "P1 budget", "P2 budget", a cold start's steps)
        return ("the step budget cut the solve short: call initialize() before the loop (the cold start "
                "outside any budget), split the step into prepare() and feedback() (each has the budget "
                "to itself), or give a larger step_budget ('sqp-tube bench latency --step-budget S' "
                "counts its misses)")
    if "time_limit" in reason:
        return "raise qp_time_limit, or shorten the horizons n1/n2"
    if "infeasible" in reason:
        return ("the QP has no solution: try a back-end that solves these QPs (solvers.available(); "
                "clarabel is the default), shorter horizons, or a smaller omega_bar")
    if "max_iter" in reason:
        return "raise qp_max_iter, or try the default back-end clarabel"
    return "try the default back-end clarabel (solvers.available() lists the back-ends that pass the self-check)"


@dataclass
class Health:
    """Fallback counters of one run and the warnings they trigger (module docstring).

    Parameters
    ----------
    controller : str
        The controller's name (for the messages).
    degraded_after : int
        Consecutive fallbacks that trigger the second warning.

    Attributes
    ----------
    steps, fallbacks : int
        Steps recorded and those that fell back.
    consecutive, longest : int
        Current and longest run of consecutive fallbacks.
    last_reason : str
        The reason of the latest fallback ('' before any).
    rescued_in_a_row : int
        Current run of consecutive steps whose Problem 1 the cold start's solver solved
        after its own QP failed (``TubeMPCConfig.p1_rescue``).
    p2_rescued_in_a_row : int
        The same for Problem 2 (``TubeMPCConfig.p2_rescue``).
    """

    controller: str = "controller"
    degraded_after: int = 5
    steps: int = 0
    fallbacks: int = 0
    consecutive: int = 0
    longest: int = 0
    last_reason: str = ""
    rescued_in_a_row: int = 0
    p2_rescued_in_a_row: int = 0
    #: :meth:`no_tube_recovery` has warned in this run.
    warned_no_recovery: bool = False
    #: Hold the warnings until :meth:`flush` (a controller with a step budget flushes at the
    #: start of its next call, inside that call's budget: printing a warning costs ~0.1 ms,
    #: which the step that falls back has not planned for).
    defer: bool = False
    _pending: list[tuple[str, type[Warning]]] = field(default_factory=list, repr=False)

    def reset(self) -> None:
        """Forget the run."""
        self.steps = self.fallbacks = self.consecutive = self.longest = 0
        self.rescued_in_a_row = self.p2_rescued_in_a_row = 0
        self.last_reason = ""
        self.warned_no_recovery = False

    @property
    def fallback_share(self) -> float:
        """Fallbacks per step recorded (0 before the first step)."""
        return self.fallbacks / self.steps if self.steps else 0.0

    @property
    def degraded(self) -> bool:
        """:func:`is_degraded` of the run so far."""
        return is_degraded(self.fallback_share)

    def record(self, t: float, fallback: bool, reason: str) -> None:
        """Count one step; warn at the onset of fallbacks and at ``degraded_after`` in a row."""
        self.steps += 1
        if not fallback:
            self.consecutive = 0
            return
        self.fallbacks += 1
        self.consecutive += 1
        self.longest = max(self.longest, self.consecutive)
        self.last_reason = reason
        if self.consecutive == 1:
            self._warn(f"{self.controller}: fell back at t = {t:.6g} s ({reason}); "
                       f"the thrust is not the control law's. {_advice(reason)}")
        if self.consecutive == self.degraded_after:
            self._warn(f"{self.controller}: {self.consecutive} consecutive steps have fallen back "
                       f"(t = {t:.6g} s, last: {reason}); the controller is not controlling. {_advice(reason)}")

    def hold_expired(self, t: float, held_s: float, limit_s: float) -> None:
        """Warn that a thrust held for ``held_s`` > ``limit_s`` is given up (zero thrust)."""
        self._warn(f"{self.controller}: thrust held for {held_s:.3g} s > hold_limit_s = {limit_s:.3g} s "
                   f"at t = {t:.6g} s ({self.last_reason}); applying zero thrust until a good step")

    def record_rescue(self, t: float, rescued: bool, status: str, qp_s: float, problem: int = 1) -> None:
        """Count a step whose Problem ``problem`` (1 or 2) was (``rescued``) or was not rescued;
        warn once at ``degraded_after`` rescues in a row: each is a failed QP (``status``) and
        ``qp_s`` of the rescuing solver."""
        if problem == 1:
            self.rescued_in_a_row = count = self.rescued_in_a_row + 1 if rescued else 0
        else:
            self.p2_rescued_in_a_row = count = self.p2_rescued_in_a_row + 1 if rescued else 0
        if count == self.degraded_after:
            by = "the cold start's solver" if problem == 1 else "Problem 2 with exact cones"
            self._warn(f"{self.controller}: Problem {problem}'s QP has failed {count} steps in a row "
                       f"(t = {t:.6g} s, {status}); {by} solved it each time (p{problem}_rescue), "
                       f"{1e3 * qp_s:.3g} ms of QPs in the last step. "
                       f"Try the default back-end clarabel, or p{problem}_rescue=False to fall back instead")

    def first_plan_outside(self, t: float, excess: float, n1: int) -> None:
        """Warn (:class:`PlanOutsideSets`) that the first plan taken up at ``t`` leaves its
        sets by ``excess`` with ``n1`` stages (once per cold start: the caller's)."""
        self._warn(
            f"{self.controller}: the first plan (t = {t:.6g} s) leaves its sets by {excess:.3g}: "
            f"the converged plan keeps that slack, the sets being out of reach in N1 = {n1} stages "
            "from this state; the tube MPC runs, without the guarantee that assumes a plan inside "
            "its sets ('sqp-tube tube design' gives the horizon that reaches them)",
            PlanOutsideSets,
        )

    def cold_start_starved(self, t: float, losses: int, budget_s: float) -> None:
        """Warn (:class:`ControllerDegraded`) that the budgeted cold start lost its last
        ``losses`` SQP iterations to the deadline and its unconverged plan was taken up at
        ``t`` (``budget_s``: the step budget)."""
        self._warn(
            f"{self.controller}: the budgeted cold start's last {losses} SQP iterations ran out of the "
            f"{budget_s * 1e3:.3g} ms step budget; its unconverged plan was taken up at t = {t:.6g} s and "
            "Problem 1's real-time iterations go on from it. Call initialize() before the loop (it is "
            "outside any budget), or give the steps a larger step_budget",
        )

    def no_tube_recovery(self, t: float, reserve_s: float, limit_s: float, budget_s: float, size: float) -> None:
        """Warn (:class:`NoTubeRecovery`, once per run) that at ``t`` the vehicle is outside its
        tube, Problem 2's exact-cone recovery, ``reserve_s`` with its margins, exceeds the
        ``limit_s`` of the ``budget_s`` step budget it may take, and the tube is re-sized to
        ``size`` instead."""
        if self.warned_no_recovery:
            return
        self.warned_no_recovery = True
        self._warn(
            f"{self.controller}: outside its tube at t = {t:.6g} s, Problem 2 failed, and its recovery (an "
            f"exact-cone QP, {1e3 * reserve_s:.3g} ms with its margins, measured) does not fit the "
            f"{1e3 * limit_s:.3g} ms it may take of the {1e3 * budget_s:.3g} ms step budget: the tube is re-sized "
            f"to contain the vehicle (S = {size:.3g}; StepRecord.tube_resized), and the tube MPC's containment "
            "holds for that tube, not the one carried so far. Give the steps a larger step_budget, or use "
            "norm_mode='soc' on clarabel",
            NoTubeRecovery,
        )

    def _warn(self, message: str, category: type[Warning] = ControllerDegraded) -> None:
        if self.defer:
            self._pending.append((message, category))
        else:
            warnings.warn(message, category, stacklevel=_caller_level())

    def flush(self) -> None:
        """Issue the warnings held back (``defer``), oldest first."""
        pending, self._pending = self._pending, []
        for message, category in pending:
            warnings.warn(message, category, stacklevel=_caller_level())


_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))


def _caller_level() -> int:
    """``stacklevel`` of the first frame outside this package (the user's call to
    ``step``/``feedback``), so that the warning points at the user's code."""
    frame, level = sys._getframe(1), 1
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(_PACKAGE_DIR):
        frame, level = frame.f_back, level + 1
    return level
