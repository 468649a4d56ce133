"""The region a tube design must cover: a ball of error states and the path's reference ranges.

Assumption 1 (paper eqs. 25–28) needs Lipschitz constants valid wherever the real
state and its prediction go. The region is the ball ``‖Z‖_Q̄ ≤ radius`` of error
states together with the ranges of the reference quantities that enter the
error dynamics and their Jacobians (``r_m``; for the thrust-hold prediction also
``u_m``, ``v_m``, ``u̇_m``, ``v̇_m``) over the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sqp_tube.paths import Path

__all__ = ["Region", "reference_ranges"]

#: Spacing (s) of the grid on which the reference ranges are sampled.
REFERENCE_GRID = 1e-3


@dataclass(frozen=True)
class Region:
    """Error states ``‖Z‖_Q̄ ≤ radius`` along a run on a path.

    Attributes
    ----------
    radius : float
        Radius of the ball of error states in the Q̄-norm.
    r_m : tuple of float
        ``(min, max)`` of the reference yaw rate over the run (rad/s).
    speed : float
        Largest ``sqrt(u_m² + v_m²)`` over the run (m/s).
    accel : float
        Largest ``sqrt(u̇_m² + v̇_m²)`` over the run (m/s²).
    t_range : tuple of float
        The time interval the ranges were taken over (s).
    """

    radius: float
    r_m: tuple[float, float]
    speed: float
    accel: float
    t_range: tuple[float, float]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius) and self.radius > 0.0):
            raise ValueError(f"Region.radius must be positive and finite, got {self.radius!r}")
        lo, hi = self.r_m
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"Region.r_m must be a finite (min, max) pair, got {self.r_m!r}")

    @property
    def r_m_max(self) -> float:
        """``max |r_m|`` over the run."""
        return max(abs(self.r_m[0]), abs(self.r_m[1]))

    def with_radius(self, radius: float) -> Region:
        """The same reference ranges over another ball."""
        return Region(float(radius), self.r_m, self.speed, self.accel, self.t_range)


def reference_ranges(path: Path, t0: float, t1: float, radius: float) -> Region:
    """The :class:`Region` of a run on ``path`` over ``[t0, t1]`` with a ball of ``radius``.

    The reference is sampled every :data:`REFERENCE_GRID` seconds and each range is
    widened by the largest change between neighbouring samples, which covers the
    values between samples for a path whose derivatives do not change faster than
    that over one grid step (every smooth path of :mod:`sqp_tube.paths`).

    Raises
    ------
    ValueError
        If the interval is empty or not finite.
    """
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise ValueError(f"reference_ranges: need finite t0 < t1, got [{t0}, {t1}]")
    n = max(int(math.ceil((t1 - t0) / REFERENCE_GRID)), 2) + 1
    ref = path.reference(np.linspace(t0, t1, n))

    def widened(values: np.ndarray) -> tuple[float, float]:
        pad = float(np.max(np.abs(np.diff(values)))) if values.size > 1 else 0.0
        return float(np.min(values)) - pad, float(np.max(values)) + pad

    r_lo, r_hi = widened(np.asarray(ref.r_m, float))
    speed = widened(np.hypot(ref.u_m, ref.v_m))[1]
    accel = widened(np.hypot(ref.du_m, ref.dv_m))[1]
    return Region(float(radius), (r_lo, r_hi), speed, accel, (float(t0), float(t1)))
