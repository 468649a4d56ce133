"""Contraction-based tightening (Köhler, Müller, Allgöwer, ACC 2018) for the error dynamics.

With a metric ``P = TᵀT`` in which the discrete prediction under the local law
``V = K Z``, ``Z⁺ = Φ(Z, K Z)``, contracts at a rate ``ρ < 1`` over the region,
``‖T (∂Φ/∂Z + ∂Φ/∂V K) T⁻¹‖₂ ≤ ρ``, and a one-step disturbance effect ``w̄`` (the
distance, in the metric, between the disturbed and the undisturbed step from the
same state with the same held input), the prediction error of the candidate
input ``U_k + K (x_k − X_k)`` obeys ``‖e_{k+1}‖_P ≤ ρ ‖e_k‖_P + w̄``, so that

    μ_k = c w̄ (1 − ρ^k) / (1 − ρ)       (c = ‖L_Q̄ T⁻¹‖₂: from the metric to the Q̄-norm)

stays below ``c w̄ / (1 − ρ)`` for every horizon.

How each number is obtained:

* ``T`` — per error channel (x, y, ψ with their velocities) a 2×2 block; the blocks
  are chosen (Nelder–Mead) to minimise the certified bound of the logarithmic norm
  ``λ_max(sym(T (A + B K) T⁻¹))`` of the continuous closed loop over the region
  (:func:`~sqp_tube.tube.bounds.sup_over_region`, a bound by convexity); the
  negative of that bound, ``λ``, is reported: ``λ > 0`` certifies that the
  continuous error dynamics under the continuous law ``V = K Z`` contract at rate
  ``e^{−λ t}``. The search's result is kept on disk, keyed by all it depends on,
  and taken up by later processes; ``λ`` is bounded again from it every time
  (:func:`_metric_cached`).
* ``ρ`` — of the *discrete* map with V held (RK4 with its exact sensitivities,
  :func:`sqp_tube.discretization.rk4_error_input`): the largest
  ``‖T (Ad + Bd K) T⁻¹‖₂`` over ``samples`` error states (half uniform in the
  ball, half on its surface) at random stage times of the run. This is verified
  by sampling, not certified.
* ``w̄`` — certified by Grönwall in the metric: ``w̄ = ‖T B M⁻¹ ω‖_max (e^{L_P δ} − 1)/L_P``
  with ``L_P`` the certified bound of ``‖T A T⁻¹‖₂`` over the region.

Assumptions (beyond the paper): the real state and the prediction stay in the
region; the tightening bounds the candidate (feedback-corrected) prediction of
the recursive-feasibility argument, not the open-loop prediction of the applied
``U_k``; the thrust-hold prediction is not covered (its Jacobian adds
``−B M⁻¹ ∂F0/∂Z``, whose damping terms would need their own metric).
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path as FilePath

import numpy as np
import scipy
from scipy.optimize import minimize

from sqp_tube.discretization import rk4_error_input
from sqp_tube.model import ERROR_INPUT_MATRIX
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.tube import bounds as _bounds
from sqp_tube.tube.bounds import affine_parts, log_norm, norm_factor, spectral_norm, sup_over_region
from sqp_tube.tube.constants import disturbance_effect
from sqp_tube.tube.region import Region

__all__ = ["Contraction", "contraction_design", "contraction_metric"]

#: Sphere grid of the metric search (coarse: the final λ is re-bounded on a fine grid).
_SEARCH_GRID = 12


@dataclass(frozen=True)
class Contraction:
    """The contraction certificate of the error dynamics under the local law.

    Attributes
    ----------
    metric : ndarray (6, 6)
        ``T`` with ``P = TᵀT``.
    log_norm_rate : float
        ``λ``: certified continuous contraction rate (``> 0`` contracts).
    rate : float
        ``ρ``: sampled discrete contraction rate of one interval.
    step_disturbance : float
        ``w̄``: one-step disturbance effect in the metric (certified).
    to_qbar : float
        ``c = ‖L_Q̄ T⁻¹‖₂``.
    samples : int
        Number of samples behind ``ρ``.
    """

    metric: np.ndarray
    log_norm_rate: float
    rate: float
    step_disturbance: float
    to_qbar: float
    samples: int

    @property
    def contracts(self) -> bool:
        """``ρ < 1``."""
        return self.rate < 1.0

    @property
    def step_disturbance_qbar(self) -> float:
        """``c w̄``: the factor of ``μ_k = c w̄ (1 − ρ^k)/(1 − ρ)`` in the Q̄-norm."""
        return self.to_qbar * self.step_disturbance

    def tightening(self, n: int) -> np.ndarray:
        """``μ_k``, ``k = 0 … n`` (``inf`` beyond k = 0 if ``ρ ≥ 1``)."""
        k = np.arange(n + 1, dtype=float)
        if not self.contracts:
            return np.where(k == 0, 0.0, math.inf)
        return self.step_disturbance_qbar * (1.0 - self.rate**k) / (1.0 - self.rate)


def _metric_of(theta: np.ndarray) -> np.ndarray:
    """``T`` from the parameters of the per-channel 2×2 blocks (x and y share theirs)."""
    P = np.zeros((6, 6))
    blocks = ((theta[0], theta[1]), (theta[0], theta[1]), (theta[2], theta[3]))
    for i, (off, log_vel) in enumerate(blocks):
        P[i, i], P[i, i + 3] = 1.0, off
        P[i + 3, i], P[i + 3, i + 3] = off, off * off + math.exp(log_vel)  # positive definite
    return np.linalg.cholesky(P).T


#: The metric search's starting points and Nelder–Mead options.
_STARTS = ((-0.5, 0.7, -0.5, 0.7), (0.0, 0.7, -1.0, 1.5))
_SEARCH_OPTIONS = {"maxiter": 600, "xatol": 1e-4, "fatol": 1e-6}


def _search_key(gain: bytes, qbar: bytes, radius: float, r_m: tuple[float, float]) -> str:
    """What the metric search's result depends on, hashed: its inputs, its settings, the
    source of this module and of :mod:`sqp_tube.tube.bounds`, and numpy's and scipy's versions."""
    h = hashlib.sha256()
    for part in (gain, qbar, repr((radius, r_m, _SEARCH_GRID, _STARTS, sorted(_SEARCH_OPTIONS.items()))).encode(),
                 np.__version__.encode(), scipy.__version__.encode(),
                 FilePath(__file__).read_bytes(), FilePath(_bounds.__file__).read_bytes()):  # fmt: skip
        h.update(hashlib.sha256(part).digest())
    return h.hexdigest()[:32]


def _cache_file(key: str) -> FilePath:
    """Where the search result of ``key`` is kept: beside numba's cache of the kernels, in
    this package's ``__pycache__``."""
    return FilePath(__file__).with_name("__pycache__") / f"contraction-metric-{key}.npy"


