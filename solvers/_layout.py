"""Format conversions shared by the back-ends, built once at setup.

Nothing here drops a stored entry: patterns are assembled from the CSC
``indices``/``indptr`` arrays directly (never through ``sp.triu``, ``+`` or a
COO round trip, which sum duplicates or drop zeros), and every assembled
pattern comes with an index map from the frozen ``.data`` order of the input
matrices, so that an update is ``np.take`` plus a sign multiply into a
preallocated array.

Row classes (from the bounds at setup, :class:`BoundLayout`):

========== ===================== =========================
class      bounds                conic form ``s = b - a z``
========== ===================== =========================
eq         ``l == u``            zero cone, ``b = u``
upper      ``l = -inf, u < inf``  ``s >= 0``, ``b = u``
lower      ``l > -inf, u = inf``  ``s >= 0``, ``a -> -a``, ``b = -l``
two-sided  ``-inf < l < u < inf`` two rows: upper and lower
free       both infinite          dropped
========== ===================== =========================
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = [
    "INFINITY",
    "BoundLayout",
    "ConeForm",
    "RowStack",
    "SymmetricPattern",
    "is_canonical_csc",
]

#: Bounds with magnitude at or above this are treated as infinite.
INFINITY = 1e20


def is_canonical_csc(M: sp.csc_matrix | sp.csc_array) -> bool:
    """True when every column has strictly increasing row indices (sorted, no duplicates)."""
    indices = np.asarray(M.indices)
    indptr = np.asarray(M.indptr)
    if indices.size == 0:
        return True
    if indices.min() < 0 or indices.max() >= M.shape[0]:
        return False
    steps = np.diff(indices)
    # a step across a column boundary may be anything; inside a column it must be > 0
    col_start = np.zeros(indices.size, dtype=bool)
    col_start[indptr[1:-1][indptr[1:-1] < indices.size]] = True
    return bool(np.all((steps > 0) | col_start[1:]))


def entry_columns(M: sp.csc_matrix | sp.csc_array) -> np.ndarray:
    """Column index of every stored entry, in ``.data`` order."""
    return np.repeat(np.arange(M.shape[1], dtype=np.intp), np.diff(M.indptr))


class BoundLayout:
    """Row classification of ``l <= A z <= u`` frozen at setup.

    Parameters
    ----------
    l, u : ndarray, shape (m,)
        Bounds at setup; magnitudes ``>= INFINITY`` are infinite.

    Attributes
    ----------
    l, u : ndarray
        The setup bounds with infinite entries replaced by ``-inf``/``inf``.
    eq, upper, lower, two, free : ndarray of int
        Row indices of each class (see the module docstring).
    """

    def __init__(self, l: np.ndarray, u: np.ndarray) -> None:
        lower_inf = l <= -INFINITY
        upper_inf = u >= INFINITY
        finite = ~lower_inf & ~upper_inf
        self.l = np.where(lower_inf, -np.inf, l).astype(float)
        self.u = np.where(upper_inf, np.inf, u).astype(float)
        self.eq = np.flatnonzero(finite & (l == u))
        self.two = np.flatnonzero(finite & (l != u))
        self.upper = np.flatnonzero(lower_inf & ~upper_inf)
        self.lower = np.flatnonzero(~lower_inf & upper_inf)
        self.free = np.flatnonzero(lower_inf & upper_inf)
        self.lower_inf = np.flatnonzero(lower_inf)
        self.upper_inf = np.flatnonzero(upper_inf)
        self._lower_finite = np.flatnonzero(~lower_inf)
        self._upper_finite = np.flatnonzero(~upper_inf)

    @property
    def m(self) -> int:
        """Number of rows."""
        return int(self.l.size)

    def write(
        self,
        l_buf: np.ndarray,
        u_buf: np.ndarray,
        l: np.ndarray | None,
        u: np.ndarray | None,
        check: bool = False,
    ) -> None:
        """Write new bounds into ``l_buf``/``u_buf`` keeping the frozen pattern.

        Infinite-at-setup entries stay infinite; equality rows take their value
        from ``u`` when given, else from ``l``.  With ``check`` the pattern is
        verified first (``ValueError`` on violation, buffers untouched).
        """
        if check:
            self.check(l_buf, u_buf, l, u)
        if l is not None:
            np.copyto(l_buf, l)
            l_buf[self.lower_inf] = -np.inf
        if u is not None:
            np.copyto(u_buf, u)
            u_buf[self.upper_inf] = np.inf
            l_buf[self.eq] = u_buf[self.eq]
        elif l is not None:
            u_buf[self.eq] = l_buf[self.eq]

    def check(
        self,
        l_buf: np.ndarray,
        u_buf: np.ndarray,
        l: np.ndarray | None,
        u: np.ndarray | None,
    ) -> None:
        """Raise ``ValueError`` if an update would break the frozen pattern."""
        for name, new, finite in (("l", l, self._lower_finite), ("u", u, self._upper_finite)):
            if new is None:
                continue
            vals = new[finite]
            bad = ~np.isfinite(vals) | (np.abs(vals) >= INFINITY)
            if np.any(bad):
                row = int(finite[np.flatnonzero(bad)[0]])
                raise ValueError(
                    f"{name}[{row}] = {new[row]} but that bound was finite at setup "
                    "(the infinite pattern is frozen)"
                )
        if l is not None and u is not None and np.any(l[self.eq] != u[self.eq]):
            row = int(self.eq[np.flatnonzero(l[self.eq] != u[self.eq])[0]])
            raise ValueError(
                f"row {row} is an equality row (frozen at setup) but l={l[row]} != u={u[row]}"
            )
        new_l = (l_buf if l is None else l).copy()
        new_u = (u_buf if u is None else u).copy()
        new_l[self.lower_inf] = -np.inf
        new_u[self.upper_inf] = np.inf
        if u is not None:
            new_l[self.eq] = new_u[self.eq]
        elif l is not None:
            new_u[self.eq] = new_l[self.eq]
        if np.any(new_l > new_u):
            row = int(np.flatnonzero(new_l > new_u)[0])
            raise ValueError(f"l must be <= u; row {row} has l={new_l[row]}, u={new_u[row]}")


@dataclass(frozen=True)
class RowStack:
    """A CSC pattern assembled from rows of source matrices, with its index map.

    ``data = sign * source_data[source]`` where ``source_data`` concatenates the
    ``.data`` arrays of the source matrices (in the order given at build).

    Attributes
    ----------
    shape : tuple of int
    indptr, indices : ndarray
        CSC structure of the stacked matrix (sorted, no duplicates).
    source : ndarray of intp
        Index of every stacked entry into the concatenated source data.
    sign : ndarray of float
        ``+1`` or ``-1`` per stacked entry.
    """

    shape: tuple[int, int]
    indptr: np.ndarray
    indices: np.ndarray
    source: np.ndarray
    sign: np.ndarray

    @property
    def nnz(self) -> int:
        """Number of stored entries."""
        return int(self.source.size)

    def fill(self, source_data: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write the stacked values into ``out`` (preallocated, shape (nnz,))."""
        np.take(source_data, self.source, out=out)
        np.multiply(out, self.sign, out=out)
        return out

    def matrix(self, data: np.ndarray) -> sp.csc_matrix:
        """CSC matrix with the stacked pattern and ``data`` (setup or stateless paths only)."""
        return sp.csc_matrix((data, self.indices, self.indptr), shape=self.shape)

    def dense(self, data: np.ndarray) -> np.ndarray:
        """Dense array with the stacked pattern and ``data``."""
        out = np.zeros(self.shape)
        cols = np.repeat(np.arange(self.shape[1]), np.diff(self.indptr))
        out[self.indices, cols] = data
        return out


