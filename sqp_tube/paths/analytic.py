"""The analytic paths: the paper's :class:`Sinusoid`, :class:`Circle`, :class:`Lemniscate`, :class:`Line`."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from sqp_tube.paths.base import MIN_SPEED, Derivatives, Path, _finite_vec, _positive

__all__ = ["Circle", "Lemniscate", "Line", "Sinusoid"]


class Sinusoid(Path):
    """The paper's path ``x_m = speed·t``, ``y_m = amplitude·sin(frequency·t)``.

    Defaults give the paper's ``x_m = t, y_m = sin t`` (design §11).

    Parameters
    ----------
    amplitude : float, optional
        Amplitude of ``y_m`` (m).
    frequency : float, optional
        Angular frequency (rad/s), positive.
    speed : float, optional
        ``ẋ_m`` (m/s), positive.
    """

    name = "sinusoid"
    precomputable = True

    def __init__(self, amplitude: float = 1.0, frequency: float = 1.0, speed: float = 1.0):
        super().__init__()
        self.amplitude = float(amplitude)
        if not math.isfinite(self.amplitude):
            raise ValueError(f"amplitude must be finite, got {amplitude}")
        self.frequency = _positive("frequency", frequency)
        self.speed = _positive("speed", speed)

    def derivatives(self, t: np.ndarray) -> Derivatives:
        a, w, s = self.amplitude, self.frequency, self.speed
        sn, cs = np.sin(w * t), np.cos(w * t)
        zero = np.zeros_like(t)
        return (
            np.stack([s * t, a * sn]),
            np.stack([np.full_like(t, s), a * w * cs]),
            np.stack([zero, -a * w * w * sn]),
            np.stack([zero, -a * w**3 * cs]),
        )

    def heading(self, t: np.ndarray, raw: np.ndarray) -> np.ndarray:
        return raw  # ẋ_m > 0: ψ_m ∈ (−π/2, π/2), never wraps


class Circle(Path):
    """A circle of ``radius`` about ``center``, travelled at ``speed`` (counter-clockwise
    for positive speed, clockwise for negative), starting at angle ``phase``.

    Parameters
    ----------
    radius : float, optional
        Radius (m), positive.
    speed : float, optional
        Speed along the circle (m/s), non-zero; its sign gives the direction.
    center : array_like, shape (2,), optional
        Centre (m).
    phase : float, optional
        Angle of the start point about the centre (rad).
    """

    name = "circle"
    precomputable = True

    def __init__(
        self,
        radius: float = 10.0,
        speed: float = 1.0,
        center: ArrayLike = (0.0, 0.0),
        phase: float = -math.pi / 2,
    ):
        super().__init__()
        self.radius = _positive("radius", radius)
        speed = float(speed)
        if not math.isfinite(speed) or abs(speed) < MIN_SPEED:
            raise ValueError(f"speed must be finite and non-zero, got {speed}")
        self.speed = speed
        self.center = _finite_vec("center", center)
        self.phase = float(phase)

    def derivatives(self, t: np.ndarray) -> Derivatives:
        R, w = self.radius, self.speed / self.radius
        th = self.phase + w * t
        c, s = np.cos(th), np.sin(th)
        return (
            np.stack([self.center[0] + R * c, self.center[1] + R * s]),
            np.stack([-R * w * s, R * w * c]),
            np.stack([-R * w**2 * c, -R * w**2 * s]),
            np.stack([R * w**3 * s, -R * w**3 * c]),
        )

    def heading(self, t: np.ndarray, raw: np.ndarray) -> np.ndarray:
        w = self.speed / self.radius
        psi0 = self.phase + math.copysign(math.pi / 2, w)
        exact = psi0 + w * t  # closed form, continuous
        return raw + 2.0 * math.pi * np.round((exact - raw) / (2.0 * math.pi))


class Lemniscate(Path):
    """A figure eight (lemniscate of Gerono): ``x = a sin(ωt)``, ``y = (a/2) sin(2ωt)``
    about ``center``, with ``ω = frequency``. Its speed never vanishes.

    Parameters
    ----------
    size : float, optional
        ``a`` (m), positive.
    frequency : float, optional
        ω (rad/s), positive.
    center : array_like, shape (2,), optional
        Centre (m).
    """

    name = "lemniscate"
    precomputable = True

    def __init__(self, size: float = 10.0, frequency: float = 0.1, center: ArrayLike = (0.0, 0.0)):
        super().__init__()
        self.size = _positive("size", size)
        self.frequency = _positive("frequency", frequency)
        self.center = _finite_vec("center", center)

    def derivatives(self, t: np.ndarray) -> Derivatives:
        a, w = self.size, self.frequency
        s1, c1 = np.sin(w * t), np.cos(w * t)
        s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
        h = a / 2.0
        return (
            np.stack([self.center[0] + a * s1, self.center[1] + h * s2]),
            np.stack([a * w * c1, 2 * h * w * c2]),
            np.stack([-a * w**2 * s1, -4 * h * w**2 * s2]),
            np.stack([-a * w**3 * c1, -8 * h * w**3 * c2]),
        )


class Line(Path):
    """A straight line from ``start`` along ``heading`` (rad) at ``speed``.

    Parameters
    ----------
    start : array_like, shape (2,), optional
        Position at t = 0 (m).
    heading : float, optional
        Direction (rad).
    speed : float, optional
        Speed (m/s), positive.
    """

    name = "line"
    precomputable = True

    def __init__(self, start: ArrayLike = (0.0, 0.0), heading: float = 0.0, speed: float = 1.0):
        super().__init__()
        self.start = _finite_vec("start", start)
        self.heading_angle = float(heading)
        if not math.isfinite(self.heading_angle):
            raise ValueError(f"heading must be finite, got {heading}")
        self.speed = _positive("speed", speed)
        self._dir = np.array([math.cos(self.heading_angle), math.sin(self.heading_angle)])

    def derivatives(self, t: np.ndarray) -> Derivatives:
        v = self.speed * self._dir[:, None]
        zero = np.zeros((2, t.shape[0]))
        return self.start[:, None] + v * t, np.repeat(v, t.shape[0], axis=1), zero, zero.copy()

    def heading(self, t: np.ndarray, raw: np.ndarray) -> np.ndarray:
        return np.full_like(t, self.heading_angle)
