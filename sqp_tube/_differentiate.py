"""Derivatives 1–3 of a user's position function ``p(t)`` (for :class:`sqp_tube.paths.FromFunction`).

Two schemes:

``"complex"`` — Cauchy's integral formula on a circle in the complex plane
(Lyness & Moler 1967; the complex step generalised to higher derivatives):
with ``z_j = t + r e^{2πij/N}``, j = 0 … N−1,

    p⁽ᵏ⁾(t) ≈ k! / (N rᵏ) · Σ_j p(z_j) e^{−2πijk/N}

(an FFT of N evaluations). No subtraction of nearby values: the error is the
aliasing of Taylor terms of order ≥ N (≈ (r/ρ)^N for a radius of analyticity ρ)
plus rounding ≈ ε·max|p|·k!/rᵏ, so 1e-12-level derivatives for the usual smooth
paths. ``p`` must be analytic near the real axis and accept complex arrays:
numpy's ``sin``, ``cos``, ``exp``, polynomials do; ``abs``, ``maximum``,
``if`` on values do not (use ``"finite-difference"`` for those).

``"finite-difference"`` — central differences on the 7-point stencil
``t + k h``, k = −3 … 3 (errors O(h⁶), O(h⁶), O(h⁴)):

    ṗ  = (−p₋₃ + 9p₋₂ − 45p₋₁ + 45p₁ − 9p₂ + p₃) / (60 h)
    p̈  = (2p₋₃ − 27p₋₂ + 270p₋₁ − 490p₀ + 270p₁ − 27p₂ + 2p₃) / (180 h²)
    p⃛  = (p₋₃ − 8p₋₂ + 13p₋₁ − 13p₁ + 8p₂ − p₃) / (8 h³)

With the default ``h = 0.01`` s rounding adds ≈ 5ε·|p|/h³ ≈ 1e-9·|p| to p⃛ and
truncation ≈ 1e-8·|p⁽⁷⁾|. Measured on ``Sinusoid`` and ``Circle`` (tests): relative
errors ≤ 1e-10 on ṗ, 1e-8 on p̈ and 2e-6 on p⃛ (the circle of radius 10 m, whose p⃛ is
only 0.01 m/s³, is the worst case); the complex scheme stays ≤ 1e-11 on all three.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import numpy as np

__all__ = ["METHODS", "position_derivatives", "accepts_complex"]

#: The differentiation schemes.
METHODS = ("complex", "finite-difference")

_N = 32  # points on the circle
_FD_OFFSETS = np.arange(-3, 4)
_FD_WEIGHTS = (
    np.array([-1.0, 9.0, -45.0, 0.0, 45.0, -9.0, 1.0]) / 60.0,
    np.array([2.0, -27.0, 270.0, -490.0, 270.0, -27.0, 2.0]) / 180.0,
    np.array([1.0, -8.0, 13.0, 0.0, -13.0, 8.0, -1.0]) / 8.0,
)


def _evaluate(position: Callable, z: np.ndarray) -> np.ndarray:
    """``position`` at the flat array ``z``, shape (2, z.size)."""
    out = np.asarray(position(z))
    if out.shape != (2, z.size):
        raise ValueError(f"the position function returned shape {out.shape} for {z.size} times, expected (2, n)")
    return out


def accepts_complex(position: Callable, t0: float = 0.0, radius: float = 0.5) -> bool:
    """Whether the complex scheme applies to ``position``: it returns complex values for
    complex times without discarding imaginary parts, and at two probe times its
    ṗ and p̈ agree with the finite-difference scheme's (so that ``abs``, branches
    or a silent cast to real are caught)."""
    probe = np.array([t0, t0 + 0.37])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", np.exceptions.ComplexWarning)
            out = np.asarray(position(probe + 1j * radius))
            if not np.iscomplexobj(out) or out.shape != (2, 2) or not np.all(np.isfinite(out)):
                return False
            cs = position_derivatives(position, probe, "complex", radius=radius)
    except (TypeError, ValueError, OverflowError, np.exceptions.ComplexWarning):
        return False
    fd = position_derivatives(position, probe, "finite-difference")
    for k in (1, 2):
        scale = max(float(np.max(np.abs(fd[k]))), float(np.max(np.abs(fd[0]))) * 1e-3, 1e-12)
        if not np.all(np.isfinite(cs[k])) or np.max(np.abs(cs[k] - fd[k])) > 1e-5 * scale:
            return False
    return True


def position_derivatives(
    position: Callable, t: np.ndarray, method: str = "complex", *, radius: float = 0.5, step: float = 1e-2
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``p, ṗ, p̈, p⃛`` of ``position`` at times ``t`` (shape (n,)), each (2, n).

    Parameters
    ----------
    position : callable
        ``position(t)`` for an array ``t`` of shape (m,) returns shape (2, m).
    t : ndarray, shape (n,)
        Real times.
    method : {"complex", "finite-difference"}
        The scheme (module docstring).
    radius : float, optional
        Radius r (s) of the circle of the complex scheme.
    step : float, optional
        Step h (s) of the finite-difference stencil.

    Returns
    -------
    tuple of four ndarrays, each shape (2, n)
    """
    t = np.asarray(t, dtype=float)
    n = t.shape[0]
    if method == "complex":
        roots = np.exp(2j * np.pi * np.arange(_N) / _N)
        z = (t[:, None] + radius * roots[None, :]).ravel()
        values = _evaluate(position, z).reshape(2, n, _N)
        coeffs = np.fft.fft(values, axis=-1) / _N  # c_k = p⁽ᵏ⁾ rᵏ / k!
        p = np.asarray(position(t), dtype=float)
        derivs = [math.factorial(k) * coeffs[..., k].real / radius**k for k in (1, 2, 3)]
        return p.reshape(2, n), derivs[0], derivs[1], derivs[2]
    if method == "finite-difference":
        z = (t[:, None] + step * _FD_OFFSETS[None, :]).ravel()
        values = _evaluate(position, z).astype(float).reshape(2, n, _FD_OFFSETS.size)
        d1, d2, d3 = (values @ w / step**k for k, w in enumerate(_FD_WEIGHTS, start=1))
        return values[..., 3], d1, d2, d3
    raise ValueError(f"method must be one of {METHODS}, got {method!r}")