def stack_rows(
    sources: Sequence[sp.csc_matrix | sp.csc_array],
    blocks: Sequence[tuple[int, np.ndarray, float]],
    n: int,
) -> RowStack:
    """Stack ``sign * sources[j][rows]`` for each ``(j, rows, sign)`` in ``blocks``.

    Parameters
    ----------
    sources : sequence of CSC matrices with ``n`` columns
        Canonical CSC; stored zeros are kept.
    blocks : sequence of (source index, row indices, sign)
        Row indices within a block must be distinct.
    n : int
        Number of columns.
    """
    offsets = np.cumsum([0] + [M.nnz for M in sources])
    rows_out, cols_out, src_out, sign_out = [], [], [], []
    next_row = 0
    for j, rows, sign in blocks:
        M = sources[j]
        rows = np.asarray(rows, dtype=np.intp)
        position = np.full(M.shape[0], -1, dtype=np.intp)
        position[rows] = np.arange(rows.size)
        entry_rows = position[M.indices]
        keep = np.flatnonzero(entry_rows >= 0)
        rows_out.append(next_row + entry_rows[keep])
        cols_out.append(entry_columns(M)[keep])
        src_out.append(offsets[j] + keep)
        sign_out.append(np.full(keep.size, float(sign)))
        next_row += rows.size
    if rows_out:
        r, c = np.concatenate(rows_out), np.concatenate(cols_out)
        s, g = np.concatenate(src_out), np.concatenate(sign_out)
    else:
        r = c = s = np.zeros(0, dtype=np.intp)
        g = np.zeros(0)
    order = np.lexsort((r, c))
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(c, minlength=n), out=indptr[1:])
    return RowStack(
        shape=(int(next_row), int(n)),
        indptr=indptr,
        indices=r[order].astype(np.int64),
        source=s[order].astype(np.intp),
        sign=g[order],
    )


