"""Base classes of the paths: :class:`Reference`, :class:`Path`, :class:`FromFunction`.

A path gives ``p_m(t) = [x_m, y_m]`` and its first three time derivatives; the
:class:`Reference` of the vehicle follows from them:

    ψ_m = atan2(ẏ_m, ẋ_m)     u_m = ‖ṗ_m‖     v_m = 0
    r_m = (ẋ_m ÿ_m − ẏ_m ẍ_m) / u_m²
    u̇_m = (ẋ_m ẍ_m + ẏ_m ÿ_m) / u_m
    ṙ_m = (ẋ_m y⃛_m − ẏ_m x⃛_m) / u_m² − 2 r_m u̇_m / u_m      v̇_m = 0

Every path is vectorised: ``reference(t)`` takes a float or a 1-D array of times.
The heading ``ψ_m`` is continuous in time (unwrapped), also on paths that turn
through ±π many times (a circle), so that the vehicle heading reconstructed by
:func:`sqp_tube.model.vehicle_state` does not jump.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sqp_tube import _differentiate

__all__ = ["Derivatives", "FromFunction", "MIN_SPEED", "Path", "Reference", "reference_from_derivatives"]

Derivatives = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]

#: Paths whose speed falls below this (m/s) are rejected: ψ_m and r_m are undefined.
MIN_SPEED = 1e-6
#: Finest heading-branch grid (s); a heading that still jumps on it has a cusp.
_MIN_BRANCH_DT = 1e-4


@dataclass(frozen=True, slots=True)
class Reference:
    """The reference vehicle state along a path at one time or an array of times.

    Each field is a float (scalar time) or an array of shape (n,) (n times).

    Attributes
    ----------
    x_m, y_m : position of the reference point (m).
    psi_m : reference heading ψ_m (rad), continuous (unwrapped) in time.
    u_m, v_m : reference surge and sway speed (m/s); ``v_m = 0`` by construction.
    r_m : reference yaw rate (rad/s).
    du_m, dv_m, dr_m : time derivatives u̇_m, v̇_m (= 0), ṙ_m.
    """

    x_m: np.ndarray | float
    y_m: np.ndarray | float
    psi_m: np.ndarray | float
    u_m: np.ndarray | float
    v_m: np.ndarray | float
    r_m: np.ndarray | float
    du_m: np.ndarray | float
    dv_m: np.ndarray | float
    dr_m: np.ndarray | float

    def at(self, i: int) -> Reference:
        """The scalar reference at index ``i`` of an array-valued reference.

        Parameters
        ----------
        i : int
            Index into the time array.
        """
        return Reference(*(float(np.asarray(getattr(self, f))[i]) for f in _REF_FIELDS))

    def velocity(self) -> np.ndarray:
        """``[u_m, v_m, r_m]``, shape (3,) or (3, n)."""
        return np.array([self.u_m, self.v_m, self.r_m], dtype=float)


_REF_FIELDS = ("x_m", "y_m", "psi_m", "u_m", "v_m", "r_m", "du_m", "dv_m", "dr_m")


def _as_times(t: ArrayLike, name: str = "t") -> tuple[np.ndarray, bool]:
    arr = np.asarray(t, dtype=float)
    if arr.ndim > 1:
        raise ValueError(f"{name} must be a float or a 1-D array of times, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {t!r}")
    return np.atleast_1d(arr), arr.ndim == 0


def reference_from_derivatives(
    p: np.ndarray, dp: np.ndarray, ddp: np.ndarray, dddp: np.ndarray, psi: np.ndarray | None = None
) -> Reference:
    """Build the (array-valued) reference from path derivatives of shape (2, n).

    Parameters
    ----------
    p, dp, ddp, dddp : ndarray, shape (2, n)
        ``p_m`` and its first three time derivatives at n times.
    psi : ndarray, shape (n,), optional
        Heading to use instead of ``atan2(ẏ_m, ẋ_m)`` (an unwrapped heading).

    Raises
    ------
    ValueError
        If a derivative is not finite or the path speed ``u_m`` vanishes.
    """
    for name, arr in (("p", p), ("p_dot", dp), ("p_ddot", ddp), ("p_dddot", dddp)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"path returned non-finite values for {name}")
    xd, yd = dp
    xdd, ydd = ddp
    xddd, yddd = dddp
    speed_sq = xd * xd + yd * yd
    u_m = np.sqrt(speed_sq)
    if np.any(u_m < MIN_SPEED):
        raise ValueError(
            f"path speed vanishes (u_m = {float(np.min(u_m)):.3g} m/s < {MIN_SPEED}): "
            "heading and yaw rate of the reference are undefined there"
        )
    r_m = (xd * ydd - yd * xdd) / speed_sq
    du_m = (xd * xdd + yd * ydd) / u_m
    dr_m = (xd * yddd - yd * xddd) / speed_sq - 2.0 * r_m * du_m / u_m
    if psi is None:
        psi = np.arctan2(yd, xd)
    zeros = np.zeros_like(u_m)
    return Reference(p[0], p[1], psi, u_m, zeros, r_m, du_m, zeros.copy(), dr_m)


def _squeeze(ref: Reference) -> Reference:
    return Reference(*(float(getattr(ref, f)[0]) for f in _REF_FIELDS))


class Path(ABC):
    """A planar path ``p_m(t)``, at least three times differentiable in time.

    Subclasses implement :meth:`derivatives`. The base class derives the
    :class:`Reference` and keeps the heading continuous: ``atan2`` gives ψ_m
    only modulo 2π, so the branch is chosen from an unwrapped heading table
    (built once per time span and extended on demand), then snapped exactly
    onto the ``atan2`` value.
    """

    #: The reference is a fixed function of time (nothing in the object changes it at run
    #: time), so a controller may evaluate it ahead, many sampling instants at once
    #: (:class:`sqp_tube.steptime.ReferenceWindow`). True for the built-in analytic paths
    #: and waypoint splines; False by default, e.g. for :class:`FromFunction`, whose
    #: function may read state that changes (set it True on a path that is pure).
    precomputable: bool = False

    #: Spacing of the heading-branch table (s); subclasses with fast turns may lower it.
    _branch_dt: float = 0.02
    _branch_span: float = 200.0

    def __init__(self) -> None:
        self._branch_t0 = 0.0
        self._branch_times: np.ndarray | None = None
        self._branch_psi: np.ndarray | None = None

    @abstractmethod
    def derivatives(self, t: np.ndarray) -> Derivatives:
        """``p, ṗ, p̈, p⃛`` at times ``t`` (shape (n,)), each of shape (2, n).

        Parameters
        ----------
        t : ndarray, shape (n,)
            Times (s).
        """

    # -- heading branch ---------------------------------------------------------------
    def _heading_table(self, t_lo: float, t_hi: float) -> None:
        lo = min(t_lo, 0.0)
        hi = max(t_hi, self._branch_span)
        table = self._branch_times
        if table is not None and lo >= table[0] and hi <= table[-1]:
            return
        if self._branch_times is not None:
            lo = min(lo, self._branch_times[0])
            hi = max(hi, 2.0 * self._branch_times[-1] - self._branch_times[0])
        times, dp = self._branch_samples(lo, hi)
        bad = ~np.all(np.isfinite(dp), axis=0)
        if np.any(bad) and hi > t_hi:  # the path may be defined only as far as asked: try that
            times, dp = self._branch_samples(lo, t_hi, strict=True)
            hi = t_hi
            bad = ~np.all(np.isfinite(dp), axis=0)
        if np.any(bad):  # a NaN would poison the unwrapped heading at every later time
            raise ValueError(
                f"path returned non-finite velocity at t = {times[np.argmax(bad)]:.3f} s "
                f"(heading table over [{lo:.1f}, {hi:.1f}] s)"
            )
        raw = np.arctan2(dp[1], dp[0])
        steps = np.abs(np.diff(np.unwrap(raw)))
        if steps.size and np.max(steps) > math.pi / 4:
            # The path turns too fast for this grid: refine once by the needed factor.
            new_dt = self._branch_dt / math.ceil(np.max(steps) / (math.pi / 8))
            if new_dt < _MIN_BRANCH_DT:
                # A heading jump that no grid resolves: the speed vanishes (a reversal
                # or cusp), where refining would never terminate.
                i = int(np.argmax(steps))
                raise ValueError(
                    f"path heading jumps by {steps[i]:.3g} rad near t = {times[i]:.6g} s: "
                    "its speed vanishes there (reversal or cusp), so ψ_m is undefined"
                )
            self._branch_dt = new_dt
            self._branch_times = None
            self._heading_table(t_lo, t_hi)
            return
        psi = np.unwrap(raw)
        # Anchor the branch so that ψ_m(0) = atan2 value at t = 0.
        i0 = int(np.argmin(np.abs(times)))
        psi -= 2.0 * math.pi * round((psi[i0] - raw[i0]) / (2.0 * math.pi))
        self._branch_times, self._branch_psi = times, psi

    def _branch_samples(self, lo: float, hi: float, strict: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Times of the heading table over ``[lo, hi]`` and ``ṗ_m`` there; unless ``strict``,
        a path that raises a ValueError over the span gives NaN (the caller then tries the
        span it was asked for)."""
        n = int(math.ceil((hi - lo) / self._branch_dt)) + 1
        times = np.linspace(lo, hi, n)
        try:
            _, dp, _, _ = self.derivatives(times)
        except ValueError:
            if strict:
                raise
            return times, np.full((2, n), np.nan)
        return times, np.asarray(dp, dtype=float)

    def heading(self, t: np.ndarray, raw: np.ndarray) -> np.ndarray:
        """Continuous heading at times ``t`` given its wrapped value ``raw``.

        Parameters
        ----------
        t : ndarray, shape (n,)
            Times (s).
        raw : ndarray, shape (n,)
            ``atan2(ẏ_m, ẋ_m)`` at ``t``, in (−π, π].
        """
        self._heading_table(float(np.min(t)), float(np.max(t)))
        approx = np.interp(t, self._branch_times, self._branch_psi)
        return raw + 2.0 * math.pi * np.round((approx - raw) / (2.0 * math.pi))

    # -- public -------------------------------------------------------------------------
    def reference(self, t: ArrayLike) -> Reference:
        """The reference at time(s) ``t``.

        Parameters
        ----------
        t : float or array_like, shape (n,)
            Time(s) in seconds.

        Returns
        -------
        Reference
            Float fields for a scalar ``t``, arrays of shape (n,) otherwise.

        Raises
        ------
        ValueError
            If ``t`` is not finite, the path returns non-finite values, or its
            speed vanishes.
        """
        times, scalar = _as_times(t)
        p, dp, ddp, dddp = self._checked_derivatives(times)
        psi = self.heading(times, np.arctan2(dp[1], dp[0]))
        ref = reference_from_derivatives(p, dp, ddp, dddp, psi)
        return _squeeze(ref) if scalar else ref

    def _checked_derivatives(self, times: np.ndarray) -> Derivatives:
        out = self.derivatives(times)
        if not isinstance(out, tuple | list) or len(out) != 4:
            raise ValueError("path derivatives must be a tuple (p, p_dot, p_ddot, p_dddot)")
        n = times.shape[0]
        arrs = []
        for name, a in zip(("p", "p_dot", "p_ddot", "p_dddot"), out, strict=True):
            a = np.asarray(a, dtype=float)
            if a.shape == (2,) and n == 1:
                a = a.reshape(2, 1)
            if a.shape != (2, n):
                raise ValueError(f"path returned {name} of shape {a.shape}, expected (2, {n})")
            arrs.append(a)
        return arrs[0], arrs[1], arrs[2], arrs[3]

    def position(self, t: ArrayLike) -> np.ndarray:
        """``p_m(t)``, shape (2,) or (2, n).

        Parameters
        ----------
        t : float or array_like, shape (n,)
            Time(s) (s).
        """
        times, scalar = _as_times(t)
        p = self._checked_derivatives(times)[0]
        return p[:, 0] if scalar else p


