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
    """

    t0: float
    half: Reference
    grid: Reference

    @classmethod
    def evaluate(cls, path: Path, t0: float, dt: float, n: int) -> HorizonReference:
        half = path.reference(half_step_times(t0, dt, n))
        return cls(t0, half, slice_reference(half, slice(0, 2 * n + 1, 2)))

    def stages(self, n: int) -> tuple[np.ndarray, Reference]:
        """``r_m`` on the half grid of the first ``n`` stages and the grid reference
        at their start times."""
        return self.half.r_m[: 2 * n + 1], slice_reference(self.grid, slice(0, n))
