"""MPC2 — tube MPC for nonlinear systems after Mayne, Kerrigan, van Wyk, Falugi (IJRNC 2011) [31].

design §12: the nominal Problem 1 (design §8, :class:`sqp_tube.nominal.NominalProblem`,
nominal state never reset) gives the central path ``Z̄, V̄``; an ancillary NMPC
tracks it from the measured error state::

    min   Σ_{k<N2} δ (‖X_k − Z̄_k‖²_Q' + ‖U_k − V̄_k‖²_R') + slack penalties
    s.t.  X_0 = X̃_e(t0),  X_{k+1} = Φ_k(X_k, U_k)
          |X_N2 − Z̄_N2| ≤ s_f   (component-wise: the soft terminal equality)
          F_min ≤ F0(X_k, t_k) + M U_k ≤ F_max      (hard: actuator limits)

No tube variables, no tightening (compare :mod:`sqp_tube.ancillary`). Thrust
``τ = F0(X̃_e, t0) + M U_0``.

Step record: Problem 1 in ``p1_*``, the ancillary problem in ``p2_*``;
``nominal_state``, ``nominal_plan``, ``nominal_inputs``, ``ancillary_plan``,
``ancillary_inputs`` and ``tube_distance = ‖X̃_e − Z_nom‖_Q̄`` (with ``Q̄ = Q'``) as
for :class:`sqp_tube.TubeMPC`; ``tube_size``, ``tube_plan`` stay at their
defaults (there is no tube).
"""

from __future__ import annotations

import time

import numpy as np

from sqp_tube.baselines.base import BaselineController, backend_label
from sqp_tube.baselines.config import AncillaryTubeNMPCConfig
from sqp_tube.config import TubeMPCConfig
from sqp_tube.controller import DEFAULT_BACKEND, BackendSpec, check_feedforward, make_backends
from sqp_tube.discretization import rk4_error_input
from sqp_tube.model import error_state, thrust_offset
from sqp_tube.nominal import NominalProblem
from sqp_tube.ocp.norms import NormMode
from sqp_tube.ocp.problem import ShootingProblem, quadratic_entries
from sqp_tube.ocp.shooting import ShootingDynamics, ThrustRows
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.records import StepRecord
from sqp_tube.steptime import HorizonReference

__all__ = ["AncillaryTubeNMPC", "TrackingAncillaryProblem"]


