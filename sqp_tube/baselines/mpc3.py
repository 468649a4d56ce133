"""MPC3 — LMPC with an extended state observer (after Gong, Yan, Zhang, Tang 2021) [25].

design §12 (a reconstruction: the source text was not available): the LMPC of
:mod:`sqp_tube.baselines.lmpc` plus a linear ESO per velocity channel
(:class:`~sqp_tube.baselines.eso.LinearESO`, ω_o = 3 rad/s by default). Its
estimate ``d̂ = M z2`` is

* held over the horizon in the prediction, ``x_{k+1} = Φ(x_k, τ_k + d̂)``;
* subtracted from the auxiliary law, ``τ_a = sat(τ_aux − d̂)``;
* part of the contraction constraint, ``V̇`` taken along the compensated dynamics
  ``M ν̇ = τ + d̂ − Cν − Dν`` (which reduces to ``σᵀ τ_0 ≤ σᵀ τ_a`` again).

The observer is updated at each measurement from the previous measurement and
the thrust applied in between, before the QP of that step.

Step record: as LMPC. The estimates are logged in :attr:`LyapunovMPCESO.estimate_log`
(``t``, ``d_hat`` (3,)); the current one is :attr:`LyapunovMPCESO.disturbance_estimate`.
"""

from __future__ import annotations

import numpy as np

from sqp_tube.baselines.base import RingLog
from sqp_tube.baselines.config import LyapunovMPCESOConfig
from sqp_tube.baselines.eso import LinearESO
from sqp_tube.baselines.lmpc import LyapunovMPC
from sqp_tube.controller import DEFAULT_BACKEND, BackendSpec
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.records import StepRecord

__all__ = ["LyapunovMPCESO"]


class LyapunovMPCESO(LyapunovMPC):
    """MPC3: LMPC with a linear extended state observer (design §12).

    Parameters
    ----------
    path : sqp_tube.paths.Path
    params : AUVParams, optional
    config : LyapunovMPCESOConfig, optional
        design §12 defaults (LMPC's, plus ω_o = 3 rad/s).
    backend : str, callable or sequence of one back-end
        As for :class:`sqp_tube.TubeMPC`.

    Attributes
    ----------
    observer : LinearESO
    estimate_log : RingLog
        ``t`` and ``d_hat`` (the estimate used at that step) per step.
    """

    name = "mpc3"
    config_type = LyapunovMPCESOConfig

    def __init__(
        self,
        path: Path,
        params: AUVParams | None = None,
        config: LyapunovMPCESOConfig | None = None,
        backend: BackendSpec = DEFAULT_BACKEND,
    ) -> None:
        cfg = LyapunovMPCESOConfig() if config is None else config
        if not isinstance(cfg, LyapunovMPCESOConfig):
            raise TypeError(f"config must be LyapunovMPCESOConfig, got {type(cfg).__name__}")
        p = AUVParams() if params is None else params
        if not isinstance(p, AUVParams):
            raise TypeError(f"params must be AUVParams, got {type(p).__name__}")
        self.observer = LinearESO(p, cfg.observer_bandwidth, cfg.observer_substeps)
        self.estimate_log = RingLog(cfg.history_size, {"t": (), "d_hat": 3})
        super().__init__(path, p, cfg, backend)

    @property
    def disturbance_estimate(self) -> np.ndarray:
        """The current estimate ``d̂`` (N, N, N m)."""
        return self.observer.estimate

    def _reset_state(self) -> None:
        super()._reset_state()
        self.observer.reset(np.zeros(3))
        self.estimate_log.clear()
        self._nu_prev: np.ndarray | None = None
        self._t_prev = 0.0

    def _disturbance_estimate(self, t: float, x0: np.ndarray) -> np.ndarray:
        nu = x0[3:6]
        if self._nu_prev is None:
            self.observer.reset(nu)
        else:
            self.observer.update(self._nu_prev, self._tau_safe, nu, t - self._t_prev)
        return self.observer.estimate

    def _after(self, t: float, x: np.ndarray, rec: StepRecord, tau: np.ndarray) -> None:
        super()._after(t, x, rec, tau)
        d_hat = self._step_data[-1]
        self.estimate_log.append(t=t, d_hat=d_hat)
        self._nu_prev = self._step_data[1][3:6].copy()
        self._t_prev = t
