"""Problem 1 — the nominal MPC (design §8, paper eqs. 19–24) as RTI-SQP.

    min   Σ_{k<N1} δ (Z_kᵀ Q Z_k + V_kᵀ R V_k) + ½ Z_{N1}ᵀ Q_f Z_{N1} + slack penalties
    s.t.  Z_0 = Z_nom(t0),  Z_{k+1} = Φ_k(Z_k, V_k)
          ‖Z_k‖ ≤ ς + s_k          k = 0 … N1         (state set, soft)
          ‖Z_{N1}‖ ≤ σ + s_f                           (terminal set, soft)
          α F_min ≤ F0(Z_k, t_k) + M V_k ≤ α F_max     k < N1 (hard)

The nominal state never sees a measurement: the whole problem can be solved
in the preparation phase, before the measurement arrives.
"""

from __future__ import annotations

import numpy as np

from sqp_tube.config import TubeMPCConfig
from sqp_tube.discretization import rk4_error_input
from sqp_tube.kernels import rows as _rows
from sqp_tube.kernels import step as _kstep
from sqp_tube.kernels.model import R_M
from sqp_tube.ocp.active_lq import ActiveSetLQ
from sqp_tube.ocp.cone_ipm import ConeInteriorPoint
from sqp_tube.ocp.linearization import Linearization
from sqp_tube.ocp.norms import NormMode, SoftNormConstraints, with_resolved_norm_mode
from sqp_tube.ocp.problem import ShootingProblem, quadratic_entries
from sqp_tube.ocp.qp import SolveInfo
from sqp_tube.ocp.shooting import ShootingDynamics, ThrustRows
from sqp_tube.params import AUVParams
from sqp_tube.steptime import HorizonReference

__all__ = ["NominalProblem", "P1_OSQP_OPTIONS"]

#: OSQP settings of Problem 1 under those of the configuration (``qp_options`` overrides
#: them): over-relaxation α = 1.4 (OSQP's default 1.6), as Problem 2
#: (:data:`sqp_tube.ancillary.P2_OSQP_OPTIONS`), and a first step size ρ = 0.05 (0.1),
#: adaptive ρ as before. On the six scenarios with both prediction holds (24 closed loops of
#: ``bench/admm_settings.py --problem p1``, Problem 2 at its α = 1.4) Problem 1's ADMM
#: iterations per step went from 10 to 5 in the median and from 14.2 to 11.4 (paper-w1 and
#: paper-w2) and 15.8 to 11.7 (the other four) on average; over the 10 steps that follow the
#: cold start from 1 016 to 1 016 and from 1 396 to 1 034. The closed-loop cost within
#: 0.01 %, no fallback. α = 1.4 with ρ = 0.1: 12.0 and 13.9, and 1 131 and 1 506 after the
#: cold start (``docs/results/osqp-scaling.md``).
P1_OSQP_OPTIONS: dict = {"alpha": 1.4, "rho": 0.05}


