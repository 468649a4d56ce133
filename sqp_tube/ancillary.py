"""Problem 2 — the ancillary tube MPC (design §9, paper eqs. 29–39) as RTI-SQP.

Augmented state ``[X_k, S_k]``, input ``[U_k, γ_k]``, ``E_k = [S_k, γ_k]``:

    min   Σ_{k<N2} δ ((X_k − Z̄_k)ᵀ Q' (X_k − Z̄_k) + U_kᵀ R' U_k + E_kᵀ P' E_k) + slack penalties
    s.t.  X_0 = X̃_e(t0),  S_0 = S(t0)
          X_{k+1} = Φ_k(X_k, U_k),   S_{k+1} = S_k + δ γ_k
          0 ≤ S_k ≤ S̄,  γ_k ≤ γ̄
          ‖X_k − Z̄_k‖_Q̄ ≤ S_k − μ_k + s_k          (tightened tube, soft)
          ‖X_k − Z̄_{N2}‖_Q̄ ≤ c + s'_k               (set 𝕏_e, soft)
          |X_{N2} − Z̄_{N2}| ≤ s_f                    (terminal equality, soft)
          F_min ≤ F0(X_k, t_k) + M U_k ≤ F_max       (hard: actuator limits)

Only the initial state depends on the measurement: the preparation phase
linearises at the shifted plan and sends everything; the feedback phase
writes ``X_0``, makes the stage-0 thrust row exact at the measured state and
solves one QP.
"""

from __future__ import annotations

import numpy as np

from sqp_tube.config import TubeMPCConfig
from sqp_tube.discretization import half_step_times, rk4_error_input, rk4_thrust_hold
from sqp_tube.model import reference_table
from sqp_tube.ocp.active_lq import ActiveSetLQ
from sqp_tube.ocp.linearization import Linearization
from sqp_tube.ocp.norms import NormMode, SoftNormConstraints, with_resolved_norm_mode
from sqp_tube.ocp.problem import ShootingProblem, quadratic_entries
from sqp_tube.ocp.shooting import ShootingDynamics, ThrustRows
from sqp_tube.ocp.tube_ipm import TubeInteriorPoint
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path, Reference
from sqp_tube.steptime import HorizonReference, slice_reference

__all__ = ["AncillaryProblem", "P2_CLARABEL_OPTIONS", "P2_OSQP_OPTIONS"]

#: OSQP settings of Problem 2 under those of the configuration (``qp_options`` overrides
#: them). One equilibration pass (OSQP re-equilibrates on every matrix update): with the QP
#: continuing from OSQP's own iterate (``p2_qp_start="solver"``) Problem 2 needs fewer ADMM
#: iterations with 1 pass than with 3 in all 12 scenario / prediction-hold runs of
#: ``bench/equilibration.py --problem p2`` (paper-w1 24.6 against 29.1 on average, paper-w2
#: 27.7 against 37.2), at the same tracking, and its matrix update takes 48 instead of 71 µs
#: (``docs/results/osqp-scaling.md``). Over-relaxation α = 1.4 (OSQP's default 1.6) and a
#: step size ρ = 0.06 (0.1) that adapts within a solve and is set back to 0.06 before the
#: next linearisation (:attr:`solvers.osqp_.OSQPBackend.rho_restore`): Problem 2's QPs are
#: alike from step to step, and where a run's adaptive ρ stopped (it adapts only beyond a
#: factor 5) used to set every later QP's iterations — 80 against 50 per step on paper-w2
#: at the same tracking, depending on the cold start — while a fixed ρ cannot rescue a hard
#: QP: at ρ = 0.06 fixed, the first step after ``initialize()`` on paper-w2 took 4 815
#: iterations, at 0.1 fixed the first step under the thrust hold 4 600–7 400 on five of six
#: scenarios. On the 24 closed loops of ``bench/admm_settings.py --problem p2`` (six
#: scenarios, both prediction holds, after ``initialize()``) the adaptive-and-restored
#: ρ = 0.06 with α = 1.4 took 18.3 ADMM iterations per step on average on paper-w1 and
#: paper-w2 (25.9 with OSQP's α = 1.6 and a fixed ρ = 0.1, 22.7 with α = 1.4 alone) and 13.0
#: on the other four (20.5, 16.5); fewer over the 10 steps after the cold start (534 against
#: 629 on the paper's, 444 against 521), at most 1 031 at a first step (7 587 before), the
#: closed-loop cost within 0.06 %, no fallback (``docs/results/osqp-scaling.md``).
P2_OSQP_OPTIONS: dict = {"scaling": 1, "alpha": 1.4, "rho": 0.06}

