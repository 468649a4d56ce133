"""The step latency budget (design §10.4): deadlines, time reserves and the collector.

A controller with ``step_budget = B`` gives every call (``step``, or each of
``prepare`` and ``feedback``) a deadline ``B`` after its start. Inside it, every
QP's time limit is the time left minus what must still follow it — for Problem 1
inside ``step``, all of Problem 2 and the step record; for Problem 2, the record.
Those reserves are measured, not guessed: :class:`StepBudget` keeps the largest
duration of each of them over the last :data:`WINDOW` steps (initially from one
timed solve of each problem at construction), times a safety factor, and at most
a fixed share of the budget (:data:`P2_SHARE`, :data:`TAIL_SHARE`): a step during
which the process was descheduled measures milliseconds for a tail of tens of
microseconds, and without the cap that one sample would take the whole budget
from Problem 2's QP for :data:`WINDOW` steps — which, on a busy machine, failed
Problem 2 long enough for the vehicle to leave the tube for good.

Python's garbage collector does not run inside a budgeted call: the call runs with
automatic collection switched off and switches it back on at its end, so a
collection that falls due happens at the next allocation outside the controller.
At construction, :func:`freeze_heap` moves the objects alive then out of the
collector's reach (``gc.freeze``), so that the collections that do run (outside
the step) stay short.
"""

from __future__ import annotations

import contextlib
import gc
import math
import time
from collections.abc import Callable

import numpy as np

__all__ = [
    "StepBudget", "RollingMax", "IterationTime", "freeze_heap", "time_left", "NO_BUDGET", "WINDOW", "SAFETY",
    "P2_SHARE", "TAIL_SHARE", "FIRST_TAIL_S",
]  # fmt: skip

#: Steps over which a reserve's largest duration is kept.
WINDOW = 32
#: Reserves are this multiple of the largest measured duration.
SAFETY = 1.5
#: The largest share of the budget that Problem 1 leaves for Problem 2 inside ``step``.
P2_SHARE = 0.6
#: The largest share of the budget that Problem 2's QP leaves for the tail (thrust,
#: record, nominal update: typically 30–60 µs, so the cap only ever clips outliers).
TAIL_SHARE = 0.2
#: Before the tail is measured (the first call), at most this long (s) is reserved for it:
#: measured 0.04–0.08 ms on the first step of a fresh process (paper-w1 / paper-w2, OSQP
#: at 2 ms and Clarabel at 4 ms), where the share alone reserved 0.8 ms at 4 ms and 1.6 ms
#: at 8 ms — time a first Problem 2 then did not have.
FIRST_TAIL_S = 0.4e-3


def time_left(deadline_ns: int, reserve_s: float = 0.0, now_ns: int | None = None) -> float:
    """Seconds from ``now_ns`` (``perf_counter_ns``; default: now) to ``reserve_s`` before the
    deadline ``deadline_ns`` (negative past it): what a part of a step may still spend."""
    now = time.perf_counter_ns() if now_ns is None else now_ns
    return (deadline_ns - now) * 1e-9 - reserve_s


class RollingMax:
    """The largest of the last ``window`` values (initially ``initial``).

    Parameters
    ----------
    initial : float
        The value before the first :meth:`add` — for the first ``window`` values a floor,
        as for a duration timed at construction.
    window : int, optional
        Values kept.
    provisional : bool, optional
        ``initial`` is a guess, not a measurement: the first :meth:`add` replaces it (a
        guess kept for a whole window outweighs what is measured; a budgeted cold start
        lasts fewer steps than the window).
    """

    def __init__(self, initial: float, window: int = WINDOW, provisional: bool = False) -> None:
        self._values = np.full(int(window), float(initial))
        self._i = 0
        self._provisional = bool(provisional)

    def add(self, value: float) -> None:
        if self._provisional:
            self._values.fill(value)
            self._provisional = False
        self._values[self._i] = value
        self._i = (self._i + 1) % self._values.size

    def value(self) -> float:
        return float(self._values.max())