class NominalProblem(ShootingProblem):
    """Problem 1 on a fixed-structure QP.

    Parameters
    ----------
    params : AUVParams
    config : TubeMPCConfig
    backend : str or solvers.QPBackend
    """

    OSQP_OPTIONS = P1_OSQP_OPTIONS
    INTERIOR_POINT = ConeInteriorPoint  # (use_interior_point: exact cones, after the active-set solve)

    def __init__(self, params: AUVParams, config: TubeMPCConfig, backend) -> None:
        config = with_resolved_norm_mode(config, [backend])
        self.params, self.cfg = params, config
        self.N = config.n1
        self.m_inv = 1.0 / params.mass_matrix_diag
        self.f_min = config.alpha * params.tau_min
        self.f_max = config.alpha * params.tau_max
        # Slack variables are stored scaled, s' = κ s with κ = the L1 weight, so that their
        # linear cost is 1: an L1 weight of 1e4 on the raw slacks wrecks OSQP's cost scaling.
        self.kappa = float(config.slack_l1)
        super().__init__(backend, config.qp_settings(), config.sqp_iterations, config.sqp_tol)
        self.ref: HorizonReference | None = None
        self.z_nom0 = np.zeros(6)
        self._P = params.kernel_vector
        self._setup_violation()
        if config.p1_lq_solve:  # (its QPs without the back-end while no inequality is active)
            self.lq = ActiveSetLQ(self.ws, self.Z, self.V, self.dyn.rows, self.init_rows, self.slacks, self.slack_rows)

    # -- layout (once) ---------------------------------------------------------------
    def _layout(self) -> None:
        b, N, cfg = self.builder, self.N, self.cfg
        self.Z = self.staged(b.variables("Z", (N + 1, 6)), "var")
        self.V = self.staged(b.variables("V", (N, 3)), "var")
        # the shift's last stage (shifted_guess): its indices, gain and work arrays
        self._z_last, self._v_last = np.ascontiguousarray(self.Z[N]), np.ascontiguousarray(self.V[N - 1])
        self._K = np.ascontiguousarray(cfg.local_gain, dtype=float)
        self._extend_work = (np.empty((1, 6)), np.empty((1, 3)), np.empty((1, 6)), np.empty((0, 6, 6)),
                             np.empty((0, 6, 3)))  # fmt: skip
        self.s_state = self.staged(b.variables("s_state", N + 1), "var")
        self.s_term = b.variables("s_term", 1)
        slacks = np.concatenate([self.s_state, self.s_term])
        self.slacks = slacks
        # cost
        self.h_Q, self.v_Q = quadratic_entries(b, self.Z[:N], cfg.Q)
        self.h_Qf, self.v_Qf = quadratic_entries(b, self.Z[N:], cfg.terminal_weight)
        self.h_R, self.v_R = quadratic_entries(b, self.V, cfg.R)
        self.h_s2 = b.p_entries(slacks, slacks)
        # rows
        self.init_rows = b.rows("init", 6)
        self.h_init = b.a_entries(self.init_rows, self.Z[0])
        self.dyn = ShootingDynamics(b, "dyn", self.Z, self.V)
        self.staged(self.dyn.rows, "row")
        self.thrust = ThrustRows(b, "thrust", self.Z, self.V)
        self.staged(self.thrust.rows, "row")
        mode = NormMode(cfg.norm_mode)
        eye = np.eye(6)
        one = np.array([1.0 / self.kappa])
        # k = 0 is left out: Z_0 is fixed by data, so ‖Z_0‖ ≤ ς + s_0 constrains nothing but
        # its own slack (its violation is reported from the data instead). Stages 1 … N.
        self.state_set = SoftNormConstraints(
            b, "state", self.Z[1:], self.s_state[1:, None], one, eye, mode
        )
        self.terminal = SoftNormConstraints(
            b, "terminal", self.Z[N:], self.s_term[:, None], one, eye, mode
        )
        if mode is NormMode.LINEARIZED:
            self.staged(self.state_set.cut_rows, "row")
            self.staged(self.state_set.box_rows, "row")
        self.slack_rows = b.rows("slack>=0", slacks.size)
        self.h_slack = b.a_entries(self.slack_rows, slacks)

    def _write_constant(self) -> None:
        ws, s, cfg, N = self.ws, self.slot, self.cfg, self.N
        ws.P_data[s(self.h_Q).index] = cfg.dt * self.v_Q
        ws.P_data[s(self.h_Qf).index] = 0.5 * self.v_Qf  # ½ Z_Nᵀ Q_f Z_N, no δ
        ws.P_data[s(self.h_R).index] = cfg.dt * self.v_R
        ws.P_data[s(self.h_s2).index] = 2.0 * cfg.slack_l2 / self.kappa**2
        ws.q[self.slacks] = cfg.slack_l1 / self.kappa
        ws.A_data[s(self.h_init).index] = 1.0
        ws.A_data[s(self.h_slack).index] = 1.0
        ws.l[self.slack_rows], ws.u[self.slack_rows] = 0.0, np.inf
        self.dyn.write_constant(self.slots, ws.A_data)
        self.thrust.write_constant(self.slots, ws.A_data)
        self.state_set.write_constant(self.slots, ws.A_data, ws.l, ws.G_data)
        self.terminal.write_constant(self.slots, ws.A_data, ws.l, ws.G_data)
        self._beta_state = np.full(N, cfg.varsigma)
        self._beta_term = np.array([cfg.sigma])
        self._zero_center = np.zeros((N + 1, 6))
        self.lin = Linearization(
            self, N, self.params, self.f_min, self.f_max, cfg.dt, (self.state_set, self.terminal),
            {"init": self.init_rows, "var_x": self.Z, "var_u": self.V},
            center0=self._zero_center[1:], beta0=self._beta_state, center1=self._zero_center[:1],
            beta1=self._beta_term,
        )  # fmt: skip
        self.ref = None

    def setup(self, ref: HorizonReference) -> None:
        """Set up the back-end with data linearised along the local-controller roll-out."""
        self.ref = ref
        w = self.cold_guess(self.z_nom0)
        self._linearize(w)
        self.ws.setup()

    # -- per step ----------------------------------------------------------------------
    def first_stage(self, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(Z̄_0, V̄_0)`` of the plan ``w`` (default: the last accepted one)."""
        w = self.z if w is None else w
        return w[self.Z[0]], w[self.V[0]]

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Z̄ (N+1, 6), V̄ (N, 3))`` of a primal vector."""
        return w[self.Z], w[self.V]

    def cold_guess(self, z0: np.ndarray) -> np.ndarray:
        """Roll-out of the local controller ``V^L = K Z`` from ``z0`` (design §8)."""
        r_half = self.ref.r_half(self.N)
        w = np.zeros(self.n)
        Z = np.empty((self.N + 1, 6))
        V = np.empty((self.N, 3))
        Z[0] = z0
        K = self.cfg.local_gain
        for k in range(self.N):
            V[k] = K @ Z[k]
            Z[k + 1] = rk4_error_input(
                Z[k : k + 1], V[k : k + 1], r_half[2 * k : 2 * k + 3], self.cfg.dt, False
            )[0][0]
        w[self.Z], w[self.V] = Z, V
        return w

    def rollout(self, w: np.ndarray) -> np.ndarray:
        """The inputs ``V`` of ``w`` rolled out from ``z_nom0`` through the discrete dynamics:
        a copy of ``w`` whose states satisfy ``Z_{k+1} = Φ_k(Z_k, V_k)`` exactly."""
        r_half = self.ref.r_half(self.N)
        out = w.copy()
        Z, V = out[self.Z], out[self.V]
        Z[0] = self.z_nom0
        for k in range(self.N):
            Z[k + 1] = rk4_error_input(Z[k : k + 1], V[k : k + 1], r_half[2 * k : 2 * k + 3], self.cfg.dt, False)[0][0]
        out[self.Z] = Z
        return out

    def shifted_guess(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Previous solution shifted one stage, the last stage extended by ``V^L``."""
        w = self.z[self.var_shift]
        y = None if self.y is None else self.y[self.row_shift]
        self.extend_last_stage(self.z, w)
        return w, y

    def extend_last_stage(self, z_prev: np.ndarray, w: np.ndarray) -> None:
        """The last stage of the shifted plan ``w`` from the plan ``z_prev`` it was shifted
        from: ``V_{N−1} = K Z_N``, ``Z_N = Φ(Z_N, V_{N−1})`` with ``Z_N`` of ``z_prev`` and
        the reference of ``self.ref`` (in place, one compiled call)."""
        N = self.N
        _kstep.extend_by_local_law(
            z_prev, w, self._z_last, self._v_last, self._K, self.ref.table[R_M, 2 * N - 2 : 2 * N + 1],
            self.cfg.dt, *self._extend_work,
        )  # fmt: skip

    def _linearize(self, w: np.ndarray) -> None:
        self._write_linearization(w, self.ref.table, self.z_nom0)

    def _nonlinear_row_blocks(self):
        blocks = [self.dyn.rows, self.thrust.rows]
        if self.state_set.mode is NormMode.LINEARIZED:
            blocks += [self.state_set.cut_rows, self.terminal.cut_rows]
        return blocks

    def _setup_violation(self) -> None:
        """The arguments of the compiled NLP rows (:func:`sqp_tube.kernels.rows.nominal_nlp_rows`,
        :func:`~sqp_tube.kernels.rows.nominal_violation`), built once: the problem's index
        arrays, its live QP arrays and norm bounds, and the work arrays."""
        N, lin = self.N, self.state_set.mode is NormMode.LINEARIZED

        def ix(a) -> np.ndarray:
            return np.ascontiguousarray(a, dtype=np.int64)

        none = np.zeros(0, dtype=np.int64)
        ws = self.ws
        self._rows_args = [
            None, ix(self._a_rows), ix(self._a_cols), ws.A_data, ws.l, ws.u, ix(self.Z), ix(self.V),
            ix(self.dyn.rows), ix(self.thrust.rows).reshape(N, 3), None, float(self.cfg.dt), self._P, self.m_inv,
            self.f_min, self.f_max,
            ix(self.Z[1:]), ix(np.ravel(self.s_state)[1:]), self._beta_state,
            ix(self.state_set.cut_rows) if lin else none,
            ix(self.Z[N:]), ix(np.ravel(self.s_term)), self._beta_term,
            ix(self.terminal.cut_rows) if lin else none,
            self.kappa,
        ]  # fmt: skip
        m = self.m
        self._rows_work = (
            np.empty((N, 6)), np.empty((N, 3)), np.empty((N, 6)), np.empty((0, 6, 6)), np.empty((0, 6, 3)),
            np.empty((N, 3)), np.empty(m), np.empty(m), np.empty(m),
        )  # fmt: skip
        self._soc = not lin

    def constraint_violation(self, w: np.ndarray) -> float:
        """L1 violation of the NLP's constraints at ``w`` (its rows, and the norm constraints
        held as exact cones), one compiled call (:func:`sqp_tube.kernels.rows.nominal_violation`)."""
        a = self._rows_args
        a[0], a[10] = w, self.ref.table
        return _rows.nominal_violation(*a, self._soc, *self._rows_work)

    def _nlp_rows(self, w: np.ndarray):
        a = self._rows_args
        a[0], a[10] = w, self.ref.table
        work = self._rows_work
        _rows.nominal_nlp_rows(*a, *work)
        c, lo, hi = work[-3:]
        return c.copy(), lo.copy(), hi.copy()

    def prepare(
        self, ref: HorizonReference, z_nom0: np.ndarray, cold: bool
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Preparation: shift (or cold-start), linearise, write and send the QP data."""
        self.ref = ref
        self.z_nom0 = z_nom0
        if cold or self.z is None:
            w, y = self.cold_guess(z_nom0), None
        else:
            w, y = self.shifted_guess()
        w[self.Z[0]] = z_nom0
        self.linearize_at(w, y)
        return w, y

    def solve_cold(self, w: np.ndarray, y: np.ndarray | None, iterations: int):
        """Cold start: SQP iterations along a homotopy of the terminal radius.

        From the local-controller roll-out the first QP is nearly infeasible
        (the terminal set must be reached in N1 δ under the scaled thrust
        limits), which ADMM back-ends cannot solve in thousands of iterations.
        The radius shrinks geometrically from ``max(‖Ẑ_N‖, σ)`` to ``σ`` over the
        first half of the iterations (full steps, each QP warm-started from the
        last); the rest are SQP iterations at ``σ`` with the merit line search.
        Full steps alone stall far from the NLP's solution (see
        ``docs/results/nominal-reiteration.md``), and that plan is the warm start
        of the first RTI step.
        """
        self.start_cold(w, iterations)
        self.advance_cold(w, y)
        return self._cold_info

    def start_cold(self, w: np.ndarray, iterations: int, converge_iterations: int | None = None) -> None:
        """Lay out the cold start's schedule (see :meth:`solve_cold`) from the guess ``w``:
        ``iterations // 2`` homotopy steps, then the rest of ``iterations`` — or
        ``converge_iterations``, for a cold start that runs until its SQP converges — as SQP
        at ``σ``; :meth:`advance_cold` runs it, at once or across sampling instants."""
        sigma = self.cfg.sigma
        n = max(1, int(iterations))
        n_h = n // 2
        n_sqp = n - n_h if converge_iterations is None else max(1, int(converge_iterations))
        r0 = max(float(np.linalg.norm(w[self.Z[self.N]])), sigma)
        # the homotopy takes full steps; at σ, the rest is SQP with the line search
        self._cold_plan = [[float(r), 1] for r in np.geomspace(r0, sigma, n_h + 1)[:-1]] + [[sigma, n_sqp]]
        self._cold_resume_qp = False
        self._cold_sqp_done = 0  # SQP iterations done at σ
        self._cold_info: SolveInfo | None = None

    def retime(self, w: np.ndarray, m: int, t0: float, ref: HorizonReference, path) -> np.ndarray:
        """The plan ``w`` of instant ``t0`` as a plan of the instant ``m`` steps later: shifted
        by ``m`` stages and extended with the local law ``V = K Z`` (the reference ``ref`` of
        the new instant; for ``m > N1`` the gap is rolled out over the path's reference).
        Slacks are reset."""
        N, K, dt = self.N, self.cfg.local_gain, self.cfg.dt
        Z, V = w[self.Z], w[self.V]
        Zs, Vs = np.empty((N + 1, 6)), np.empty((N, 3))
        if m <= N:
            Zs[: N + 1 - m], Vs[: N - m] = Z[m:], V[m:]
            start = N - m
        else:  # the old plan ends before the new instant: the local law over the gap
            z = Z[N]
            r_gap = HorizonReference.evaluate(path, t0 + N * dt, dt, m - N).half.r_m
            for j in range(m - N):
                z = rk4_error_input(z[None], (K @ z)[None], r_gap[2 * j : 2 * j + 3], dt, False)[0][0]
            Zs[0] = z
            start = 0
        r_half = ref.half.r_m
        for k in range(start, N):
            Vs[k] = K @ Zs[k]
            Zs[k + 1] = rk4_error_input(Zs[k][None], Vs[k][None], r_half[2 * k : 2 * k + 3], dt, False)[0][0]
        out = np.zeros(self.n)
        out[self.Z], out[self.V] = Zs, Vs
        return out

    def reset_warm_start(self) -> None:
        """Forget the last accepted iterate and any cold start in progress."""
        super().reset_warm_start()
        self._cold_plan = []

    def cancel_cold(self) -> None:
        """Drop what is left of a cold start's schedule."""
        self._cold_plan = []

    @property
    def cold_result(self) -> SolveInfo | None:
        """The outcome of the cold start's last solve (None before one)."""
        return getattr(self, "_cold_info", None)

    def set_instant(self, ref: HorizonReference, z_nom0: np.ndarray) -> None:
        """The instant the problem is posed at: its reference and nominal initial state."""
        self.ref, self.z_nom0 = ref, z_nom0

    @property
    def cold_pending(self) -> bool:
        """A cold start was laid out and has iterations left."""
        return bool(getattr(self, "_cold_plan", None))

    def advance_cold(
        self,
        w: np.ndarray,
        y: np.ndarray | None,
        deadline_ns: int | None = None,
        reserve_s: float = 0.0,
        tol: float | None = None,
        done_when_inside: int | None = None,
    ) -> bool:
        """Run the cold start's remaining iterations from ``(w, y)``, until done or until the
        deadline (see :meth:`~sqp_tube.ocp.problem.ShootingProblem.solve_from`); True when
        the schedule is complete. ``tol`` overrides ``sqp_tol`` for its SQP at σ (a cold
        start spread over sampling instants chases a moving initial state: it ends at a
        looser step size). With ``done_when_inside = k``, the SQP at σ also ends once it has
        run ``k`` iterations and its plan lies inside its sets (:meth:`set_excess` ≤
        ``nominal_reiterate_tol``, or 1e-3). ``timing`` sums this call's solves."""
        set_tol = self.cfg.nominal_reiterate_tol if self.cfg.nominal_reiterate_tol is not None else 1e-3
        sigma = self.cfg.sigma
        wall = solver = 0.0
        qp_iters = sqp_iters = 0
        info = self._cold_info
        cut = False
        while self._cold_plan:
            item = self._cold_plan[0]
            self._beta_term[0] = item[0]
            until = None
            if done_when_inside is not None and len(self._cold_plan) == 1:
                done0 = self._cold_sqp_done

                def until(wk, k, done0=done0):
                    return done0 + k >= done_when_inside and self.set_excess(wk) <= set_tol

            info = self.solve_from(
                w, y, iterations=item[1], deadline_ns=deadline_ns, reserve_s=reserve_s,
                tol=tol if item[1] > 1 else None, resume_qp=self._cold_resume_qp, until=until,
                continued=self._cold_sqp_done > 0 and y is not None,
            )  # fmt: skip
            if len(self._cold_plan) == 1 and info.usable:
                self._cold_sqp_done += self.timing.sqp_iterations
            # a first QP out of time with nothing accepted: the next call continues that QP
            self._cold_resume_qp = bool(
                self.timing.cut_short and not info.usable and info.status == "time_limit" and info.iterations > 0
            )
            wall += self.timing.qp_wall_s
            solver += self.timing.qp_solver_s
            qp_iters += self.timing.iterations
            sqp_iters += self.timing.sqp_iterations
            if info.usable:
                w, y = self.z, self.y
            else:  # a failed solve resets the dual warm start
                y = None
            if self.timing.cut_short:
                cut = True
                if info.usable:  # the iterations done count; the rest go to the next instant
                    item[1] -= self.timing.sqp_iterations
                if item[1] <= 0:
                    self._cold_plan.pop(0)
                break
            self._cold_plan.pop(0)
        self._beta_term[0] = sigma
        self._cold_info = info
        self.timing.qp_wall_s, self.timing.qp_solver_s = wall, solver
        self.timing.iterations, self.timing.sqp_iterations = qp_iters, sqp_iters
        self.timing.cut_short = cut
        return not self._cold_plan

    def solve_warm(
        self, w: np.ndarray, y: np.ndarray | None, deadline_ns: int | None = None, reserve_s: float = 0.0,
        reiterate: bool | None = None,
    ) -> SolveInfo:
        """A warm step from the prepared ``(w, y)``: one QP (RTI), or, if the previous
        plan left its sets by more than ``nominal_reiterate_tol`` (``reiterate``: that
        test's result if the caller has it, :meth:`reiterates`), SQP iterations as on a
        cold start (see :class:`~sqp_tube.config.TubeMPCConfig`)."""
        cfg, iterations = self.cfg, None
        if self.reiterates() if reiterate is None else reiterate:
            iterations = max(cfg.sqp_iterations, cfg.cold_start_iterations)
        return self.solve_from(w, y, linearized=True, iterations=iterations, deadline_ns=deadline_ns,
                               reserve_s=reserve_s)  # fmt: skip

    def reiterates(self) -> bool:
        """The last accepted plan left its sets by more than ``nominal_reiterate_tol``: this
        instant's Problem 1 takes more than one SQP iteration (:meth:`solve_warm`)."""
        tol = self.cfg.nominal_reiterate_tol
        return tol is not None and self.z is not None and self.set_excess(self.z) > tol

    def warm_up(self, w: np.ndarray) -> None:
        """:meth:`ShootingProblem.warm_up`, and the set excess (the re-iteration's and the
        cold start's usability test)."""
        super().warm_up(w)
        self.set_excess(w)

    def set_excess(self, w: np.ndarray) -> float:
        """How far the plan ``w`` leaves its sets: ``max(‖Z_N‖ − σ, max_k ‖Z_k‖ − ς)``, k ≥ 1
        (negative inside)."""
        return _kstep.plan_set_excess(w, self.Z, self.cfg.sigma, self.cfg.varsigma)

    def slack_values(self, w: np.ndarray, which: np.ndarray | None = None) -> np.ndarray:
        """Unscaled slack values (all of them, or the variables ``which``)."""
        return w[self.slacks if which is None else which] / self.kappa