class TrackingAncillaryProblem(ShootingProblem):
    """The ancillary tracking NMPC of MPC2 on a fixed-structure QP.

    Parameters
    ----------
    params : AUVParams
    config : TubeMPCConfig
        Uses ``n2``, ``dt``, ``Q2`` (Q'), ``R2`` (R'), the slack weights and QP settings.
    backend : str or solvers.QPBackend
    """

    def __init__(self, params: AUVParams, config: TubeMPCConfig, backend) -> None:
        self.params, self.cfg = params, config
        self._P = params.kernel_vector
        self.N = config.n2
        self.m_inv = 1.0 / params.mass_matrix_diag
        self.f_min, self.f_max = params.tau_min, params.tau_max
        self.kappa = float(config.slack_l1)  # slacks stored scaled, s' = κ s (see NominalProblem)
        super().__init__(backend, config.qp_settings(), config.sqp_iterations, config.sqp_tol)
        self.ref: HorizonReference | None = None
        self.x0 = np.zeros(6)
        self.z_bar = np.zeros((self.N + 1, 6))
        self.v_bar = np.zeros((self.N, 3))

    def _layout(self) -> None:
        b, N, cfg = self.builder, self.N, self.cfg
        self.X = self.staged(b.variables("X", (N + 1, 6)), "var")
        self.U = self.staged(b.variables("U", (N, 3)), "var")
        self.s_term = b.variables("s_term", 6)
        self.slacks = self.s_term
        self.h_Q, self.v_Q = quadratic_entries(b, self.X[:N], cfg.Q2)
        self.h_R, self.v_R = quadratic_entries(b, self.U, cfg.R2)
        self.h_s2 = b.p_entries(self.slacks, self.slacks)
        self.init_rows = b.rows("init", 6)
        self.h_init = b.a_entries(self.init_rows, self.X[0])
        self.dyn = ShootingDynamics(b, "dyn", self.X, self.U)
        self.staged(self.dyn.rows, "row")
        self.thrust = ThrustRows(b, "thrust", self.X, self.U)
        self.staged(self.thrust.rows, "row")
        self.term_rows = b.rows("terminal", (2, 6))
        self.h_term_x = b.a_entries(self.term_rows, self.X[N][None, :])
        self.h_term_s = b.a_entries(self.term_rows, self.s_term[None, :])
        self.slack_rows = b.rows("slack>=0", self.slacks.size)
        self.h_slack = b.a_entries(self.slack_rows, self.slacks)

    def _write_constant(self) -> None:
        ws, s, cfg = self.ws, self.slot, self.cfg
        ws.P_data[s(self.h_Q).index] = cfg.dt * self.v_Q
        ws.P_data[s(self.h_R).index] = cfg.dt * self.v_R
        ws.P_data[s(self.h_s2).index] = 2.0 * cfg.slack_l2 / self.kappa**2
        ws.q[self.slacks] = cfg.slack_l1 / self.kappa
        ws.A_data[s(self.h_init).index] = 1.0
        ws.A_data[s(self.h_term_x).index] = np.array([[1.0], [-1.0]])
        ws.A_data[s(self.h_term_s).index] = -1.0 / self.kappa
        ws.l[self.term_rows] = -np.inf
        ws.A_data[s(self.h_slack).index] = 1.0
        ws.l[self.slack_rows], ws.u[self.slack_rows] = 0.0, np.inf
        self.dyn.write_constant(self.slots, ws.A_data)
        self.thrust.write_constant(self.slots, ws.A_data)

    def setup(self, ref: HorizonReference, z_bar: np.ndarray, v_bar: np.ndarray) -> None:
        """Set up the back-end with data linearised along the nominal plan."""
        self.ref = ref
        self.set_nominal(z_bar, v_bar)
        self.x0 = z_bar[0].copy()
        self._linearize(self.cold_guess())
        self.ws.setup()

    def set_nominal(self, z_bar: np.ndarray, v_bar: np.ndarray) -> None:
        """Take Problem 1's plan ``Z̄_k`` (k ≤ N2) and ``V̄_k`` (k < N2) as the reference."""
        self.z_bar[:] = z_bar[: self.N + 1]
        self.v_bar[:] = v_bar[: self.N]

    def cold_guess(self) -> np.ndarray:
        """``X = Z̄``, ``U = V̄``."""
        w = np.zeros(self.n)
        w[self.X], w[self.U] = self.z_bar, self.v_bar
        return w

    def shifted_guess(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Previous solution shifted one stage; ``X_N := Z̄_N``, ``U_{N−1} := V̄_{N−1}``."""
        w = self.z[self.var_shift]
        y = None if self.y is None else self.y[self.row_shift]
        w[self.X[self.N]] = self.z_bar[self.N]
        w[self.U[self.N - 1]] = self.v_bar[self.N - 1]
        return w, y

    def _linearize(self, w: np.ndarray) -> None:
        ws, N, cfg = self.ws, self.N, self.cfg
        Xh, Uh = w[self.X], w[self.U]
        table = self.ref.table
        Xn, Ad, Bd = rk4_error_input(Xh[:N], Uh, self.ref.r_half(N), cfg.dt)
        self.dyn.write(self.slots, ws.A_data, ws.l, ws.u, Xh[:N], Uh, Xn, Ad, Bd)
        F0 = self.thrust.offsets(Xh[:N], table, self._P)
        J = self.thrust.offset_jacobians(Xh[:N], table, self._P)
        self.thrust.write(self.slots, ws.A_data, ws.l, ws.u, Xh[:N], F0, J, self.m_inv, self.f_min, self.f_max)
        ws.u[self.term_rows[0]] = self.z_bar[N]
        ws.u[self.term_rows[1]] = -self.z_bar[N]
        ws.q[self.X[:N]] = -cfg.dt * (self.z_bar[:N] @ (cfg.Q2 + cfg.Q2.T))
        ws.q[self.U] = -cfg.dt * (self.v_bar @ (cfg.R2 + cfg.R2.T))
        ws.l[self.init_rows] = ws.u[self.init_rows] = self.x0

    def _nonlinear_row_blocks(self):
        return [self.dyn.rows, self.thrust.rows]

    def _nlp_rows(self, w: np.ndarray):
        ws, N, cfg = self.ws, self.N, self.cfg
        c = self.matvec_A(w)
        lo, hi = ws.l.copy(), ws.u.copy()
        X, U = w[self.X], w[self.U]
        c[self.dyn.rows] = X[1:] - rk4_error_input(X[:N], U, self.ref.r_half(N), cfg.dt, False)[0]
        lo[self.dyn.rows] = hi[self.dyn.rows] = 0.0
        c[self.thrust.rows] = self.thrust.offsets(X[:N], self.ref.table, self._P) * self.m_inv + U
        lo[self.thrust.rows] = self.f_min * self.m_inv
        hi[self.thrust.rows] = self.f_max * self.m_inv
        return c, lo, hi

    def prepare(
        self, ref: HorizonReference, z_bar: np.ndarray, v_bar: np.ndarray, cold: bool
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Preparation: shift (or cold-start) along the new nominal plan, linearise, send."""
        self.ref = ref
        self.set_nominal(z_bar, v_bar)
        w, y = (self.cold_guess(), None) if cold or self.z is None else self.shifted_guess()
        self._linearize(w)
        self.ws.push()
        return w, y

    def insert_measurement(self, w: np.ndarray, x0: np.ndarray, F0_x0: np.ndarray) -> None:
        """Feedback: fix ``X_0`` to the measured error state; exact stage-0 thrust row."""
        self.x0 = x0
        ws = self.ws
        ws.l[self.init_rows] = ws.u[self.init_rows] = x0
        self.thrust.set_first_exact(ws.l, ws.u, x0, F0_x0, ws.A_data, self.slots, self.m_inv, self.f_min, self.f_max)
        ws.push_bounds()
        w[self.X[0]] = x0

    def slack_values(self, w: np.ndarray) -> np.ndarray:
        """Unscaled terminal-equality slacks ``s_f`` (6,)."""
        return w[self.slacks] / self.kappa


class AncillaryTubeNMPC(BaselineController):
    """MPC2: nominal Problem 1 plus an ancillary NMPC tracking its plan (Mayne et al.).

    Parameters
    ----------
    path : sqp_tube.paths.Path
    params : AUVParams, optional
    config : AncillaryTubeNMPCConfig, optional
        design §8–9, §12 defaults.
    backend : str, callable or pair of back-ends
        As for :class:`sqp_tube.TubeMPC`: one name for both problems, a factory
        called once per problem, or two instances (Problem 1, ancillary).

    Attributes
    ----------
    last, history
        As for :class:`sqp_tube.TubeMPC`.
    nominal_state : ndarray or None
        ``Z_nom(t)``, advanced by the nominal closed loop, never reset to the measurement.
    """

    name = "mpc2"
    config_type = AncillaryTubeNMPCConfig

    def __init__(
        self,
        path: Path,
        params: AUVParams | None = None,
        config: AncillaryTubeNMPCConfig | None = None,
        backend: BackendSpec = DEFAULT_BACKEND,
    ) -> None:
        super().__init__(path, params, config)
        cfg = self.config
        ncfg = cfg.nominal_config()
        check_feedforward(path, self.params, cfg.alpha)
        b1, b2 = make_backends(backend, 2)
        self.p1 = NominalProblem(self.params, ncfg, b1)
        soc = self.p1.cfg.norm_mode == NormMode.SOC.value  # "auto" resolved by the problem
        self.backend_name = backend_label(b1) + ("+soc" if soc else "")
        self.p2 = TrackingAncillaryProblem(self.params, ncfg, b2)
        self._mass = self.params.mass_matrix_diag
        self._chol_q2 = np.linalg.cholesky(cfg.Q2).T
        ref0 = HorizonReference.evaluate(path, 0.0, cfg.dt, cfg.n1)
        self.p1.setup(ref0)
        z_bar, v_bar = self.p1.unpack(self.p1.cold_guess(np.zeros(6)))
        self.p2.setup(ref0, z_bar, v_bar)
        self._init_problems(self.p1, self.p2)
        self.reset()

    def _reset_state(self) -> None:
        self.nominal_state: np.ndarray | None = None
        self._cold1 = self._cold2 = True
        self._p2_failures = 0
        self.p1.reset_warm_start()
        self.p2.reset_warm_start()

    def _start(self, t: float, x: np.ndarray) -> None:
        self.nominal_state = error_state(x, self.path.reference(t))  # Z_nom(0) = X̃_e(0)

    def _prepare(self, t: float, rec: StepRecord) -> None:
        cfg, p1 = self.config, self.p1
        t1 = time.perf_counter_ns()
        self._ref = ref = HorizonReference.evaluate(self.path, t, cfg.dt, cfg.n1)
        cold1 = self._cold1
        w1, y1 = p1.prepare(ref, self.nominal_state, cold1)
        t2 = time.perf_counter_ns()
        limits = self._solve_limits(last=False)
        if cold1:  # same cold start as the tube MPC's Problem 1 (terminal-radius homotopy)
            p1.start_cold(w1, max(p1.cfg.sqp_iterations, p1.cfg.cold_start_iterations))
            p1.advance_cold(w1, y1, **limits)  # under a budget: what fits, the last usable iterate kept
            if p1.cold_result is not None:
                p1.timing.usable, p1.timing.status = p1.cold_result.usable, p1.cold_result.status
        else:
            p1.solve_warm(w1, y1, **limits)
        timing1 = p1.timing
        rec.p1_fallback = not timing1.usable
        if rec.p1_fallback:  # keep the shifted plan, reset the warm start
            p1.adopt(w1)
        self._cold1 = False
        z_bar, v_bar = p1.unpack(p1.z)
        t3 = time.perf_counter_ns()
        rec.p1_preparation_s = (t2 - t1) * 1e-9
        rec.p1_feedback_s = (t3 - t2) * 1e-9
        rec.set_solve(1, timing1)
        self._w2, self._y2 = self.p2.prepare(ref, z_bar, v_bar, self._cold2)
        rec.p2_preparation_s = (time.perf_counter_ns() - t3) * 1e-9

    def _feedback(self, t: float, x: np.ndarray, rec: StepRecord) -> np.ndarray:
        p1, p2 = self.p1, self.p2
        t0 = time.perf_counter_ns()
        ref0 = self._ref.grid.at(0)
        x_err = error_state(x, ref0)
        F0 = thrust_offset(x_err, ref0, self.params)
        w2, y2 = self._w2, self._y2
        p2.insert_measurement(w2, x_err, F0)
        p2.solve_from(w2, y2, linearized=True, **self._solve_limits(last=True))
        timing2 = p2.timing
        if timing2.usable:
            u0 = p2.z[p2.U[0]]
            rec.p2_fallback = False
            self._cold2 = False
            self._p2_failures = 0
        else:  # shifted previous plan; once used up, local feedback around the nominal
            self._p2_failures += 1
            if self._p2_failures <= p2.N:
                u0 = w2[p2.U[0]]
            else:
                u0 = p1.z[p1.V[0]] + self.config.local_gain @ (x_err - p1.z[p1.Z[0]])
            p2.adopt(w2)
            rec.p2_fallback = True
        rec.fallback_reason = (
            ("P1 " + ("budget" if p1.timing.cut_short else p1.timing.status) + " " if rec.p1_fallback else "")
            + ("P2 " + ("budget" if timing2.cut_short else timing2.status) if rec.p2_fallback else "")
        ).strip()
        rec.p2_feedback_s = (time.perf_counter_ns() - t0) * 1e-9
        rec.set_solve(2, timing2)
        rec.error_state = x_err
        return F0 + self._mass * u0

    def _after(self, t: float, x: np.ndarray, rec: StepRecord, tau: np.ndarray) -> None:
        p1, p2, cfg = self.p1, self.p2, self.config
        z_nom = self.nominal_state
        z_bar, v_bar = p1.unpack(p1.z)
        d = (rec.error_state - z_nom) @ self._chol_q2.T
        rec.tube_distance = float(np.sqrt(d @ d))
        s1, s2 = p1.slack_values(p1.z), p2.slack_values(p2.z)
        rec.max_slack = float(max(np.max(s1), np.max(s2), 0.0))
        rec.max_slack_excl0 = float(
            max(
                np.max(p1.slack_values(p1.z, p1.s_state[1:])),
                np.max(p1.slack_values(p1.z, p1.s_term)),
                np.max(s2),
                0.0,
            )
        )
        rec.nominal_cost = p1.cost(p1.z)
        rec.nominal_state = z_nom.copy()
        rec.nominal_plan, rec.nominal_inputs = z_bar.copy(), v_bar.copy()
        rec.ancillary_plan, rec.ancillary_inputs = p2.z[p2.X].copy(), p2.z[p2.U].copy()
        # advance the nominal system exactly: Z_nom(t0+δ) = Φ(Z_nom, V̄_0)
        r_half = self._ref.half.r_m[:3]
        self.nominal_state = rk4_error_input(z_nom[None], v_bar[:1], r_half, cfg.dt, False)[0][0]