def _load_search(key: str) -> np.ndarray | None:
    """The metric parameters a search with ``key`` found before, or None (none kept, not
    readable, or not 4 finite numbers)."""
    try:
        theta = np.load(_cache_file(key), allow_pickle=False)
    except (OSError, ValueError):
        return None
    if theta.shape != (4,) or theta.dtype != np.float64 or not np.all(np.isfinite(theta)):
        return None
    return theta


def _keep_search(key: str, theta: np.ndarray) -> None:
    """Keep a search's result (written whole or not at all; nothing if the folder is not
    writable, e.g. an installed package's)."""
    path = _cache_file(key)
    tmp: FilePath | None = None
    try:
        path.parent.mkdir(exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".npy", delete=False) as fh:
            tmp = FilePath(fh.name)
            np.save(fh, np.asarray(theta, dtype=np.float64))
        os.replace(tmp, path)
    except OSError:
        if tmp is not None:  # (written in part, or not moved)
            tmp.unlink(missing_ok=True)


@functools.lru_cache(maxsize=32)
def _metric_cached(gain: bytes, qbar: bytes, radius: float, r_m: tuple[float, float]) -> tuple[bytes, float]:
    """The searched metric and its certified rate (:func:`contraction_metric`).

    The search (about 2 200 bound evaluations, ~10 s) is kept on disk beside numba's cache
    (:func:`_cache_file`), keyed by everything it depends on (:func:`_search_key`): another
    process with the same inputs, code and libraries takes its result up. What is kept is
    only where the search ended (the four parameters of ``T``): the certified rate ``λ`` is
    bounded again on the fine grid from them every time."""
    K = np.frombuffer(gain).reshape(3, 6)
    Qbar = np.frombuffer(qbar).reshape(6, 6)
    region = Region(radius, r_m, 0.0, 0.0, (0.0, 1.0))
    a0, parts = affine_parts()
    base = a0 + ERROR_INPUT_MATRIX @ K

    def bound(theta: np.ndarray, grid: int) -> float:
        return sup_over_region(log_norm, base, parts, _metric_of(theta), Qbar, region, grid)

    key = _search_key(gain, qbar, radius, r_m)
    theta = _load_search(key)
    if theta is None:
        best = min(
            (minimize(bound, np.array(x0), args=(_SEARCH_GRID,), method="Nelder-Mead", options=_SEARCH_OPTIONS)
             for x0 in _STARTS),
            key=lambda r: r.fun,
        )  # fmt: skip
        theta = np.asarray(best.x, dtype=np.float64)
        _keep_search(key, theta)
    T = _metric_of(theta)
    return T.tobytes(), -bound(theta, 40)


