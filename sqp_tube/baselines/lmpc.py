"""LMPC — Lyapunov-based MPC of Shen, Shi, Buckham (IEEE TIE 2018) [16], design §12.

Predicts with the vehicle model in inertial coordinates (state ``x``, input τ;
:func:`~sqp_tube.baselines.vehicle_rk4.rk4_vehicle`), horizon 5::

    min   Σ_{k<N} (‖x_k − x_ref,k‖²_Q + ‖τ_k‖²_R) + ‖x_N − x_ref,N‖²_{Q_f}
    s.t.  x_0 = x(t0) (measured),  x_{k+1} = Φ(x_k, τ_k + d̂)
          F_min ≤ τ_k ≤ F_max
          V̇(x_0, τ_0) ≤ V̇(x_0, τ_a)        (contraction, first move only)

with ``x_ref = [x_m, y_m, ψ_m, u_m, v_m, r_m]`` and the backstepping Lyapunov
function of :mod:`sqp_tube.baselines.lyapunov`; ``τ_a = sat(τ_aux(x_0) − d̂)``
(saturated to the thrust box, ``saturate_auxiliary``). ``d̂ = 0`` here; MPC3
(:mod:`sqp_tube.baselines.mpc3`) supplies an ESO estimate. Because ``V̇`` is affine
in τ and ``x_0`` is the measurement, the contraction constraint is the exact
half-space ``σᵀ τ_0 ≤ σᵀ τ_a`` (``σ = ∂V̇/∂τ``) — no linearisation. After the QP the
thrust is clipped to the box and projected onto the constraint
(:func:`~sqp_tube.baselines.lyapunov.project_contraction`; it only moves a QP
solution by the solver tolerance), so the applied thrust satisfies it exactly;
the QP's own violation is logged too (:attr:`LyapunovMPC.contraction_log`).

The inputs are stored scaled, ``T = M⁻¹ τ`` (accelerations), for conditioning.
First guess: a roll-out of ``τ_a`` (which satisfies the constraint); afterwards
the shifted plan, the last stage extended by ``τ_a`` at the predicted state.

RTI phases: the preparation shifts, linearises the dynamics at the shifted plan
and writes the QP data (no back-end call); the feedback inserts ``x_0``, writes
the contraction row (it depends on the measurement), corrects the dynamics rows
for a new ``d̂`` to first order (``Bd Δd̂``), sends everything and solves one QP.

Step record: the only QP in the ``p1_*`` fields; ``error_state`` is the measured
error state (design §3) for comparison; ``nominal_*``, ``ancillary_*``, ``tube_*``
and ``p2_*`` stay at their defaults.
"""

from __future__ import annotations

import time

import numpy as np

from sqp_tube.baselines.base import BaselineController, RingLog, backend_label
from sqp_tube.baselines.config import LyapunovMPCConfig
from sqp_tube.baselines.lyapunov import backstepping, lyapunov_derivative, project_contraction
from sqp_tube.baselines.vehicle_rk4 import rk4_vehicle
from sqp_tube.controller import DEFAULT_BACKEND, BackendSpec, check_feedforward, make_backends
from sqp_tube.model import error_state, vehicle_state, wrap_angle
from sqp_tube.ocp.problem import ShootingProblem, quadratic_entries
from sqp_tube.ocp.shooting import ShootingDynamics
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path, Reference
from sqp_tube.records import StepRecord
from sqp_tube.steptime import HorizonReference

__all__ = ["LyapunovMPC", "LyapunovProblem", "reference_states"]

_TINY = 1e-12


def reference_states(ref: Reference) -> np.ndarray:
    """``x_ref = [x_m, y_m, ψ_m, u_m, v_m, r_m]`` of an (array-valued) reference, (..., 6)."""
    return np.stack([ref.x_m, ref.y_m, ref.psi_m, ref.u_m, ref.v_m, ref.r_m], axis=-1)


def unwrap_heading(x: np.ndarray, ref: Reference) -> np.ndarray:
    """``x`` with ψ moved onto the branch nearest ψ_m: ``ψ_m − wrap(ψ_m − ψ)``."""
    out = np.array(x, dtype=float)
    out[2] = ref.psi_m - wrap_angle(ref.psi_m - x[2])
    return out


