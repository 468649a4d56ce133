"""The reference along one horizon, evaluated once per sampling instant."""

from __future__ import annotations

import math
import time

import numpy as np

from sqp_tube.discretization import half_step_times
from sqp_tube.paths import _REF_FIELDS, Path, Reference

_R_M_ROW = _REF_FIELDS.index("r_m")  # (the row of r_m in a table)

__all__ = ["HorizonReference", "ReferenceWindow", "slice_reference", "REFERENCE_CHUNK", "PREFETCH_MARGIN"]

#: Sampling instants a :class:`ReferenceWindow` evaluates a precomputable path for at once.
#: A path's evaluation costs about the same for 1 instant as for 100 (Sinusoid: 95 µs for
#: 100 instants, 201 µs for 1 000, 765 µs for 6 000; a chunk's fill 118 / 236 µs): 100
#: instants a chunk made every hundredth step about 0.3 ms longer (paper-w1, OSQP: 0.66
#: against 0.33 ms median; in a 200-step run one of its two longest steps). 1 000 instants
#: cover a 200-step run from the fill at construction; a long run refills once every 1 000
#: steps, such a step 0.86–1.10 ms (docs/results/hot-path-limits.md, fourteenth session).
REFERENCE_CHUNK = 1000
#: Instants before a chunk's end from which the next one may be evaluated ahead
#: (:meth:`ReferenceWindow.due`): the steps in which a controller can do it after its thrust.
PREFETCH_MARGIN = 100


def slice_reference(ref: Reference, sl: slice) -> Reference:
    """The reference restricted to ``sl`` of its time axis (views, no copies)."""
    return Reference(*(getattr(ref, f)[sl] for f in _REF_FIELDS))


class HorizonReference:
    """Reference on the RK4 half-step grid ``t0 + j δ/2`` of the longest horizon.

    Attributes
    ----------
    t0 : float
    table : ndarray, shape (9, 2N+1)
        The fields at ``t0 + j δ/2`` as one table (the compiled kernels' layout,
        :mod:`sqp_tube.kernels.model`); may be a view into a :class:`ReferenceWindow`.
    half : Reference
        Fields of shape (2N+1,), at ``t0 + j δ/2`` (views of ``table``'s rows, made on
        first use).
    grid : Reference
        Fields of shape (N+1,), at the sampling instants ``t_k = t0 + kδ`` (views).
    """

    __slots__ = ("t0", "table", "_half", "_grid")

    def __init__(self, t0: float, table: np.ndarray) -> None:
        self.t0 = t0
        self.table = table
        self._half: Reference | None = None
        self._grid: Reference | None = None

    @property
    def half(self) -> Reference:
        if self._half is None:
            self._half = Reference(*self.table)
        return self._half

    @property
    def grid(self) -> Reference:
        if self._grid is None:
            self._grid = slice_reference(self.half, slice(0, None, 2))
        return self._grid

    @classmethod
    def evaluate(cls, path: Path, t0: float, dt: float, n: int) -> HorizonReference:
        return cls.from_reference(t0, path.reference(half_step_times(t0, dt, n)))

    @classmethod
    def from_reference(cls, t0: float, half: Reference) -> HorizonReference:
        """From the reference on the half-step grid (fields of shape (2N+1,))."""
        table = np.empty((len(_REF_FIELDS), np.shape(half.u_m)[0]))
        for i, f in enumerate(_REF_FIELDS):
            table[i] = getattr(half, f)
        return cls(t0, table)

    def r_half(self, n: int) -> np.ndarray:
        """``r_m`` at ``t0 + j δ/2``, ``j = 0 … 2n``: what the RK4 of the first ``n`` stages
        takes (a view of ``table``'s row; no :class:`Reference` is built)."""
        return self.table[_R_M_ROW, : 2 * n + 1]