#: Clarabel settings of Problem 2 under those of the configuration: the KKT solves'
#: iterative refinement stops at 1e-7 (1e-9 elsewhere, :data:`solvers.clarabel_.MPC_DEFAULTS`).
#: Problem 2's QPs are feasible by construction (soft tube, set and terminal rows), so the
#: tighter refinement that the infeasibility tests need buys nothing here. Measured by
#: ``bench/clarabel_settings.py`` on the 12 closed loops with exact cones (six scenarios,
#: both prediction holds, 200 steps, the controllers side by side;
#: ``bench/results/clarabel-settings/``): against 1e-9, the same mean interior-point
#: iterations (the most at one step 13 instead of 12 on one run), no QP not solved, RMS
#: errors after 2 s equal to 6 digits, thrusts within 0.022 N and tube sizes within 4.1e-6,
#: and the step shorter by 48–192 µs (median of the per-step differences, in a slow phase of
#: the machine; 103–197 µs, 8–13 %, in a faster one). Without any refinement it is shorter
#: still, but one of paper-w2's QPs then fails (a fallback, the thrust 485 N off). Clarabel's
#: supernodal factorisation (``direct_solve_method="faer"``) was no faster: −129 … +67 µs.
P2_CLARABEL_OPTIONS: dict = {"iterative_refinement_reltol": 1e-7, "iterative_refinement_abstol": 1e-7}