class LyapunovProblem(ShootingProblem):
    """The LMPC's QP of fixed structure (state ``X`` (N+1, 6), scaled thrust ``T`` (N, 3)).

    Parameters
    ----------
    params : AUVParams
    config : LyapunovMPCConfig
    backend : str or solvers.QPBackend
    """

    def __init__(self, params: AUVParams, config: LyapunovMPCConfig, backend) -> None:
        self.params, self.cfg = params, config
        self.N = config.horizon
        self.mass = params.mass_matrix_diag
        self.tau_min, self.tau_max = params.tau_min, params.tau_max
        self.R_scaled = self.mass[:, None] * np.asarray(config.R) * self.mass[None, :]  # ‖τ‖²_R = ‖T‖²_{MRM}
        super().__init__(backend, config.qp_settings(), config.sqp_iterations, config.sqp_tol)
        self.ref: HorizonReference | None = None
        self.x_ref = np.zeros((self.N + 1, 6))
        self.x0 = np.zeros(6)
        self.d_hat = np.zeros(3)
        self.con_a = np.zeros(3)  # contraction row: con_a · T_0 ≤ con_b (normalised)
        self.con_b = 0.0
        self._Bd = np.zeros((self.N, 6, 3))

    # -- layout (once) ---------------------------------------------------------------
    def _layout(self) -> None:
        b, N, cfg = self.builder, self.N, self.cfg
        self.X = self.staged(b.variables("X", (N + 1, 6)), "var")
        self.T = self.staged(b.variables("T", (N, 3)), "var")
        self.h_Q, self.v_Q = quadratic_entries(b, self.X[:N], cfg.Q)
        self.h_Qf, self.v_Qf = quadratic_entries(b, self.X[N:], cfg.Q_f)
        self.h_R, self.v_R = quadratic_entries(b, self.T, self.R_scaled)
        self.init_rows = b.rows("init", 6)
        self.h_init = b.a_entries(self.init_rows, self.X[0])
        self.dyn = ShootingDynamics(b, "dyn", self.X, self.T)
        self.staged(self.dyn.rows, "row")
        self.box_rows = self.staged(b.rows("thrust_box", (N, 3)), "row")
        self.h_box = b.a_entries(self.box_rows, self.T)
        self.con_row = b.rows("contraction", 1)
        self.h_con = b.a_entries(self.con_row, self.T[0])

    def _write_constant(self) -> None:
        ws, s = self.ws, self.slot
        ws.P_data[s(self.h_Q).index] = self.v_Q  # design §12: no δ factor
        ws.P_data[s(self.h_Qf).index] = self.v_Qf
        ws.P_data[s(self.h_R).index] = self.v_R
        ws.A_data[s(self.h_init).index] = 1.0
        ws.A_data[s(self.h_box).index] = 1.0
        ws.l[self.box_rows] = self.tau_min / self.mass
        ws.u[self.box_rows] = self.tau_max / self.mass
        ws.l[self.con_row] = -np.inf  # the upper bound stays finite: the row is never dropped
        ws.u[self.con_row] = 0.0
        self.dyn.write_constant(self.slots, ws.A_data)

    def setup(self, ref: HorizonReference, x0: np.ndarray) -> None:
        """Set up the back-end with data linearised along the auxiliary-law roll-out."""
        self.set_reference(ref)
        self.x0 = x0.copy()
        self._linearize(self.cold_guess(x0))
        self.ws.setup()

    # -- per step ----------------------------------------------------------------------
    def set_reference(self, ref: HorizonReference) -> None:
        """Write the reference ``x_ref,k`` (k = 0 … N) into the linear cost."""
        self.ref = ref
        N, cfg = self.N, self.cfg
        self.x_ref[:] = reference_states(ref.grid)
        self.ws.q[self.X[:N]] = -2.0 * (self.x_ref[:N] @ cfg.Q)
        self.ws.q[self.X[N]] = -2.0 * (cfg.Q_f @ self.x_ref[N])

    def auxiliary_thrust(self, x: np.ndarray, ref: Reference, d_hat: np.ndarray | None = None):
        """``(τ_a, terms)``: ``τ_a = τ_aux(x) − d̂`` (default ``d̂``: the prediction's),
        saturated if configured."""
        cfg = self.cfg
        terms = backstepping(x, ref, self.params, cfg.Lambda, cfg.K_p, cfg.K_d)
        tau = terms.tau_aux - (self.d_hat if d_hat is None else d_hat)
        if cfg.saturate_auxiliary:
            tau = np.clip(tau, self.tau_min, self.tau_max)
        return tau, terms

    def _propagate(self, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return rk4_vehicle(x[None], tau[None], self.cfg.dt, self.params, self.d_hat, self.cfg.substeps, False)[0][0]

    def cold_guess(self, x0: np.ndarray) -> np.ndarray:
        """Roll-out of ``τ_a`` from ``x0`` through the prediction model."""
        w = np.zeros(self.n)
        X = np.empty((self.N + 1, 6))
        T = np.empty((self.N, 3))
        X[0] = x0
        for k in range(self.N):
            tau, _ = self.auxiliary_thrust(X[k], self.ref.grid.at(k))
            T[k] = tau / self.mass
            X[k + 1] = self._propagate(X[k], tau)
        w[self.X], w[self.T] = X, T
        return w

    def shifted_guess(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Previous solution shifted one stage, the last stage extended by ``τ_a``."""
        w = self.z[self.var_shift]
        y = None if self.y is None else self.y[self.row_shift]
        N = self.N
        x_end = w[self.X[N - 1]]
        tau, _ = self.auxiliary_thrust(x_end, self.ref.grid.at(N - 1))
        w[self.T[N - 1]] = tau / self.mass
        w[self.X[N]] = self._propagate(x_end, tau)
        return w, y

    def _linearize(self, w: np.ndarray) -> None:
        ws, N, cfg = self.ws, self.N, self.cfg
        Xh, Th = w[self.X], w[self.T]
        Xn, Ad, Bd = rk4_vehicle(Xh[:N], Th * self.mass, cfg.dt, self.params, self.d_hat, cfg.substeps)
        self._Bd = Bd
        self.dyn.write(self.slots, ws.A_data, ws.l, ws.u, Xh[:N], Th, Xn, Ad, Bd * self.mass)
        self._write_initial()

    def _write_initial(self) -> None:
        ws = self.ws
        ws.l[self.init_rows] = ws.u[self.init_rows] = self.x0
        ws.A_data[self.slot(self.h_con).index] = self.con_a
        ws.u[self.con_row] = self.con_b

    def prepare(self, ref: HorizonReference, x0_guess: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """Preparation: shift (or cold-start from ``x0_guess``), linearise, write (no send)."""
        self.set_reference(ref)
        if x0_guess is not None or self.z is None:
            w, y = self.cold_guess(self.x0 if x0_guess is None else x0_guess), None
        else:
            w, y = self.shifted_guess()
        self._linearize(w)
        return w, y

    def insert_measurement(
        self, w: np.ndarray, x0: np.ndarray, sigma: np.ndarray, bound: float, d_hat: np.ndarray
    ) -> None:
        """Feedback: ``X_0 = x0``, the contraction row ``σᵀ M T_0 ≤ bound``, the new ``d̂``; send."""
        self.x0 = x0
        a = sigma * self.mass
        nrm = float(np.linalg.norm(a))
        if self.cfg.contraction and nrm > _TINY:
            self.con_a, self.con_b = a / nrm, bound / nrm
        else:
            self.con_a, self.con_b = np.zeros(3), 0.0
        delta = d_hat - self.d_hat
        if np.any(delta != 0.0):  # Φ(x̂, τ̂ + d̂_new) ≈ Φ(x̂, τ̂ + d̂_old) + Bd Δd̂
            shift = self._Bd @ delta
            self.ws.l[self.dyn.rows] += shift
            self.ws.u[self.dyn.rows] += shift
            self.d_hat = d_hat.copy()
        self._write_initial()
        self.ws.push()
        w[self.X[0]] = x0

    def _nonlinear_row_blocks(self):
        return [self.dyn.rows]

    def _nlp_rows(self, w: np.ndarray):
        ws, N, cfg = self.ws, self.N, self.cfg
        c = self.matvec_A(w)
        lo, hi = ws.l.copy(), ws.u.copy()
        X, T = w[self.X], w[self.T]
        Xn = rk4_vehicle(X[:N], T * self.mass, cfg.dt, self.params, self.d_hat, cfg.substeps, False)[0]
        c[self.dyn.rows] = X[1:] - Xn
        lo[self.dyn.rows] = hi[self.dyn.rows] = 0.0
        return c, lo, hi

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(states (N+1, 6), thrust (N, 3))`` of a primal vector."""
        return w[self.X], w[self.T] * self.mass


class LyapunovMPC(BaselineController):
    """LMPC: vehicle-model MPC with the backstepping contraction constraint (design §12).

    Parameters
    ----------
    path : sqp_tube.paths.Path
    params : AUVParams, optional
    config : LyapunovMPCConfig, optional
        design §12 defaults (horizon 5, Q, R, Q_f, Λ = K_p = K_d = I3).
    backend : str, callable or sequence of one back-end
        As for :class:`sqp_tube.TubeMPC`.

    Attributes
    ----------
    last, history
        As for :class:`sqp_tube.TubeMPC`.
    contraction_log : RingLog
        Per step: ``t``, ``V``, ``vdot`` (``V̇(x, τ)`` of the applied thrust),
        ``vdot_aux`` (``V̇(x, τ_a)``), ``violation_qp`` (``V̇`` of the QP's clipped
        thrust minus ``vdot_aux``) and ``violation`` (``vdot − vdot_aux``, ≤ 0 up to
        rounding); ``column(name)`` gives an array.
    problem : LyapunovProblem
    """

    name = "lmpc"
    config_type = LyapunovMPCConfig
    _LOG = {"t": (), "V": (), "vdot": (), "vdot_aux": (), "violation_qp": (), "violation": ()}

    def __init__(
        self,
        path: Path,
        params: AUVParams | None = None,
        config: LyapunovMPCConfig | None = None,
        backend: BackendSpec = DEFAULT_BACKEND,
    ) -> None:
        super().__init__(path, params, config)
        cfg = self.config
        check_feedforward(path, self.params, 1.0)
        (b,) = make_backends(backend, 1)
        self.backend_name = backend_label(b)
        self.problem = LyapunovProblem(self.params, cfg, b)
        self._mass = self.params.mass_matrix_diag
        self.contraction_log = RingLog(cfg.history_size, self._LOG)
        ref0 = HorizonReference.evaluate(path, 0.0, cfg.dt, cfg.horizon)
        self.problem.setup(ref0, vehicle_state(np.zeros(6), ref0.grid.at(0)))
        self._init_problems(self.problem)
        self.reset()

    @property
    def max_contraction_violation(self) -> float:
        """Largest ``V̇(x, τ_0) − V̇(x, τ_a)`` of the applied thrust over the logged steps."""
        v = self.contraction_log.column("violation")
        return float(np.max(v)) if v.size else 0.0

    def _reset_state(self) -> None:
        self.problem.reset_warm_start()
        self.problem.d_hat = np.zeros(3)
        self._cold = True
        self._failures = 0
        self._x_start = np.zeros(6)
        self.contraction_log.clear()

    def _start(self, t: float, x: np.ndarray) -> None:
        self._x_start = unwrap_heading(x, self.path.reference(t))

    def _disturbance_estimate(self, t: float, x0: np.ndarray) -> np.ndarray:
        """``d̂`` at the measurement (LMPC: none)."""
        return np.zeros(3)

    def _prepare(self, t: float, rec: StepRecord) -> None:
        cfg, p = self.config, self.problem
        t0 = time.perf_counter_ns()
        self._ref = ref = HorizonReference.evaluate(self.path, t, cfg.dt, cfg.horizon)
        self._w, self._y = p.prepare(ref, self._x_start if self._cold or p.z is None else None)
        self._cold = False
        rec.p1_preparation_s = (time.perf_counter_ns() - t0) * 1e-9

    def _feedback(self, t: float, x: np.ndarray, rec: StepRecord) -> np.ndarray:
        p, cfg = self.problem, self.config
        t0 = time.perf_counter_ns()
        ref0 = self._ref.grid.at(0)
        x0 = unwrap_heading(x, ref0)
        d_hat = self._disturbance_estimate(t, x0)
        tau_a, terms = p.auxiliary_thrust(x0, ref0, d_hat)
        sigma = terms.sigma
        bound = float(sigma @ tau_a)
        w, y = self._w, self._y
        p.insert_measurement(w, x0, sigma, bound, d_hat)
        p.solve_from(w, y, linearized=True, **self._solve_limits(last=True))
        timing = p.timing
        if timing.usable:
            tau = p.z[p.T[0]] * self._mass
            self._failures = 0
            rec.p1_fallback = False
        else:  # shifted previous plan; once used up, the auxiliary law
            self._failures += 1
            tau = w[p.T[0]] * self._mass if self._failures <= p.N else tau_a
            p.adopt(w)
            rec.p1_fallback = True
            rec.fallback_reason = "QP budget" if timing.cut_short else f"QP {timing.status}"
        tau = np.clip(tau, p.tau_min, p.tau_max)
        violation_qp = float(sigma @ (tau - tau_a))
        if cfg.contraction and np.all(np.isfinite(tau)):
            tau = project_contraction(tau, sigma, bound, p.tau_min, p.tau_max)
        rec.p1_feedback_s = (time.perf_counter_ns() - t0) * 1e-9
        rec.set_solve(1, timing)
        self._step_data = (ref0, x0, terms, tau_a, violation_qp, d_hat)
        return tau

    def _after(self, t: float, x: np.ndarray, rec: StepRecord, tau: np.ndarray) -> None:
        ref0, x0, terms, tau_a, violation_qp, d_hat = self._step_data
        rec.error_state = error_state(x0, ref0)
        vdot = float(lyapunov_derivative(terms, tau, d_hat))
        vdot_aux = float(lyapunov_derivative(terms, tau_a, d_hat))
        self.contraction_log.append(
            t=t,
            V=float(terms.V),
            vdot=vdot,
            vdot_aux=vdot_aux,
            violation_qp=violation_qp,
            violation=vdot - vdot_aux,
        )

    @property
    def plan(self) -> tuple[np.ndarray, np.ndarray]:
        """The current plan: predicted states (N+1, 6) and thrust (N, 3)."""
        return self.problem.unpack(self.problem.z)
