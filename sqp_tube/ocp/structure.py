"""Fixed QP sparsity: variables, rows and value slots into the CSC data arrays.

A :class:`SparsityBuilder` collects blocks of matrix entries while a problem is
laid out at construction. ``build()`` freezes the pattern into CSC matrices
(``P`` upper triangle and ``A``), explicit structural zeros included, and turns
every block into a :class:`Slot`: an index array into the frozen ``.data``
order. Per step, values are then written with ``data[slot.index] = values``,
no sparse matrix is ever built again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["Slot", "SparsityBuilder"]


@dataclass(frozen=True, slots=True)
class Slot:
    """Positions of a block of entries in a frozen CSC ``.data`` array.

    ``index`` has the shape the block was registered with, so that a value
    array of that shape can be written as ``data[slot.index] = values``.
    """

    index: np.ndarray


class _Pattern:
    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.shapes: list[tuple[int, ...]] = []
        self.shared: list[np.ndarray] = []
        self.count = 0

    def add(self, rows: np.ndarray, cols: np.ndarray, shared: bool = False) -> int:
        rows, cols = np.broadcast_arrays(
            np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64)
        )
        self.rows.append(rows.ravel())
        self.cols.append(cols.ravel())
        self.shapes.append(rows.shape)
        self.shared.append(np.full(rows.size, shared))
        self.count += 1
        return self.count - 1

    def freeze(self, shape: tuple[int, int], name: str) -> tuple[sp.csc_matrix, list[Slot]]:
        rows = np.concatenate(self.rows) if self.rows else np.zeros(0, dtype=np.int64)
        cols = np.concatenate(self.cols) if self.cols else np.zeros(0, dtype=np.int64)
        shared = np.concatenate(self.shared) if self.shared else np.zeros(0, dtype=bool)
        # CSC order is (column, row): unique keys in that order are the data positions
        keys, position = np.unique(cols * shape[0] + rows, return_inverse=True)
        position = position.ravel()
        own = np.bincount(position[~shared], minlength=keys.size)
        if np.any(own > 1):
            raise ValueError(f"{name}: two blocks register the same entry")
        ucols, urows = np.divmod(keys, shape[0])
        mat = sp.csc_matrix((np.ones(keys.size), (urows, ucols)), shape=shape)
        mat.sort_indices()
        slots, start = [], 0
        for shp in self.shapes:
            size = int(np.prod(shp))
            slots.append(Slot(position[start : start + size].reshape(shp)))
            start += size
        mat.data = np.zeros_like(mat.data)
        return mat, slots


class SparsityBuilder:
    """Lays out a QP's variables, constraint rows and sparse entries once.

    Examples
    --------
    >>> b = SparsityBuilder()
    >>> x = b.variables("x", (3, 2))          # index array of shape (3, 2)
    >>> r = b.rows("dyn", 2)
    >>> h = b.a_entries(r[:, None], x[0][None, :])   # a 2 x 2 block of A
    >>> P, A, G, slots = b.build()
    >>> A.shape, P.shape
    ((2, 6), (6, 6))
    """

    def __init__(self) -> None:
        self.n = 0
        self.m = 0
        self.var_blocks: dict[str, np.ndarray] = {}
        self.row_blocks: dict[str, np.ndarray] = {}
        self.k = 0  # rows of the cone matrix G (second-order-cone blocks)
        self.cone_sizes: list[int] = []
        self._a = _Pattern()
        self._p = _Pattern()
        self._g = _Pattern()
        self._handles: list[tuple[str, int]] = []

    def variables(self, name: str, shape: int | tuple[int, ...]) -> np.ndarray:
        """Allocate a block of decision variables; returns their indices in ``shape``."""
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        size = int(np.prod(shape))
        idx = np.arange(self.n, self.n + size).reshape(shape)
        self.n += size
        self.var_blocks[name] = idx
        return idx

    def rows(self, name: str, shape: int | tuple[int, ...]) -> np.ndarray:
        """Allocate a block of constraint rows; returns their indices in ``shape``."""
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        size = int(np.prod(shape))
        idx = np.arange(self.m, self.m + size).reshape(shape)
        self.m += size
        self.row_blocks[name] = idx
        return idx

    def a_entries(self, rows: np.ndarray, cols: np.ndarray) -> int:
        """Register entries of ``A`` (broadcast ``rows`` against ``cols``); returns a handle."""
        self._handles.append(("A", self._a.add(rows, cols)))
        return len(self._handles) - 1

    def p_entries(self, rows: np.ndarray, cols: np.ndarray, shared: bool = False) -> int:
        """Register entries of ``P``; each (i, j) is stored in the upper triangle.

        ``shared=True`` lets the entries coincide with other blocks' (the
        Hessian of a constraint term on variables that also carry a cost):
        their slot then points at the common position, and values must be
        *added* there (``np.add.at``), not assigned.
        """
        rows, cols = np.broadcast_arrays(np.asarray(rows), np.asarray(cols))
        lo, hi = np.minimum(rows, cols), np.maximum(rows, cols)
        self._handles.append(("P", self._p.add(lo, hi, shared)))
        return len(self._handles) - 1

    def cone_block(self, size: int) -> np.ndarray:
        """Allocate one second-order-cone block of ``size`` rows of ``w = G z + g``
        (``w[0] ≥ ‖w[1:]‖``); returns its row indices in ``G``."""
        idx = np.arange(self.k, self.k + size)
        self.k += size
        self.cone_sizes.append(size)
        return idx

    def g_entries(self, rows: np.ndarray, cols: np.ndarray) -> int:
        """Register entries of the cone matrix ``G``; returns a handle."""
        self._handles.append(("G", self._g.add(rows, cols)))
        return len(self._handles) - 1

    def build(self) -> tuple[sp.csc_matrix, sp.csc_matrix, sp.csc_matrix | None, list[Slot]]:
        """Freeze the pattern: ``(P_upper, A, G or None, slots)``, slots indexed by handle."""
        P, p_slots = self._p.freeze((self.n, self.n), "P")
        A, a_slots = self._a.freeze((self.m, self.n), "A")
        G, g_slots = self._g.freeze((self.k, self.n), "G") if self.k else (None, [])
        table = {"P": p_slots, "A": a_slots, "G": g_slots}
        slots = [table[kind][i] for kind, i in self._handles]
        return P, A, G, slots
