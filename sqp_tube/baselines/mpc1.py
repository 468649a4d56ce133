"""MPC1 — the error-model NMPC of Shen, Shi, Buckham (IEEE/ASME TMech 2017) [15].

design §12: Problem 1's formulation (design §8, :mod:`sqp_tube.nominal`) re-solved
every step from the *measured* error state ``X̃_e(t0)``, with the actual thrust
limits (α = 1); no nominal system, no tube, no ancillary problem::

    min   Σ_{k<N} δ (X_kᵀ Q X_k + U_kᵀ R U_k) + ½ X_Nᵀ Q_f X_N + slack penalties
    s.t.  X_0 = X̃_e(t0),  X_{k+1} = Φ_k(X_k, U_k)
          ‖X_k‖ ≤ ς + s_k,  ‖X_N‖ ≤ σ + s_f                 (soft)
          F_min ≤ F0(X_k, t_k) + M U_k ≤ F_max               (hard)

and the thrust ``τ = F0(X̃_e, t0) + M U_0`` (eq. 10).

RTI phases: the preparation shifts the previous plan (last stage extended by
``U^L = K X``), linearises at it and sends the QP data; the feedback writes the
measured ``X_0``, makes the stage-0 thrust row exact at it, sends the bounds and
solves one warm-started QP.

Step record: the only QP is reported in the ``p1_*`` fields; ``nominal_plan`` /
``nominal_inputs`` hold the plan ``X̄, Ū`` (from the measurement),
``nominal_cost`` its cost; ``nominal_state``, ``tube_*`` and the ``p2_*`` fields
stay at their defaults.
"""

from __future__ import annotations

import time

import numpy as np

from sqp_tube.baselines.base import BaselineController, backend_label
from sqp_tube.baselines.config import ErrorModelMPCConfig
from sqp_tube.controller import DEFAULT_BACKEND, BackendSpec, check_feedforward, make_backends
from sqp_tube.model import error_state, thrust_offset
from sqp_tube.nominal import NominalProblem
from sqp_tube.ocp.norms import NormMode
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.records import StepRecord
from sqp_tube.steptime import HorizonReference

__all__ = ["ErrorModelMPC", "MeasuredNominalProblem"]


class MeasuredNominalProblem(NominalProblem):
    """Problem 1 whose initial state is a measurement, inserted in the feedback phase."""

    def insert_measurement(self, w: np.ndarray, x0: np.ndarray, F0_x0: np.ndarray) -> None:
        """Fix ``X_0`` to the measured error state; exact stage-0 thrust row; send bounds."""
        self.z_nom0 = x0
        ws = self.ws
        ws.l[self.init_rows] = ws.u[self.init_rows] = x0
        self.thrust.set_first_exact(ws.l, ws.u, x0, F0_x0, ws.A_data, self.slots, self.m_inv, self.f_min, self.f_max)
        ws.push_bounds()
        w[self.Z[0]] = x0


class ErrorModelMPC(BaselineController):
    """MPC1: the error-model NMPC with terminal ingredients, re-solved from the measurement.

    Parameters
    ----------
    path : sqp_tube.paths.Path
        The path to track.
    params : AUVParams, optional
        Vehicle model (Falcon defaults).
    config : ErrorModelMPCConfig, optional
        Horizon, weights, sets, QP settings (design §8 defaults, α = 1).
    backend : str, callable or sequence of one back-end
        As for :class:`sqp_tube.TubeMPC` (default :data:`sqp_tube.controller.DEFAULT_BACKEND`).

    Attributes
    ----------
    last : StepRecord
        Record of the latest step.
    history : History
        Ring buffer of the scalar fields of the last records.
    problem : MeasuredNominalProblem
        The QP layer (plan: :meth:`~sqp_tube.nominal.NominalProblem.unpack` of ``problem.z``).
    """

    name = "mpc1"
    config_type = ErrorModelMPCConfig

    def __init__(
        self,
        path: Path,
        params: AUVParams | None = None,
        config: ErrorModelMPCConfig | None = None,
        backend: BackendSpec = DEFAULT_BACKEND,
    ) -> None:
        super().__init__(path, params, config)
        cfg = self.config
        self._pcfg = cfg.problem_config()
        check_feedforward(path, self.params, 1.0)
        (b,) = make_backends(backend, 1)
        self.problem = MeasuredNominalProblem(self.params, self._pcfg, b)
        soc = self.problem.cfg.norm_mode == NormMode.SOC.value  # "auto" resolved by the problem
        self.backend_name = backend_label(b) + ("+soc" if soc else "")
        self._mass = self.params.mass_matrix_diag
        self.problem.setup(HorizonReference.evaluate(path, 0.0, cfg.dt, cfg.horizon))
        self._init_problems(self.problem)
        self.reset()

    def _reset_state(self) -> None:
        self._cold = True
        self._failures = 0
        self._x_start = np.zeros(6)
        self.problem.reset_warm_start()

    def _start(self, t: float, x: np.ndarray) -> None:
        self._x_start = error_state(x, self.path.reference(t))

    def _prepare(self, t: float, rec: StepRecord) -> None:
        p, cfg = self.problem, self.config
        self._ref = ref = HorizonReference.evaluate(self.path, t, cfg.dt, cfg.horizon)
        cold = self._cold or p.z is None
        z0 = self._x_start if cold else p.z[p.Z[1]]  # the plan's prediction of X̃_e(t)
        self._w, self._y = p.prepare(ref, z0, cold)
        self._cold = False

    def _feedback(self, t: float, x: np.ndarray, rec: StepRecord) -> np.ndarray:
        p = self.problem
        t0 = time.perf_counter_ns()
        ref0 = self._ref.grid.at(0)
        x_err = error_state(x, ref0)
        F0 = thrust_offset(x_err, ref0, self.params)
        w, y = self._w, self._y
        p.insert_measurement(w, x_err, F0)
        p.solve_from(w, y, linearized=True, **self._solve_limits(last=True))
        timing = p.timing
        if timing.usable:
            u0 = p.z[p.V[0]]
            self._failures = 0
            rec.p1_fallback = False
        else:  # shifted previous plan (re-saturated below); then local feedback U = K X̃
            self._failures += 1
            u0 = w[p.V[0]] if self._failures <= p.N else self.config.local_gain @ x_err
            p.adopt(w)
            rec.p1_fallback = True
            rec.fallback_reason = "QP budget" if timing.cut_short else f"QP {timing.status}"
        rec.p1_feedback_s = (time.perf_counter_ns() - t0) * 1e-9
        rec.set_solve(1, timing)
        rec.p1_preparation_s = rec.preparation_s
        rec.error_state = x_err
        return F0 + self._mass * u0

    def _after(self, t: float, x: np.ndarray, rec: StepRecord, tau: np.ndarray) -> None:
        p = self.problem
        plan, inputs = p.unpack(p.z)
        rec.nominal_plan, rec.nominal_inputs = plan.copy(), inputs.copy()
        rec.nominal_cost = p.cost(p.z)
        rec.max_slack = float(max(np.max(p.slack_values(p.z)), 0.0))
        rec.max_slack_excl0 = float(
            max(np.max(p.slack_values(p.z, p.s_state[1:])), np.max(p.slack_values(p.z, p.s_term)), 0.0)
        )