class IterationTime(RollingMax):
    """A compiled solver's CPU time per iteration (s): the largest of its last ``window``
    solves' (the thread's CPU time: a solve preempted by another task does not inflate it,
    where wall time over a decaying maximum let one preempted solve hold the cap below the
    iterations a QP needs for dozens of solves), ``first`` until one is measured; and the
    iterations a time limit leaves it.

    Parameters
    ----------
    first : float
        The guess before the first measurement (replaced by it).
    window : int
        Solves kept.
    """

    def __init__(self, first: float, window: int) -> None:
        super().__init__(first, window, provisional=True)
        self._first, self._window = float(first), int(window)

    def cap(self, max_iter: int, time_limit: float) -> int:
        """The iterations that fit in ``time_limit`` (s; ``inf``: ``max_iter``), at most
        ``max_iter``."""
        if time_limit == math.inf:
            return max_iter
        return min(max_iter, int(time_limit / self.value()))

    def took(self, cpu0_ns: int, iterations: int) -> None:
        """A solve of ``iterations`` iterations that started at the thread's CPU time
        ``cpu0_ns`` (``time.thread_time_ns``) ended now."""
        if iterations:
            self.add((time.thread_time_ns() - cpu0_ns) * 1e-9 / iterations)

    def forget(self) -> None:
        """Back to the first guess, nothing measured (after the solves that load the code)."""
        RollingMax.__init__(self, self._first, self._window, provisional=True)


class StepBudget:
    """Deadlines and measured reserves of a controller with a step budget.

    Parameters
    ----------
    budget : float
        Seconds per call, measurement in to thrust out.
    p2_initial : float
        First estimate (s) of Problem 2's preparation + feedback (a floor for the first
        :data:`WINDOW` steps).

    Notes
    -----
    What follows the last QP (thrust, record, nominal update) is not guessed: the first
    call reserves the cap, :data:`TAIL_SHARE` of the budget but at most
    :data:`FIRST_TAIL_S`, and its measurement replaces it. A fixed first guess (50 µs) was
    0.18–0.23 ms short in the machine's slow phases (before the step's kernels and record
    rows were loaded at construction), and the first step of a budgeted cold start then
    ended 0.26–0.62 ms past a 20 ms budget.
    """

    def __init__(self, budget: float, p2_initial: float) -> None:
        self.budget = float(budget)
        self.budget_ns = int(round(self.budget * 1e9))
        self.p2 = RollingMax(p2_initial)
        self.tail = RollingMax(min(TAIL_SHARE * self.budget, FIRST_TAIL_S) / SAFETY, provisional=True)
        self._gc_was_enabled = False
        #: Called at the start of every budgeted call (the controller's held-back warnings).
        self.on_enter: Callable[[], None] | None = None

    def deadline(self, start_ns: int) -> int:
        """The deadline (``perf_counter_ns``) of a call that started at ``start_ns``."""
        return start_ns + self.budget_ns

    def reserve_for_p2(self) -> float:
        """Time (s) Problem 1 must leave inside ``step``: Problem 2 and the record, at most
        :data:`P2_SHARE` of the budget (so that a few slow Problem 2 solves, e.g. while the
        machine is busy, cannot starve Problem 1 for the whole window)."""
        return min(SAFETY * (self.p2.value() + self.tail.value()), P2_SHARE * self.budget)

    def reserve_for_tail(self) -> float:
        """Time (s) Problem 2's QP must leave: the thrust, the record, the nominal update;
        at most :data:`TAIL_SHARE` of the budget (a descheduled step's sample must not
        take Problem 2's time for the next :data:`WINDOW` steps)."""
        return min(SAFETY * self.tail.value(), TAIL_SHARE * self.budget)

    @staticmethod
    def left(deadline_ns: int) -> float:
        """Seconds to the deadline (negative past it)."""
        return time_left(deadline_ns)

    # -- the collector -----------------------------------------------------------------
    def __enter__(self) -> StepBudget:
        """A budgeted call: automatic garbage collection off for its duration."""
        self._gc_was_enabled = gc.isenabled()
        if self._gc_was_enabled:
            gc.disable()
        if self.on_enter is not None:
            self.on_enter()
        return self

    def __exit__(self, *exc) -> None:
        """Collection back on if it was on (a due collection then runs outside the call)."""
        if self._gc_was_enabled:
            gc.enable()


#: The context of a call without a budget (nothing held).
NO_BUDGET = contextlib.nullcontext()


def freeze_heap() -> None:
    """Collect once, then move every object alive out of the collector's generations
    (``gc.freeze``): the long-lived controller and its arrays are never scanned again.

    What an earlier call froze is given back to the collector first (``gc.unfreeze``):
    frozen objects are never collected, so without it a budgeted controller dropped in a
    reference cycle (e.g. a benchmark's wrapper around its ``step``) stayed in memory for
    the rest of the process — a campaign, a benchmark, a test session. The objects still
    alive are frozen again."""
    gc.unfreeze()
    gc.collect()
    gc.freeze()
