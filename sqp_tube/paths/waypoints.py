"""A C³ path through user waypoints: a quintic interpolating spline in time (design §2).

Exported as :class:`sqp_tube.paths.Waypoints`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import make_interp_spline

from sqp_tube.paths.base import Derivatives, Path, _positive

__all__ = ["Waypoints"]

#: Samples per spline segment for the heading table and the speed check.
_SAMPLES_PER_SEGMENT = 256
#: The spline is rejected if its speed drops below this fraction of ``speed``.
_MIN_SPEED_RATIO = 1e-2


class Waypoints(Path):
    """A quintic spline ``p_m(t)`` through waypoints, timed by chord length.

    The waypoint ``i`` is reached at ``t_i = (Σ_{j<i} ‖P_{j+1} − P_j‖) / speed``,
    so the path takes as long as its polygon travelled at ``speed``. The spline
    is ``scipy.interpolate.make_interp_spline(k=5)`` with two end conditions at
    each end: velocity ``speed`` along the first (last) chord and zero
    acceleration. It interpolates every waypoint for any ``n ≥ 2`` (for ``n = 2``
    it is the quintic Hermite polynomial of these conditions: the straight chord
    at constant speed). The knots are the waypoint times, all simple, so the path
    is C⁴ on ``[0, T_end]``.

    Outside ``[0, T_end]`` the path continues on the end tangent lines at
    ``speed`` (``ṗ`` constant, ``p̈ = p⃛ = 0``). The path is C² at ``t = 0`` and
    ``t = T_end`` (the jerk jumps there), C³ everywhere else.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Waypoints, ``n ≥ 2``, finite, consecutive points distinct.
    speed : float
        Nominal travel speed (m/s), positive.

    Attributes
    ----------
    points : ndarray, shape (n, 2)
    knots : ndarray, shape (n,)
        Waypoint times ``t_i``; ``knots[-1]`` is ``t_end``.
    t_end : float

    Raises
    ------
    ValueError
        If ``points`` is not a finite (n, 2) array with ``n ≥ 2`` and distinct
        consecutive points, if ``speed`` is not positive, or if the spline almost
        stops (its speed, sampled 256 times per segment, falls below 1 % of
        ``speed``, e.g. at a reversal): its heading is undefined there.
    """

    precomputable = True

    name = "waypoints"

    def __init__(self, points: ArrayLike, speed: float = 1.0):
        super().__init__()
        pts = _check_points(points)
        self.speed = _positive("speed", speed)
        chords = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        self.points = pts
        self.knots = np.concatenate([[0.0], np.cumsum(chords)]) / self.speed
        self.t_end = float(self.knots[-1])
        v0 = self.speed * (pts[1] - pts[0]) / chords[0]
        v1 = self.speed * (pts[-1] - pts[-2]) / chords[-1]
        zero = np.zeros(2)
        spline = make_interp_spline(
            self.knots, pts, k=5, bc_type=([(1, v0), (2, zero)], [(1, v1), (2, zero)])
        )
        self._splines = [spline] + [spline.derivative(nu) for nu in (1, 2, 3)]
        # End points and tangents of the extension, taken from the spline itself.
        self._ends = [(spline(tb), self._splines[1](tb)) for tb in (0.0, self.t_end)]
        self._build_heading_table()

    def _build_heading_table(self) -> None:
        grid = [
            np.linspace(a, b, _SAMPLES_PER_SEGMENT, endpoint=False)
            for a, b in zip(self.knots[:-1], self.knots[1:], strict=True)
        ]
        times = np.concatenate(grid + [[self.t_end]])
        dp = self._splines[1](times).T
        speed = np.hypot(dp[0], dp[1])
        i = int(np.argmin(speed))
        if speed[i] < _MIN_SPEED_RATIO * self.speed:
            raise ValueError(
                f"points: the spline through these waypoints almost stops (speed {speed[i]:.3g} "
                f"m/s at t = {times[i]:.4g} s, nominal {self.speed:g}); its heading is undefined "
                "there. Avoid reversals or spread the waypoints around sharp corners"
            )
        psi = np.unwrap(np.arctan2(dp[1], dp[0]))
        steps = np.abs(np.diff(psi))
        if steps.size and np.max(steps) > math.pi / 4:  # a near-stop between samples
            raise ValueError("points: the spline turns too sharply to track its heading")
        self._heading_times, self._heading_psi = times, psi

    def derivatives(self, t: np.ndarray) -> Derivatives:
        t = np.asarray(t, dtype=float)
        out = [s(np.clip(t, 0.0, self.t_end)).T.copy() for s in self._splines]
        for mask, t_b, (p_b, v_b) in zip(
            (t < 0.0, t > self.t_end), (0.0, self.t_end), self._ends, strict=True
        ):
            if np.any(mask):
                out[0][:, mask] = p_b[:, None] + v_b[:, None] * (t[mask] - t_b)
                out[1][:, mask] = v_b[:, None]
                out[2][:, mask] = 0.0
                out[3][:, mask] = 0.0
        return out[0], out[1], out[2], out[3]

    def heading(self, t: np.ndarray, raw: np.ndarray) -> np.ndarray:
        # Branch from the table built at construction; constant beyond the ends,
        # which is exactly the heading of the tangent-line extension.
        approx = np.interp(t, self._heading_times, self._heading_psi)
        return raw + 2.0 * math.pi * np.round((approx - raw) / (2.0 * math.pi))


def _check_points(points: ArrayLike) -> np.ndarray:
    try:
        pts = np.array(points, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"points must be a numeric array of shape (n, 2), got {points!r}") from exc
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
        raise ValueError(f"points must have shape (n, 2) with n >= 2, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite (no NaN or inf)")
    chords = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    scale = max(1.0, float(np.max(np.abs(pts))))
    dup = np.flatnonzero(chords <= 1e-12 * scale)
    if dup.size:
        i = int(dup[0])
        raise ValueError(
            f"points must have distinct consecutive points: points[{i}] and points[{i + 1}] "
            f"coincide ({pts[i].tolist()})"
        )
    return pts
