"""The reference along one horizon, evaluated once per sampling instant."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sqp_tube.discretization import half_step_times
from sqp_tube.paths import _REF_FIELDS, Path, Reference

__all__ = ["HorizonReference", "slice_reference"]


def slice_reference(ref: Reference, sl: slice) -> Reference:
    """The reference restricted to ``sl`` of its time axis (views, no copies)."""
    return Reference(*(getattr(ref, f)[sl] for f in _REF_FIELDS))


@dataclass(slots=True)
class HorizonReference:
    """Reference on the RK4 half-step grid ``t0 + j δ/2`` of the longest horizon.

    Attributes
    ----------
    t0 : float
    half : Reference
        Fields of shape (2N+1,), at ``t0 + j δ/2``.
    grid : Reference
        Fields of shape (N+1,), at the sampling instants ``t_k = t0 + kδ``.
    table : ndarray, shape (9, 2N+1)
        The half-grid fields as one table (the compiled kernels' layout,
        :mod:`sqp_tube.kernels.model`); ``half`` and ``grid`` are views of its rows.
    """

    t0: float
    half: Reference
    grid: Reference
    table: np.ndarray

    @classmethod
    def evaluate(cls, path: Path, t0: float, dt: float, n: int) -> HorizonReference:
        return cls.from_reference(t0, path.reference(half_step_times(t0, dt, n)))

    @classmethod
    def from_reference(cls, t0: float, half: Reference) -> HorizonReference:
        """From the reference on the half-step grid (fields of shape (2N+1,))."""
        table = np.empty((len(_REF_FIELDS), np.shape(half.u_m)[0]))
        for i, f in enumerate(_REF_FIELDS):
            table[i] = getattr(half, f)
        half = Reference(*table)
        return cls(t0, half, slice_reference(half, slice(0, None, 2)), table)

    def stages(self, n: int) -> tuple[np.ndarray, Reference]:
        """``r_m`` on the half grid of the first ``n`` stages and the grid reference
        at their start times."""
        return self.half.r_m[: 2 * n + 1], slice_reference(self.grid, slice(0, n))
