"""Step records (design §10) and the bounded history of a run.

Every controller step fills one :class:`StepRecord`. Times are seconds measured
with ``time.perf_counter_ns``:

``p1_preparation_s`` / ``p2_preparation_s``
    shift, linearisation and QP data writes of Problem 1 / 2 (before the measurement);
``p1_feedback_s`` / ``p2_feedback_s``
    insertion of the initial state, the QP solve and the unpacking of the solution;
``p1_qp_wall_s`` / ``p1_qp_solver_s`` (and p2)
    the back-end call: our wall time around it, and the time the solver reports;
``preparation_s``
    the controller's preparation phase (all of Problem 1 plus Problem 2's preparation);
``feedback_s``
    measurement → thrust: error state, Problem 2's feedback, the thrust map and saturation;
``total_s``
    the whole step (``preparation_s + feedback_s`` plus bookkeeping).

:class:`History` keeps the scalar fields of the last ``capacity`` records in
preallocated arrays (no growth over long runs) for percentiles.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

__all__ = ["StepRecord", "History", "SCALAR_FIELDS"]


@dataclass(slots=True)
class StepRecord:
    """What one controller step did and how long it took."""

    t: float = 0.0
    tau: np.ndarray | None = None
    fallback: bool = False
    fallback_reason: str = ""
    bad_measurement: bool = False
    saturated: bool = False
    off_grid: bool = False
    reprepared: bool = False
    preparation_s: float = 0.0
    feedback_s: float = 0.0
    total_s: float = 0.0
    p1_preparation_s: float = 0.0
    p1_feedback_s: float = 0.0
    p1_qp_wall_s: float = 0.0
    p1_qp_solver_s: float = 0.0
    p1_status: str = ""
    p1_iterations: int = 0
    p1_sqp_iterations: int = 0
    p2_preparation_s: float = 0.0
    p2_feedback_s: float = 0.0
    p2_qp_wall_s: float = 0.0
    p2_qp_solver_s: float = 0.0
    p2_status: str = ""
    p2_iterations: int = 0
    p2_sqp_iterations: int = 0
    p1_fallback: bool = False
    p2_fallback: bool = False
    tube_size: float = 0.0
    tube_size_next: float = 0.0
    tube_distance: float = 0.0
    tube_violation: float = 0.0
    max_slack: float = 0.0
    max_slack_excl0: float = 0.0
    nominal_cost: float = 0.0
    error_state: np.ndarray | None = None
    nominal_state: np.ndarray | None = None
    nominal_plan: np.ndarray | None = None
    nominal_inputs: np.ndarray | None = None
    ancillary_plan: np.ndarray | None = None
    ancillary_inputs: np.ndarray | None = None
    tube_plan: np.ndarray | None = None


_SCALAR_TYPES = (float, int, bool)
SCALAR_FIELDS: tuple[str, ...] = tuple(
    f.name for f in fields(StepRecord) if f.type in ("float", "int", "bool")
)
STATUS_FIELDS = ("p1_status", "p2_status")


class History:
    """Ring buffer of the scalar fields of the last ``capacity`` step records.

    Examples
    --------
    >>> h = History(capacity=3)
    >>> for i in range(5):
    ...     h.append(StepRecord(t=float(i), total_s=1e-3 * i))
    >>> len(h), h.column("t").tolist()
    (3, [2.0, 3.0, 4.0])
    """

    def __init__(self, capacity: int = 10_000) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be positive, got {capacity}")
        self.capacity = int(capacity)
        self._cols = {name: np.zeros(self.capacity) for name in SCALAR_FIELDS}
        self._status = {name: np.empty(self.capacity, dtype=object) for name in STATUS_FIELDS}
        self._next = 0
        self._count = 0

    def append(self, rec: StepRecord) -> None:
        i = self._next
        for name, col in self._cols.items():
            col[i] = getattr(rec, name)
        for name, col in self._status.items():
            col[i] = getattr(rec, name)
        self._next = (i + 1) % self.capacity
        self._count = min(self._count + 1, self.capacity)

    def __len__(self) -> int:
        return self._count

    def clear(self) -> None:
        self._next = 0
        self._count = 0

    def column(self, name: str) -> np.ndarray:
        """Values of one field, oldest first (a copy)."""
        src = self._cols.get(name)
        if src is None:
            src = self._status.get(name)
        if src is None:
            raise KeyError(
                f"unknown step-record field {name!r}; known: {SCALAR_FIELDS + STATUS_FIELDS}"
            )
        if self._count < self.capacity:
            return src[: self._count].copy()
        return np.concatenate([src[self._next :], src[: self._next]])

    def percentiles(self, name: str, q=(50, 90, 99, 99.9, 100)) -> dict[str, float]:
        """Percentiles of a timing field, e.g. ``{"p50": …, "p99": …, "max": …}``."""
        data = self.column(name).astype(float)
        if data.size == 0:
            return {}
        out = {}
        for qi in q:
            key = "max" if qi == 100 else f"p{qi:g}"
            out[key] = float(np.percentile(data, qi))
        return out