def contraction_metric(local_gain: np.ndarray, Qbar: np.ndarray, region: Region) -> tuple[np.ndarray, float]:
    """``(T, λ)``: the searched metric and its certified continuous contraction rate."""
    K = np.ascontiguousarray(local_gain, dtype=float)
    Q = np.ascontiguousarray(Qbar, dtype=float)
    t_bytes, lam = _metric_cached(K.tobytes(), Q.tobytes(), float(region.radius), tuple(map(float, region.r_m)))
    return np.frombuffer(t_bytes).reshape(6, 6).copy(), lam


def _sampled_rate(T: np.ndarray, K: np.ndarray, Qbar: np.ndarray, path: Path, region: Region,
                  dt: float, samples: int, rng: np.random.Generator) -> float:
    """Largest ``‖T (Ad + Bd K) T⁻¹‖₂`` over sampled states and stage times of the run."""
    L = norm_factor(Qbar)
    t_inv = np.linalg.inv(T)
    t0, t1 = region.t_range
    n = max(int((t1 - t0) / dt) - 1, 1)
    worst = 0.0
    done = 0
    while done < samples:
        start = t0 + rng.uniform(0.0, dt)
        r_half = np.asarray(path.reference(start + 0.5 * dt * np.arange(2 * n + 1)).r_m, float)
        d = rng.standard_normal((n, 6))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        scale = np.where(rng.random(n) < 0.5, 1.0, rng.random(n) ** (1.0 / 6.0))
        Z = np.linalg.solve(L, (region.radius * scale[:, None] * d).T).T
        _, Ad, Bd = rk4_error_input(Z, Z @ K.T, r_half, dt)
        worst = max(worst, float(np.max(spectral_norm(T @ (Ad + Bd @ K) @ t_inv))))
        done += n
    return worst


def contraction_design(params: AUVParams, local_gain: np.ndarray, Qbar: np.ndarray, omega_bar: np.ndarray,
                       path: Path, region: Region, dt: float, samples: int = 20_000,
                       seed: int = 0) -> Contraction:
    """The :class:`Contraction` of the error-input prediction under ``V = K Z`` over ``region``."""
    K = np.asarray(local_gain, float)
    T, lam = contraction_metric(K, Qbar, region)
    rho = _sampled_rate(T, K, Qbar, path, region, dt, samples, np.random.default_rng(seed))
    a0, parts = affine_parts()
    lip = sup_over_region(spectral_norm, a0, parts, T, Qbar, region)
    w = disturbance_effect(params, T, omega_bar)
    w_step = w * math.expm1(lip * dt) / lip if lip > 0.0 else w * dt
    c = float(np.linalg.norm(norm_factor(Qbar) @ np.linalg.inv(T), 2))
    return Contraction(T, lam, rho, w_step, c, samples)
