"""The one numba configuration of the package's kernels."""

from __future__ import annotations

from numba import njit

__all__ = ["jit"]

#: ``@njit`` with an on-disk cache, no GIL, IEEE semantics (no fastmath) and numpy's
#: error model (a division by zero gives inf/NaN as in numpy, not an exception).
jit = njit(cache=True, nogil=True, error_model="numpy")