@dataclass(frozen=True)
class SymmetricPattern:
    """Full symmetric pattern of a Hessian given by its upper triangle.

    ``full.data = P_data[source]``; stored zeros are kept.
    """

    stack: RowStack

    @classmethod
    def from_upper(cls, P: sp.csc_matrix | sp.csc_array) -> SymmetricPattern:
        """Build the pattern of ``P + P^T - diag(P)`` from the upper triangle ``P``."""
        n = P.shape[0]
        rows = np.asarray(P.indices, dtype=np.intp)
        cols = entry_columns(P)
        idx = np.arange(P.nnz, dtype=np.intp)
        strict = rows < cols
        r = np.concatenate([rows, cols[strict]])
        c = np.concatenate([cols, rows[strict]])
        s = np.concatenate([idx, idx[strict]])
        order = np.lexsort((r, c))
        indptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(c, minlength=n), out=indptr[1:])
        stack = RowStack((n, n), indptr, r[order].astype(np.int64), s[order], np.ones(s.size))
        return cls(stack)

    def matrix(self, P_data: np.ndarray) -> sp.csc_matrix:
        """Full symmetric CSC matrix (stateless paths only)."""
        return self.stack.matrix(P_data[self.stack.source])

    def dense(self, P_data: np.ndarray) -> np.ndarray:
        """Full symmetric dense array."""
        return self.stack.dense(P_data[self.stack.source])


class ConeForm:
    """Conic standard form ``s = b - A_c z``, ``s in {0}^e x R+^p x SOC...``.

    Row order: equality rows (zero cone), then upper, lower, two-sided upper,
    two-sided lower rows (nonnegative cone), then the SOC rows with
    ``A_c = -G``, ``b = g``.  Duals ``d`` of this form satisfy
    ``P z + q + A_c^T d = 0``; :meth:`row_duals` maps them back to the OSQP
    convention and the SOC part is ``y_cone`` directly.

    Parameters
    ----------
    layout : BoundLayout
    A : CSC, shape (m, n)
    G : CSC, shape (k, n), or None
    """

    def __init__(
        self,
        layout: BoundLayout,
        A: sp.csc_matrix | sp.csc_array,
        G: sp.csc_matrix | sp.csc_array | None,
    ) -> None:
        n = A.shape[1]
        m = layout.m
        k = 0 if G is None else G.shape[0]
        groups = [  # (rows, sign, bound source: 0 = l, 1 = u)
            (layout.eq, 1.0, 1),
            (layout.upper, 1.0, 1),
            (layout.lower, -1.0, 0),
            (layout.two, 1.0, 1),
            (layout.two, -1.0, 0),
        ]
        self.n_zero = int(layout.eq.size)
        self.n_nonneg = int(sum(g[0].size for g in groups[1:]))
        self.n_linear = self.n_zero + self.n_nonneg
        self.k = k
        self.row_src = np.concatenate([g[0] for g in groups]).astype(np.intp)
        self.row_sign = np.concatenate([np.full(g[0].size, g[1]) for g in groups])
        b_src = [g[0] + g[2] * m for g in groups]
        b_sign = [np.full(g[0].size, g[1]) for g in groups]
        sources: list[sp.csc_matrix | sp.csc_array] = [A]
        blocks: list[tuple[int, np.ndarray, float]] = [(0, g[0], g[1]) for g in groups]
        if G is not None:
            sources.append(G)
            blocks.append((1, np.arange(k), -1.0))
            b_src.append(2 * m + np.arange(k))
            b_sign.append(np.ones(k))
        self.stack = stack_rows(sources, blocks, n)
        self.b_src = np.concatenate(b_src).astype(np.intp)
        self.b_sign = np.concatenate(b_sign)
        self.m = m

    @property
    def rows(self) -> int:
        """Number of conic rows."""
        return self.n_linear + self.k

    def fill_b(self, lug: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write ``b`` from ``lug = [l, u, g]`` (finite entries only are read)."""
        np.take(lug, self.b_src, out=out)
        np.multiply(out, self.b_sign, out=out)
        return out

    def row_duals(self, d_linear: np.ndarray) -> np.ndarray:
        """OSQP-convention row duals ``y`` (m,) from the linear part of ``d``."""
        return np.bincount(self.row_src, weights=self.row_sign * d_linear, minlength=self.m)