class AncillaryProblem(ShootingProblem):
    """Problem 2 on a fixed-structure QP."""

    OSQP_OPTIONS = P2_OSQP_OPTIONS
    INTERIOR_POINT = TubeInteriorPoint  # (attached with p2_lq_solve, exact cones and Q̄ = I)
    CLARABEL_OPTIONS = P2_CLARABEL_OPTIONS
    OSQP_RHO_RESTORE = True  # (ρ back to its setting before each linearisation's QP)

    def __init__(self, params: AUVParams, config: TubeMPCConfig, backend, path: Path | None = None) -> None:
        config = with_resolved_norm_mode(config, [backend])
        # prediction model Φ_k (design §7): the paper's error-input hold, or the thrust hold;
        # the thrust hold with rk4_substeps > 1 needs the reference on a finer grid (the path)
        self.thrust_hold = config.prediction_hold == "thrust"
        self.substeps = int(config.rk4_substeps) if self.thrust_hold else 1
        if self.substeps > 1 and path is None:
            raise ValueError(
                f"AncillaryProblem: rk4_substeps={config.rk4_substeps} with prediction_hold='thrust' "
                "evaluates the reference at the substep times and needs the path: AncillaryProblem(..., path=path)"
            )
        self.path = path
        self._fine_ref: tuple[float, Reference, np.ndarray] | None = None
        self.params, self.cfg = params, config
        self._P = params.kernel_vector
        self.N = config.n2
        self.m_inv = 1.0 / params.mass_matrix_diag
        self.f_min, self.f_max = params.tau_min, params.tau_max
        self.mu = config.tightening()
        self.kappa = float(config.slack_l1)  # scaled slacks, see NominalProblem
        super().__init__(backend, config.qp_settings(), config.sqp_iterations, config.sqp_tol)
        mode = NormMode(config.norm_mode)
        self.qp_start = config.p2_qp_start
        if config.p2_lq_solve and mode is NormMode.LINEARIZED:  # (the cut + box rows: see the option)
            self.lq = ActiveSetLQ(
                self.ws, np.concatenate([self.X, self.S[:, None]], axis=1),
                np.concatenate([self.U, self.gamma[:, None]], axis=1),
                np.concatenate([self.dyn.rows, self.sdyn_rows[:, None]], axis=1), self.init_rows, self.slacks,
                self.slack_rows, min_norm_last_stage=True, row_shift=self.row_shift,
            )  # fmt: skip
        if config.p2_lq_solve and mode is NormMode.SOC and np.array_equal(config.Qbar, np.eye(6)):
            self.use_interior_point()
        self.ref: HorizonReference | None = None
        self.x0 = np.zeros(6)
        self.s0 = 0.0
        self.v_bar = np.zeros((self.N, 3))

    def _layout(self) -> None:
        b, N, cfg = self.builder, self.N, self.cfg
        self.X = self.staged(b.variables("X", (N + 1, 6)), "var")
        self.U = self.staged(b.variables("U", (N, 3)), "var")
        self.S = self.staged(b.variables("S", N + 1), "var")
        self.gamma = self.staged(b.variables("gamma", N), "var")
        self.s_tube = self.staged(b.variables("s_tube", N + 1), "var")
        self.s_set = self.staged(b.variables("s_set", N + 1), "var")
        # soft terminal equality X_N − Z̄_N = p − n with p, n ≥ 0 (s_f = p + n): an equality
        # row, not a ±pair of inequalities sharing one slack (degenerate duals, slow ADMM)
        self.s_term = b.variables("s_term", (2, 6))
        self.slacks = np.concatenate([self.s_tube, self.s_set, self.s_term.ravel()])
        # cost
        self.h_Q, self.v_Q = quadratic_entries(b, self.X[:N], cfg.Q2)
        self.h_R, self.v_R = quadratic_entries(b, self.U, cfg.R2)
        self.h_E, self.v_E = quadratic_entries(
            b, np.stack([self.S[:N], self.gamma], axis=1), cfg.P_tube
        )
        self.h_s2 = b.p_entries(self.slacks, self.slacks)
        # rows
        self.init_rows = b.rows("init", 7)
        self.h_init = b.a_entries(self.init_rows, np.concatenate([self.X[0], self.S[:1]]))
        self.dyn = ShootingDynamics(b, "dyn", self.X, self.U)
        self.staged(self.dyn.rows, "row")
        self.sdyn_rows = self.staged(b.rows("tube_dyn", N), "row")
        self.h_sdyn = b.a_entries(
            self.sdyn_rows[:, None], np.stack([self.S[1:], self.S[:-1], self.gamma], axis=1)
        )
        self.sbound_rows = self.staged(b.rows("S_bounds", N + 1), "row")
        self.h_sbound = b.a_entries(self.sbound_rows, self.S)
        self.gbound_rows = self.staged(b.rows("gamma_max", N), "row")
        self.h_gbound = b.a_entries(self.gbound_rows, self.gamma)
        self.thrust = ThrustRows(b, "thrust", self.X, self.U)
        self.staged(self.thrust.rows, "row")
        mode = NormMode(cfg.norm_mode)
        # Stages 1 … N: at k = 0, X_0 and S_0 are fixed by data and the rows would constrain
        # only their own slack (whose 1e4 dual then stalls ADMM); its value is reported instead.
        self.tube = SoftNormConstraints(
            b,
            "tube",
            self.X[1:],
            np.stack([self.S[1:], self.s_tube[1:]], axis=1),
            np.array([1.0, 1.0 / self.kappa]),
            cfg.Qbar,
            mode,
        )
        self.xset = SoftNormConstraints(
            b, "set", self.X[1:], self.s_set[1:, None], np.array([1.0 / self.kappa]), cfg.Qbar, mode
        )
        if mode is NormMode.LINEARIZED:
            for nc in (self.tube, self.xset):
                self.staged(nc.cut_rows, "row")
                self.staged(nc.box_rows, "row")
        self.term_rows = b.rows("terminal", 6)
        self.h_term_x = b.a_entries(self.term_rows, self.X[N])
        self.h_term_s = b.a_entries(self.term_rows[None, :], self.s_term)
        self.slack_rows = b.rows("slack>=0", self.slacks.size)
        self.h_slack = b.a_entries(self.slack_rows, self.slacks)

    def _write_constant(self) -> None:
        ws, s, cfg, N = self.ws, self.slot, self.cfg, self.N
        ws.P_data[s(self.h_Q).index] = cfg.dt * self.v_Q
        ws.P_data[s(self.h_R).index] = cfg.dt * self.v_R
        ws.P_data[s(self.h_E).index] = cfg.dt * self.v_E
        ws.P_data[s(self.h_s2).index] = 2.0 * cfg.slack_l2 / self.kappa**2
        ws.q[self.slacks] = cfg.slack_l1 / self.kappa
        ws.A_data[s(self.h_init).index] = 1.0
        ws.A_data[s(self.h_sdyn).index] = np.array([1.0, -1.0, -cfg.dt])
        ws.l[self.sdyn_rows] = ws.u[self.sdyn_rows] = 0.0
        ws.A_data[s(self.h_sbound).index] = 1.0
        ws.l[self.sbound_rows], ws.u[self.sbound_rows] = 0.0, cfg.S_max
        ws.A_data[s(self.h_gbound).index] = 1.0
        ws.l[self.gbound_rows], ws.u[self.gbound_rows] = -np.inf, cfg.gamma_max
        ws.A_data[s(self.h_term_x).index] = 1.0
        ws.A_data[s(self.h_term_s).index] = np.array([[-1.0], [1.0]]) / self.kappa
        ws.A_data[s(self.h_slack).index] = 1.0
        ws.l[self.slack_rows], ws.u[self.slack_rows] = 0.0, np.inf
        self.dyn.write_constant(self.slots, ws.A_data)
        self.thrust.write_constant(self.slots, ws.A_data)
        self.tube.write_constant(self.slots, ws.A_data, ws.l, ws.G_data)
        self.xset.write_constant(self.slots, ws.A_data, ws.l, ws.G_data)
        self._beta_tube = np.ascontiguousarray(-self.mu[1:])
        self._beta_set = np.full(N, cfg.c)
        self._center_set = np.zeros((N, 6))
        self._init_vals = np.zeros(7)
        self._W_track = np.ascontiguousarray(cfg.Q2 + cfg.Q2.T)
        self.z_bar = np.zeros((N + 1, 6))  # (Problem 1's plan, set in place: set_nominal)
        self.lin = Linearization(
            self, N, self.params, self.f_min, self.f_max, cfg.dt, (self.tube, self.xset),
            {"init": self.init_rows, "var_x": self.X, "var_u": self.U, "track_q": self.X[:N],
             "term_rows": self.term_rows},
            center0=self.z_bar[1:], beta0=self._beta_tube, center1=self._center_set, beta1=self._beta_set,
            substeps=self.substeps, thrust_hold=self.thrust_hold, z_track=self.z_bar, W_track=self._W_track,
        )  # fmt: skip

    def setup(self, ref: HorizonReference, z_bar: np.ndarray, v_bar: np.ndarray, s0: float) -> None:
        """Set up the back-end with data linearised along the nominal plan."""
        self.ref = ref
        self.set_nominal(z_bar, v_bar)
        self.x0, self.s0 = z_bar[0].copy(), s0
        self._linearize(self.cold_guess(s0))
        self.ws.setup()

    def set_nominal(self, z_bar: np.ndarray, v_bar: np.ndarray) -> None:
        """Take Problem 1's plan ``Z̄_k`` (k ≤ N2) and ``V̄_k`` (k < N2) as the reference."""
        self.z_bar[:] = z_bar[: self.N + 1]
        self.v_bar[:] = v_bar[: self.N]
        self._center_set[:] = self.z_bar[self.N]

    def cold_guess(self, s0: float) -> np.ndarray:
        """``X = Z̄``, ``U = V̄``, ``S = S(t0)``, ``γ = 0`` (design §9)."""
        w = np.zeros(self.n)
        w[self.X], w[self.U], w[self.S] = self.z_bar, self.v_bar, s0
        return w

    def shifted_guess(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Previous solution shifted one stage; ``X_N := Z̄_N``, ``U_{N−1} := V̄_{N−1}``, ``γ := 0``."""
        w = self.z[self.var_shift]
        y = None if self.y is None else self.y[self.row_shift]
        N = self.N
        w[self.X[N]] = self.z_bar[N]
        w[self.U[N - 1]] = self.v_bar[N - 1]
        w[self.gamma[N - 1]] = 0.0
        return w, y

    def _predict(self, X: np.ndarray, U: np.ndarray, r_half: np.ndarray, sensitivities: bool = True):
        """``Φ_k(X_k, U_k)`` of all stages (and ``Ad``, ``Bd``): the paper's error-input
        hold, or with ``prediction_hold="thrust"`` the vehicle's thrust hold (design §7)."""
        cfg = self.cfg
        if not self.thrust_hold:
            return rk4_error_input(X, U, r_half, cfg.dt, sensitivities)
        return rk4_thrust_hold(X, U, self._hold_reference(), cfg.dt, self.params, sensitivities, self.substeps)

    def _hold_reference(self) -> Reference:
        """The full reference at the RK4 stage times of the first N2 stages."""
        N, m = self.N, self.substeps
        if m == 1:
            return slice_reference(self.ref.half, slice(0, 2 * N + 1))
        self._fine_table()
        return self._fine_ref[1]

    def _linearize(self, w: np.ndarray) -> None:
        if self.thrust_hold and self.substeps > 1:
            R = self._fine_table()
        else:
            R = self.ref.table
        self._init_vals[:6] = self.x0
        self._init_vals[6] = self.s0
        self._write_linearization(w, R, self._init_vals)

    def _fine_table(self) -> np.ndarray:
        """The reference table on the substep grid of the thrust hold (once per instant)."""
        t0 = self.ref.t0
        if self._fine_ref is None or self._fine_ref[0] != t0:
            ref = self.path.reference(half_step_times(t0, self.cfg.dt / self.substeps, self.N * self.substeps))
            self._fine_ref = (t0, ref, reference_table(ref))
        return self._fine_ref[2]

    def _nonlinear_row_blocks(self):
        blocks = [self.dyn.rows, self.thrust.rows]
        if self.tube.mode is NormMode.LINEARIZED:
            blocks += [self.tube.cut_rows, self.xset.cut_rows]
        return blocks

    def _cone_violation(self, w: np.ndarray) -> float:
        if self.tube.mode is not NormMode.SOC:
            return 0.0
        X, N = w[self.X], self.N
        v_tube = self.tube.violation(
            X[1:], np.stack([w[self.S[1:]], w[self.s_tube[1:]]], axis=1),  # raw variables
            self.z_bar[1:], self._beta_tube,
        )
        v_set = self.xset.violation(
            X[1:], w[self.s_set[1:]][:, None],
            np.broadcast_to(self.z_bar[N], (N, 6)), self._beta_set,
        )
        return float(np.sum(np.maximum(v_tube, 0.0)) + np.sum(np.maximum(v_set, 0.0)))

    def _nlp_rows(self, w: np.ndarray):
        ws, N = self.ws, self.N
        c = self.matvec_A(w)
        lo, hi = ws.l.copy(), ws.u.copy()
        X, U = w[self.X], w[self.U]
        Xn = self._predict(X[:N], U, self.ref.r_half(N), False)[0]
        c[self.dyn.rows] = X[1:] - Xn
        lo[self.dyn.rows] = hi[self.dyn.rows] = 0.0
        c[self.thrust.rows] = self.thrust.offsets(X[:N], self.ref.table, self._P) * self.m_inv + U
        lo[self.thrust.rows] = self.f_min * self.m_inv
        hi[self.thrust.rows] = self.f_max * self.m_inv
        if self.tube.mode is NormMode.LINEARIZED:
            L = self.tube.L
            c[self.tube.cut_rows] = (
                np.linalg.norm((X[1:] - self.z_bar[1:]) @ L.T, axis=1)
                - w[self.S[1:]]
                - w[self.s_tube[1:]] / self.kappa
            )
            hi[self.tube.cut_rows] = self._beta_tube
            c[self.xset.cut_rows] = (
                np.linalg.norm((X[1:] - self.z_bar[N]) @ L.T, axis=1) - w[self.s_set[1:]] / self.kappa
            )
            hi[self.xset.cut_rows] = self._beta_set
        return c, lo, hi

    # -- per step ----------------------------------------------------------------------
    def prepare(
        self, ref: HorizonReference, z_bar: np.ndarray, v_bar: np.ndarray, s0: float, cold: bool,
        guess: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None]:  # fmt: skip
        """Preparation: shift (or cold-start) along the new nominal plan, linearise, send;
        from ``guess`` (a copy of it, no duals) if given."""
        self.finish_multipliers()  # (the shift reads them; the controller's step has done it)
        self.ref = ref
        self.set_nominal(z_bar, v_bar)
        self.s0 = s0
        if guess is not None:
            w, y = np.array(guess, dtype=float), None
        elif cold or self.z is None:
            w, y = self.cold_guess(s0), None
        else:
            w, y = self.shifted_guess()
        w[self.S[0]] = s0
        self.linearize_at(w, y, shift=not (cold or guess is not None))
        return w, y

    def prepare_again(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Preparation at the same sampling instant from the last solution (no shift): after
        a cold start solved before the loop (:meth:`sqp_tube.TubeMPC.initialize`)."""
        self.finish_multipliers()
        w, y = self.z.copy(), self.y
        w[self.S[0]] = self.s0
        self.linearize_at(w, y)
        return w, y

    def insert_measurement(self, w: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """Feedback: fix ``X_0`` to the measured error state, make the stage-0 thrust row
        exact there, send the bounds; returns ``F0(x0, t0)`` (a work array, shape (3,))."""
        self.x0 = x0
        F0 = self.lin.insert_measurement(x0, self.s0, self.ref.table, w)
        if not self._push_pending:  # (else the put-off push sends them, if the back-end solves)
            self.ws.push_bounds()
        return F0

    def reject(self, w: np.ndarray, y: np.ndarray | None, own_qp: bool = True) -> None:
        """After a failed solve: as :meth:`ShootingProblem.reject`, except that after a QP the
        step budget stopped the next instant starts from the cold guess along the nominal
        plan (``X = Z̄, U = V̄``, zero duals), not from the stopped iterate: Problem 2's data
        change with every measurement, and an ADMM iterate stopped early is a worse start for
        the next QP than the cold guess (on paper-w1 after a burst of cut-short solves: 250–300
        iterations, each cut short again, against 120–150 from the cold guess)."""
        if own_qp and self.timing.cut_short:
            self._keep(self.cold_guess(self.s0), None)
        else:
            super().reject(w, y, own_qp)

    def first_input(self, w: np.ndarray | None = None) -> np.ndarray:
        """``U_0`` of the plan ``w`` (default: the last accepted one)."""
        return (self.z if w is None else w)[self.U[0]]

    def next_tube_size(self) -> float:
        """``S(t0+δ) = S_1`` of the last accepted plan, clipped into ``[0, S̄]`` (the tube is
        carried, design §9)."""
        return min(max(float(self.z[self.S[1]]), 0.0), self.cfg.S_max)

    def slack_values(self, w: np.ndarray, which: np.ndarray | None = None) -> np.ndarray:
        """Unscaled slack values (all of them, or the variables ``which``)."""
        return w[self.slacks if which is None else which] / self.kappa