class FromFunction(Path):
    """A user path from ``fn(t) -> p`` (position only) or ``fn(t) -> (p, ṗ, p̈, p⃛)``.

    Hand-given derivatives win when ``fn`` returns all four; from the position
    alone the derivatives are computed by :mod:`sqp_tube._differentiate`:
    ``method="complex"`` (Cauchy's formula on a complex circle, for analytic
    ``fn`` that accept complex arrays: relative errors ≤ 1e-11 on the paper's
    paths) or ``"finite-difference"`` (a 7-point central stencil: ≤ 1e-10 on ṗ,
    1e-8 on p̈, 2e-6 on p⃛).

    Parameters
    ----------
    fn : callable
        Called with a float or with an array of shape (n,); returns an array of
        shape (2,) / (2, n), or four of them. If ``fn`` does not accept arrays
        it is called once per time (slower).
    name : str, optional
        Label used in reports.
    method : {"auto", "complex", "finite-difference"}, optional
        How to differentiate a position-only ``fn``; ``"auto"`` takes
        ``"complex"`` if ``fn`` returns complex values for complex times, else
        ``"finite-difference"``. Ignored when ``fn`` gives the derivatives.
    step : float, optional
        Step h (s) of the finite-difference stencil.
    radius : float, optional
        Radius r (s) of the circle of the complex scheme.

    Attributes
    ----------
    method : str
        ``"given"``, ``"complex"`` or ``"finite-difference"``: what is in use.

    Examples
    --------
    >>> import numpy as np
    >>> spiral = FromFunction(lambda t: np.array([t, 0.1 * t**2]))
    >>> spiral.method, round(spiral.reference(1.0).u_m, 12)
    ('complex', 1.019803902719)
    >>> given = FromFunction(lambda t: (np.array([t, 0.1 * t**2]), np.array([1.0, 0.2 * t]),
    ...                                 np.array([0.0, 0.2]), np.array([0.0, 0.0])))
    >>> given.method
    'given'
    """

    def __init__(
        self,
        fn: Callable[[np.ndarray | float], ArrayLike | Sequence[ArrayLike]],
        name: str = "custom",
        *,
        method: str = "auto",
        step: float = 1e-2,
        radius: float = 0.5,
    ):
        if not callable(fn):
            raise TypeError(f"fn must be callable, got {type(fn).__name__}")
        if method not in ("auto", *_differentiate.METHODS):
            raise ValueError(f"method must be 'auto', 'complex' or 'finite-difference', got {method!r}")
        super().__init__()
        self._fn = fn
        self.name = name
        self._vectorised = False  # fn takes an array of times (decided below: _probe_arrays)
        self._step, self._radius = _positive("step", step), _positive("radius", radius)
        first = fn(0.0)
        if isinstance(first, tuple | list) and len(first) == 4:
            self.method = "given"
            self._vectorised = self._probe_arrays(given=True)
        else:
            if np.shape(first) != (2,):
                raise ValueError(f"fn(0.0) must return a position of shape (2,) or four arrays, got {first!r}")
            self._vectorised = self._probe_arrays(given=False)
            ok = _differentiate.accepts_complex(self._position, radius=self._radius)
            if method == "complex" and not ok:
                raise ValueError("method='complex' needs fn to take complex times; use 'finite-difference'")
            self.method = method if method != "auto" else ("complex" if ok else "finite-difference")

    def _probe_arrays(self, given: bool) -> bool:
        """Whether ``fn`` takes an array of times: ``fn([0, 0])`` (``fn(0.0)`` worked) gives
        a position of shape (2, 2), or (``given``) four such arrays, the derivatives too.
        Decided once, at construction: learnt from the first array call instead, a first
        call with a time that ``fn`` refuses made every later call one per time."""
        try:
            if given:
                self._call(np.zeros(2), 2)
                return True
            return np.shape(np.asarray(self._fn(np.zeros(2)))) == (2, 2)
        except (TypeError, ValueError, IndexError):
            return False

    def _position(self, t: np.ndarray) -> np.ndarray:
        """``fn`` at an array of times, shape (2, n): one call if ``fn`` takes arrays
        (:meth:`_probe_arrays`, at construction), else one call per time.

        A ValueError or IndexError that ``fn`` raises for an array of times it takes is its
        own (a time past the end of a mission's path, say) and is passed on, not retried
        time by time: retrying made the path check of a 25 s path over 60 s call ``fn``
        2.5 million times (40 s). A TypeError (e.g. complex times that ``fn`` takes only one
        at a time) and a result of another shape are retried per time."""
        if self._vectorised:
            try:
                out = np.asarray(self._fn(t))
            except TypeError:
                pass
            else:
                if out.shape == (2, t.size):
                    return out
        return np.stack([np.asarray(self._fn(ti)) for ti in t], axis=1)

    def derivatives(self, t: np.ndarray) -> Derivatives:
        if self.method != "given":
            return _differentiate.position_derivatives(
                self._position, t, self.method, radius=self._radius, step=self._step
            )
        n = t.shape[0]
        if n == 1:
            return self._call(float(t[0]), 1)
        if self._vectorised:  # (an error it raises for these times is its own: passed on)
            return self._call(t, n)
        cols = [self._call(float(ti), 1) for ti in t]
        return tuple(np.concatenate([c[i] for c in cols], axis=1) for i in range(4))  # type: ignore[return-value]

    def _call(self, t: np.ndarray | float, n: int) -> Derivatives:
        out = self._fn(t)
        if not isinstance(out, tuple | list) or len(out) != 4:
            raise ValueError("fn(t) must return a tuple (p, p_dot, p_ddot, p_dddot)")
        arrs = []
        for name, a in zip(("p", "p_dot", "p_ddot", "p_dddot"), out, strict=True):
            a = np.asarray(a, dtype=float)
            if n == 1 and a.shape == (2,):
                a = a.reshape(2, 1)
            if a.shape != (2, n):
                raise ValueError(
                    f"fn(t) returned {name} of shape {a.shape}, expected (2,) or (2, n)"
                )
            arrs.append(a)
        return arrs[0], arrs[1], arrs[2], arrs[3]


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be positive and finite, got {value}")
    return value


def _finite_vec(name: str, value: ArrayLike, size: int = 2) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite array of shape ({size},), got {value!r}")
    return arr