class _Chunk:
    """One evaluation of the path: the table of ``count`` instants from ``base`` (its first
    ``finite_cols`` columns finite)."""

    __slots__ = ("base", "table", "count", "finite_cols")

    def __init__(self) -> None:
        self.base: float | None = None
        self.table: np.ndarray | None = None
        self.count = 0
        self.finite_cols = 0

    def slot(self, t: float, dt: float) -> int | None:
        """``i`` with ``t = base + i δ`` (to 1e-9 δ) if the chunk holds that instant, else None."""
        if self.base is None:
            return None
        x = (t - self.base) / dt
        i = round(x)
        if i < 0 or i >= self.count or abs(x - i) > 1e-9:
            return None
        return int(i)

    def clear(self) -> None:
        """Hold nothing (its table is kept for the next evaluation)."""
        self.base, self.count = None, 0


class ReferenceWindow:
    """The reference of successive sampling instants, evaluated in chunks.

    A controller needs, at each instant ``t``, the reference at ``t + j δ/2``,
    ``j = 0 … 2N``. On the regular grid ``t = t_base + i δ`` the window evaluates the
    path once for ``chunk`` instants ahead and hands out views of that table; an
    instant off the grid, or a path that cannot be evaluated over a whole chunk (a
    ``ValueError`` or a non-finite value somewhere in it), is evaluated on its own.
    The chunk after the current one can be evaluated ahead, when the caller has the time
    (:meth:`due`, :meth:`prefetch`: a controller does it after a step's thrust, where its
    budget allows); :meth:`at` then switches to it without evaluating the path.

    Parameters
    ----------
    path : Path
    dt : float
        δ.
    n : int
        Stages of the longest horizon.
    chunk : int
        Instants per evaluation (:data:`REFERENCE_CHUNK`); fewer where the path cannot be
        evaluated over that many (the chunk is halved until it can, down to one instant).
    margin : int, optional
        :meth:`due` from this many instants before the current chunk's end (default
        :data:`PREFETCH_MARGIN`, at most half a chunk).
    """

    def __init__(
        self, path: Path, dt: float, n: int, chunk: int = REFERENCE_CHUNK, margin: int | None = None
    ) -> None:
        self.path, self.dt, self.n, self.chunk = path, float(dt), int(n), int(chunk)
        self.margin = min(PREFETCH_MARGIN, max(self.chunk // 2, 1)) if margin is None else int(margin)
        self._cur, self._next = _Chunk(), _Chunk()  # the chunk read now; the one evaluated ahead
        # the instants from which and until which the next chunk is due (inf: not due; set
        # once per chunk, so that the steps' test of it is two comparisons)
        self._due_from = self._due_to = math.inf
        self._fail_end: float | None = None  # the earliest end of an evaluation that failed
        self._out = np.empty((2, len(_REF_FIELDS), 2 * self.n + 1))
        self._flip = 0
        #: the thread's CPU time (s) of the window's last evaluation of the path
        self.last_fill_cpu_s = 0.0
        #: the CPU time (s) of an evaluation :meth:`at` had to do (nothing evaluated the
        #: instant's chunk ahead), for the caller's estimate of a prefetch; None if none since
        #: the caller last reset it
        self.refill_cpu_s: float | None = None

    def at(self, t: float, own: bool = False) -> HorizonReference:
        """The horizon reference from ``t``, all finite (``ValueError`` for a bad path).

        Its table is one of two buffers, valid until the next call but one — or, with
        ``own``, an array of its own (an allocation: not for the steps)."""
        cur, dt = self._cur, self.dt
        i = cur.slot(t, dt)
        if i is None:
            if self._next.slot(t, dt) is not None:  # evaluated ahead: switch to it
                self._cur, self._next = self._next, cur
                self._next.clear()
                self._set_due()
            else:
                self._fill(cur, t)
                self.refill_cpu_s = self.last_fill_cpu_s
                self._next.clear()  # (a fill off the chunks' sequence: what follows it is not known)
                self._set_due()
            cur = self._cur
            i = cur.slot(t, dt)
        if i is not None and 2 * (i + self.n) < cur.finite_cols:
            # a C-contiguous copy (the kernels are compiled for one array layout), into one
            # of two buffers: this instant's reference stays valid while the next is built
            if own:
                return HorizonReference(t, cur.table[:, 2 * i : 2 * (i + self.n) + 1].copy())
            out = self._out[self._flip]
            self._flip ^= 1
            np.copyto(out, cur.table[:, 2 * i : 2 * (i + self.n) + 1])
            return HorizonReference(t, out)
        ref = HorizonReference.evaluate(self.path, t, self.dt, self.n)
        if not np.isfinite(ref.table).all():  # the field is named only on failure
            bad = _REF_FIELDS[int(np.argmin(np.isfinite(ref.table).all(axis=1)))]
            raise ValueError(f"{bad} is not finite")
        return ref

    def prefill(self, t: float) -> None:
        """Evaluate the chunk from the instant ``t`` now (e.g. at a controller's construction,
        so that its first step does not): later calls of :meth:`at` on the grid from ``t``
        read it."""
        self._fill(self._cur, float(t))
        self._next.clear()
        self._set_due()
        self.refill_cpu_s = None

    def covers(self, t: float) -> bool:
        """The current chunk holds the instant ``t`` (no evaluation needed for it)."""
        return self._cur.slot(t, self.dt) is not None

    def due(self, t: float) -> bool:
        """The chunk after the current one is worth evaluating now: the instant ``t`` is no
        more than :attr:`margin` instants before the current chunk's end, the chunk was
        evaluated in full (not halved at the path's end) and the next one is not evaluated yet."""
        return self._due_from <= t < self._due_to

    def prefetch(self) -> None:
        """Evaluate the chunk after the current one (see :meth:`due`) into the second table,
        unless it is there already."""
        cur = self._cur
        if cur.base is not None and not self._next.count:
            self._fill(self._next, cur.base + cur.count * self.dt)
            self._due_from = math.inf

    def _set_due(self) -> None:
        """:attr:`_due_from` for the current chunk (nothing evaluated ahead of it yet)."""
        cur, dt = self._cur, self.dt
        if cur.base is None or cur.count < self.chunk:
            self._due_from = self._due_to = math.inf
            return
        self._due_from = cur.base + (cur.count - self.margin - 1e-9) * dt
        self._due_to = cur.base + (cur.count - 1e-9) * dt

    def _fill(self, target: _Chunk, t: float) -> None:
        cpu = time.thread_time_ns()
        self._fill_chunk(target, t)
        self.last_fill_cpu_s = (time.thread_time_ns() - cpu) * 1e-9

    def _fill_chunk(self, target: _Chunk, t: float) -> None:
        target.base = t
        chunk = self.chunk
        if self._fail_end is not None:  # a path that ends: not asked again past where it failed
            chunk = max(1, min(chunk, int((self._fail_end - t) / self.dt + 1e-9) - self.n))
        while True:
            times = half_step_times(t, self.dt, self.n + chunk - 1)
            try:
                ref = self.path.reference(times)
                break
            except ValueError:  # e.g. the path is not defined over the whole chunk: fewer instants
                end = float(times[-1])
                self._fail_end = end if self._fail_end is None else min(self._fail_end, end)
                if chunk == 1:
                    target.count = target.finite_cols = 0
                    return
                chunk = max(1, chunk // 2)
        if target.table is None:  # one table per chunk buffer for the run, rewritten per chunk
            target.table = np.empty((len(_REF_FIELDS), 2 * (self.n + self.chunk) - 1))
        table = target.table[:, : times.size]
        for i, f in enumerate(_REF_FIELDS):
            table[i] = getattr(ref, f)
        finite = np.isfinite(table).all(axis=0)
        target.finite_cols = int(np.argmin(finite)) if not finite.all() else finite.size
        target.count = chunk
