"""Additive disturbances ``ω(t, x)`` acting on the vehicle (design §6, paper §V-B).

A disturbance is called as ``ω = d(t, x)`` with the time ``t`` (s) and the vehicle
state ``x = [x, y, ψ, u, v, r]``; it returns ``[ω_u, ω_v, ω_r]`` in force units
(N, N, N m), added to the thrust in :func:`sqp_tube.model.vehicle_rhs`. Each
carries a declared per-axis bound ``ω̄`` (``bound``), which the tube MPC uses for
its tightening ``μ_k``. The plant calls a disturbance once per RK4 stage, so
calls are scalar (one time, one state) and kept cheap.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "Disturbance",
    "Omega1",
    "Omega2",
    "Constant",
    "BoundedRandom",
    "FromCallable",
    "Scaled",
    "Sum",
]


def _check_bound(bound: ArrayLike, name: str) -> np.ndarray:
    try:
        arr = np.array(bound, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"disturbance {name!r}: bound must be numeric, got {bound!r}") from exc
    if arr.shape != (3,):
        raise ValueError(f"disturbance {name!r}: bound must have shape (3,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise ValueError(f"disturbance {name!r}: bound must be finite and non-negative, got {arr}")
    arr.setflags(write=False)
    return arr


class Disturbance(ABC):
    """Base class: ``__call__(t, x) -> ω`` (shape (3,), N, N, N m) and a declared bound.

    Parameters
    ----------
    bound : array_like, shape (3,)
        Declared per-axis bound ``ω̄`` (finite, non-negative), force units.
    name : str
        Label used in error messages and reports.

    Attributes
    ----------
    bound : ndarray, shape (3,)
        The declared bound ``ω̄`` (read-only); what a controller is told.
    name : str
    """

    def __init__(self, bound: ArrayLike, name: str):
        self.name = str(name)
        self.bound = _check_bound(bound, self.name)

    @abstractmethod
    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """Disturbance ``[ω_u, ω_v, ω_r]`` at time ``t`` and vehicle state ``x`` (6,)."""

    @property
    def declared_bound(self) -> np.ndarray:
        """The declared bound ``ω̄`` (same as :attr:`bound`)."""
        return self.bound

    def __add__(self, other: Disturbance) -> Sum:
        if not isinstance(other, Disturbance):
            return NotImplemented
        return Sum(self, other)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, bound={self.bound.tolist()})"


class Omega1(Disturbance):
    """The paper's time-varying disturbance ω1 (design §6; paired with α = 0.95)::

        ω1(t) = [90 cos(0.15t) sin(0.1t), 250 sin(0.15t) cos(0.1t), 10 cos(0.1t)]

    Parameters
    ----------
    bound : array_like, shape (3,), optional
        Declared bound; default ``ω̄1 = [90, 250, 10]`` (its exact supremum).
    """

    def __init__(self, bound: ArrayLike | None = None):
        super().__init__((90.0, 250.0, 10.0) if bound is None else bound, "omega1")

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        a, b = 0.15 * t, 0.1 * t
        cb = math.cos(b)
        return np.array([90.0 * math.cos(a) * math.sin(b), 250.0 * math.sin(a) * cb, 10.0 * cb])


class Omega2(Disturbance):
    """The paper's state-dependent disturbance ω2 (design §6; paired with α = 0.8)::

        ω2(t, x) = [−80 v² + 180 cos(0.15t) sin(0.1t),
                    −300 u r + 500 sin(0.15t) cos(0.1t),
                     10 u r + 5 v³ + 20 cos(0.1t)]

    Parameters
    ----------
    bound : array_like, shape (3,), optional
        Declared bound; default ``ω̄2 = [180, 700, 40]``, which covers what ω2
        reaches along the paper's scenario (about [164, 644, 39]); it is not a
        bound over all states (ω2 grows with the speeds).
    """

    def __init__(self, bound: ArrayLike | None = None):
        super().__init__((180.0, 700.0, 40.0) if bound is None else bound, "omega2")

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        u, v, r = float(x[3]), float(x[4]), float(x[5])
        a, b = 0.15 * t, 0.1 * t
        cb = math.cos(b)
        return np.array(
            [
                -80.0 * v * v + 180.0 * math.cos(a) * math.sin(b),
                -300.0 * u * r + 500.0 * math.sin(a) * cb,
                10.0 * u * r + 5.0 * v**3 + 20.0 * cb,
            ]
        )


class Constant(Disturbance):
    """A constant disturbance ``ω = w`` (e.g. a steady current's force).

    Parameters
    ----------
    w : array_like, shape (3,)
        The force (N, N, N m), finite.
    bound : array_like, shape (3,), optional
        Declared bound, at least ``|w|`` per axis; default ``|w|``. (To test a
        disturbance beyond its declared bound use :class:`Scaled`.)
    name : str, optional
        Label used in reports.
    """

    def __init__(self, w: ArrayLike, bound: ArrayLike | None = None, name: str = "constant"):
        w_arr = np.array(w, dtype=float)
        if w_arr.shape != (3,) or not np.all(np.isfinite(w_arr)):
            raise ValueError(
                f"disturbance {name!r}: w must be a finite array of shape (3,), got {w!r}"
            )
        super().__init__(np.abs(w_arr) if bound is None else bound, name)
        if np.any(np.abs(w_arr) > self.bound):
            raise ValueError(
                f"disturbance {name!r}: bound {self.bound.tolist()} is below |w| = "
                f"{np.abs(w_arr).tolist()} (use Scaled to exceed a declared bound on purpose)"
            )
        self.w = w_arr
        self.w.setflags(write=False)

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return self.w.copy()


class BoundedRandom(Disturbance):
    """A smooth seeded random disturbance that never exceeds its bound.

    Per axis ``i``: ``ω_i(t) = Σ_j a_ij sin(f_ij t + φ_ij)``, ``j < n_modes``, with
    frequencies ``f_ij`` uniform in ``(0, bandwidth]`` rad/s, phases uniform in
    ``[0, 2π)`` and amplitudes ``a_ij > 0`` of random shares with
    ``Σ_j a_ij = (1 − 1e-12) bound_i``. Hence ``|ω_i(t)| ≤ bound_i`` for all ``t``
    (the 1e-12 margin absorbs rounding) and ``|ω̇_i| ≤ bandwidth · bound_i``.
    It does not depend on the state.

    Parameters
    ----------
    bound : array_like, shape (3,)
        Declared bound ``ω̄`` (finite, non-negative).
    seed : int, optional
        Seed of ``numpy.random.default_rng``: same seed, same signal.
    bandwidth : float
        Highest frequency (rad/s), positive.
    n_modes : int
        Sinusoids per axis, ≥ 1.
    name : str
    """

    def __init__(
        self,
        bound: ArrayLike,
        seed: int | None = 0,
        bandwidth: float = 0.5,
        n_modes: int = 8,
        name: str = "bounded_random",
    ):
        super().__init__(bound, name)
        bandwidth = float(bandwidth)
        if not math.isfinite(bandwidth) or bandwidth <= 0.0:
            raise ValueError(f"disturbance {name!r}: bandwidth must be positive, got {bandwidth}")
        if isinstance(n_modes, bool) or not isinstance(n_modes, int | np.integer) or n_modes < 1:
            raise ValueError(
                f"disturbance {name!r}: n_modes must be an integer >= 1, got {n_modes!r}"
            )
        rng = np.random.default_rng(seed)
        shape = (3, int(n_modes))
        self.seed, self.bandwidth = seed, bandwidth
        self.frequencies = bandwidth * (1.0 - rng.random(shape))  # in (0, bandwidth]
        self.phases = rng.uniform(0.0, 2.0 * math.pi, shape)
        shares = rng.uniform(0.5, 1.5, shape)
        shares /= shares.sum(axis=1, keepdims=True)
        self.amplitudes = (1.0 - 1e-12) * self.bound[:, None] * shares
        for arr in (self.frequencies, self.phases, self.amplitudes):
            arr.setflags(write=False)

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return (self.amplitudes * np.sin(self.frequencies * t + self.phases)).sum(axis=1)


class FromCallable(Disturbance):
    """A user disturbance ``fn(t, x) -> ω`` with a declared bound.

    Every return value is checked (shape (3,), finite), else ``ValueError``
    naming the disturbance. The bound is taken as declared, not verified.

    Parameters
    ----------
    fn : callable
        ``fn(t: float, x: ndarray (6,)) -> array_like (3,)``, force units.
    bound : array_like, shape (3,)
    name : str
    """

    def __init__(
        self,
        fn: Callable[[float, np.ndarray], ArrayLike],
        bound: ArrayLike,
        name: str = "custom",
    ):
        if not callable(fn):
            raise TypeError(f"disturbance {name!r}: fn must be callable, got {type(fn).__name__}")
        super().__init__(bound, name)
        self.fn = fn

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        out = self.fn(t, x)
        try:
            w = np.array(out, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"disturbance {self.name!r} returned a non-numeric value {out!r}"
            ) from exc
        if w.shape != (3,):
            raise ValueError(f"disturbance {self.name!r} returned shape {w.shape}, expected (3,)")
        if not np.all(np.isfinite(w)):
            raise ValueError(f"disturbance {self.name!r} returned non-finite values {w} at t = {t}")
        return w


class Scaled(Disturbance):
    """``factor × inner`` that keeps the inner *declared* bound: for testing a
    disturbance beyond what the controller was told (e.g. ``Scaled(Omega2(), 2)``).

    Parameters
    ----------
    inner : Disturbance
        The disturbance to scale.
    factor : float
        The scale factor.
    name : str, optional
        Label used in reports (default from ``inner`` and ``factor``).

    Attributes
    ----------
    bound, declared_bound : ndarray, shape (3,)
        ``inner.bound`` (what a controller is told).
    actual_bound : ndarray, shape (3,)
        ``|factor| · inner.bound``: what the signal may reach if ``inner`` keeps
        within its own bound.
    """

    def __init__(self, inner: Disturbance, factor: float, name: str | None = None):
        if not isinstance(inner, Disturbance):
            raise TypeError(f"inner must be a Disturbance, got {type(inner).__name__}")
        factor = float(factor)
        if not math.isfinite(factor):
            raise ValueError(f"disturbance Scaled: factor must be finite, got {factor}")
        super().__init__(inner.bound, name or f"{factor:g}x{inner.name}")
        self.inner, self.factor = inner, factor
        self.actual_bound = abs(factor) * inner.bound
        self.actual_bound.setflags(write=False)

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return self.factor * self.inner(t, x)


class Sum(Disturbance):
    """The sum of disturbances; its bound is the sum of their bounds (``d1 + d2``).

    Parameters
    ----------
    *terms : Disturbance
        The disturbances to add.
    name : str, optional
        Label used in reports (default from the terms).
    """

    def __init__(self, *terms: Disturbance, name: str | None = None):
        if not terms or not all(isinstance(d, Disturbance) for d in terms):
            raise TypeError("Sum takes one or more Disturbance objects")
        super().__init__(
            np.sum([d.bound for d in terms], axis=0), name or "+".join(d.name for d in terms)
        )
        self.terms = terms

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        out = self.terms[0](t, x)
        for d in self.terms[1:]:
            out = out + d(t, x)
        return out
