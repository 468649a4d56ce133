"""The tube MPC with Problems 1 and 2 solved by a CasADi peer, behind the ``TubeMPC`` interface.

The closed loop is ours (design §10): every step solves Problem 1 from the
nominal state, then Problem 2 from the measured error state around the nominal
plan; the thrust is ``τ = clip(F0(X̃_e, t0) + M U_0)``, the nominal state is
advanced by the discrete map and the tube size carried (``S ← S_1``). Both
NLPs are built once (``nlpsol`` with parameters; the time is
:attr:`CasadiTubeMPC.build_time_s`, not part of any step) and warm-started
from the shifted previous solution and multipliers; the guesses are the design document's
(a roll-out of the local controller first, then the shift with the last stage
extended as in :class:`sqp_tube.TubeMPC`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from sqp_tube.config import TubeMPCConfig
from sqp_tube.discretization import rk4_error_input
from sqp_tube.model import error_state, thrust_offset
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.peers import registry
from sqp_tube.peers.nlp import ParametricNLP, SolveResult
from sqp_tube.peers.problems import ancillary_problem, nominal_problem
from sqp_tube.records import StepRecord
from sqp_tube.steptime import HorizonReference

__all__ = ["CasadiTubeMPC"]

_REF_KEYS = ("u_m", "v_m", "r_m", "du_m", "dv_m", "dr_m")


class CasadiTubeMPC:
    """Problems 1 and 2 of the tube MPC solved by a CasADi peer.

    Parameters
    ----------
    path : sqp_tube.paths.Path
    params : AUVParams, optional
    config : TubeMPCConfig, optional
        Horizons, weights, tube and slack parameters (QP settings unused); the
        prediction must hold the error input (``prediction_hold="error_input"``).
    peer : str
        A name of :data:`sqp_tube.peers.registry.PEERS` (``"ipopt"``, ``"fatrop"``,
        ``"rti-qpoases"``, ``"rti-hpipm"``, ``"rti-qrqp"``).

    Attributes
    ----------
    build_time_s : float
        Time to build both NLP solvers (not part of any step).
    last : StepRecord
        ``total_s`` (the whole step), ``p*_qp_wall_s`` (the NLP solver calls),
        ``p*_qp_solver_s`` (CasADi's ``t_wall_total``), iterations, statuses,
        nominal and tube data.
    """

    def __init__(
        self,
        path: Path,
        params: AUVParams | None = None,
        config: TubeMPCConfig | None = None,
        peer: str = "ipopt",
    ) -> None:
        if not isinstance(peer, str):
            raise TypeError(f"peer must be a str, got {type(peer).__name__}")
        spec = registry.get(peer)
        self.path = path
        self.params = AUVParams() if params is None else params
        self.config = TubeMPCConfig() if config is None else config
        if not isinstance(self.params, AUVParams):
            raise TypeError(f"params must be AUVParams, got {type(self.params).__name__}")
        if not isinstance(self.config, TubeMPCConfig):
            raise TypeError(f"config must be TubeMPCConfig, got {type(self.config).__name__}")
        if self.config.prediction_hold != "error_input":
            raise ValueError("config.prediction_hold must be 'error_input' for the CasADi peers")
        ca = registry.import_casadi()
        self.peer = spec
        self.name = f"casadi-{spec.name}"
        self.backend_name = spec.backend_name
        t0 = time.perf_counter()
        prob1 = nominal_problem(ca, self.config, self.params, spec.form)
        prob2 = ancillary_problem(ca, self.config, self.params, spec.form)
        n_cold = max(self.config.sqp_iterations, self.config.cold_start_iterations)
        cold1 = None if spec.cold_options is None else spec.cold_options(prob1.ocp, n_cold)
        cold2 = None if spec.cold_options is None else spec.cold_options(prob2.ocp, n_cold)
        self.p1 = ParametricNLP(ca, prob1, spec.plugin, spec.options(prob1.ocp), cold1)
        self.p2 = ParametricNLP(ca, prob2, spec.plugin, spec.options(prob2.ocp), cold2)
        self.build_time_s = time.perf_counter() - t0
        self.reset()

    def reset(self) -> None:
        """Forget the run (nominal state, tube size, warm starts)."""
        self.nominal_state: np.ndarray | None = None
        self.tube_size = self.config.initial_tube()
        self.last = StepRecord()
        self._w1: np.ndarray | None = None
        self._w2: np.ndarray | None = None
        self.p1.forget()
        self.p2.forget()

    # -- guesses ----------------------------------------------------------------------
    @staticmethod
    def _ref_params(ref: HorizonReference, n: int) -> np.ndarray:
        grid = ref.grid
        return np.stack([np.asarray(getattr(grid, k), float)[:n] for k in _REF_KEYS], axis=1).ravel()

    def _guess_p1(self, r_half: np.ndarray) -> np.ndarray:
        ocp, N, K = self.p1.problem.ocp, self.config.n1, self.config.local_gain
        dt = self.config.dt
        if self._w1 is None:  # roll-out of the local controller V^L = K Z (design §8)
            w = np.zeros(ocp.nx_total)
            Z = self.nominal_state.copy()
            for k in range(N):
                V = K @ Z
                ocp.put(w, "Z", k, Z)
                ocp.put(w, "V", k, V)
                Z = rk4_error_input(Z[None], V[None], r_half[2 * k : 2 * k + 3], dt, False)[0][0]
            ocp.put(w, "Z", N, Z)
        else:  # shift; the last stage extended by V^L
            w = ocp.shift(self._w1, ocp.x_index)
            z_last = ocp.get(w, "Z", N - 1)
            v_last = K @ z_last
            ocp.put(w, "V", N - 1, v_last)
            ocp.put(
                w, "Z", N, rk4_error_input(z_last[None], v_last[None], r_half[2 * N - 2 : 2 * N + 1], dt, False)[0][0]
            )
        ocp.put(w, "slack_to_N", N - 1, ocp.get(w, "slack_N", N))
        ocp.put(w, "Z", 0, self.nominal_state)
        return w

    def _guess_p2(self, z_bar: np.ndarray, v_bar: np.ndarray, x_err: np.ndarray) -> np.ndarray:
        ocp, N = self.p2.problem.ocp, self.config.n2
        if self._w2 is None:  # X = Z̄, U = V̄ (design §9)
            w = np.zeros(ocp.nx_total)
            for k in range(N + 1):
                ocp.put(w, "X", k, z_bar[k])
                ocp.put(w, "S", k, self.tube_size)
            for k in range(N):
                ocp.put(w, "U", k, v_bar[k])
        else:  # shift; X_N := Z̄_N, U_{N−1} := V̄_{N−1}, γ_{N−1} := 0
            w = ocp.shift(self._w2, ocp.x_index)
            ocp.put(w, "X", N, z_bar[N])
            ocp.put(w, "U", N - 1, v_bar[N - 1])
            ocp.put(w, "gamma", N - 1, 0.0)
        ocp.put(w, "slack_to_N", N - 1, ocp.get(w, "slack_N", N))
        ocp.put(w, "X", 0, x_err)
        ocp.put(w, "S", 0, self.tube_size)
        return w

    # -- step -------------------------------------------------------------------------
    def step(self, t: float, x) -> np.ndarray:
        """One sampling instant: solve Problem 1 then Problem 2; returns the thrust (3,)."""
        t_start = time.perf_counter_ns()
        t = float(t)
        x = np.asarray(x, dtype=float)
        cfg, p = self.config, self.params
        N1, N2 = cfg.n1, cfg.n2
        ref = HorizonReference.evaluate(self.path, t, cfg.dt, N1)
        ref0 = ref.grid.at(0)
        r_half = ref.half.r_m
        x_err = error_state(x, ref0)
        if self.nominal_state is None:
            self.nominal_state = x_err.copy()
            self.tube_size = cfg.initial_tube()
        # Problem 1
        ocp1 = self.p1.problem.ocp
        w1g = self._guess_p1(r_half)
        par1 = np.concatenate([r_half[: 2 * N1 + 1], self._ref_params(ref, N1)])
        res1 = self.p1.solve(w1g, par1, {"Z": self.nominal_state}, cold=self._nominal_is_cold())
        w1 = res1.w if res1.finite else w1g
        self._w1 = w1
        z_bar, v_bar = ocp1.stack(w1, "Z"), ocp1.stack(w1, "V")
        # Problem 2
        ocp2 = self.p2.problem.ocp
        w2g = self._guess_p2(z_bar, v_bar, x_err)
        par2 = np.concatenate([z_bar[: N2 + 1].ravel(), r_half[: 2 * N2 + 1], self._ref_params(ref, N2)])
        res2 = self.p2.solve(w2g, par2, {"X": x_err, "S": np.array([self.tube_size])}, cold=self._w2 is None)
        w2 = res2.w if res2.finite else w2g
        self._w2 = w2
        u0 = ocp2.get(w2, "U", 0)
        s_next = float(np.clip(ocp2.get(w2, "S", 1)[0], 0.0, cfg.S_max))
        tau = np.clip(thrust_offset(x_err, ref0, p) + p.mass_matrix_diag * u0, p.tau_min, p.tau_max)
        if not np.all(np.isfinite(tau)):
            tau = np.zeros(3)
        rec = self._record(t, tau, res1, res2, w1, w2, x_err, z_bar, v_bar, s_next)
        self.nominal_state = rk4_error_input(self.nominal_state[None], v_bar[:1], r_half[:3], cfg.dt, False)[0][0]
        self.tube_size = s_next
        rec.total_s = rec.thrust_s = (time.perf_counter_ns() - t_start) * 1e-9
        rec.preparation_s = 0.0
        rec.feedback_s = rec.total_s
        self.last = rec
        return tau

    def _nominal_is_cold(self) -> bool:
        """Problem 1 re-iterates (cold solver) on the first step and, as ours, when the
        previous plan left its state or terminal set by more than ``nominal_reiterate_tol``."""
        if self._w1 is None:
            return True
        tol = self.config.nominal_reiterate_tol
        if tol is None:
            return False
        Z = self.p1.problem.ocp.stack(self._w1, "Z")
        norms = np.linalg.norm(Z, axis=1)
        excess = max(norms[-1] - self.config.sigma, float(np.max(norms)) - self.config.varsigma)
        return bool(excess > tol)

    def _slacks(self, w1: np.ndarray, w2: np.ndarray, from_stage: int) -> np.ndarray:
        """Every slack (unscaled) of both solutions, stages ≥ ``from_stage``."""
        parts = []
        for w, prob in ((w1, self.p1.problem), (w2, self.p2.problem)):
            for (name, k), sl in prob.ocp.x_index.items():
                if name in prob.slack_blocks and k >= from_stage:
                    parts.append(w[sl] / prob.kappa)
        return np.concatenate(parts)

    def _record(
        self,
        t: float,
        tau: np.ndarray,
        res1: SolveResult,
        res2: SolveResult,
        w1: np.ndarray,
        w2: np.ndarray,
        x_err: np.ndarray,
        z_bar: np.ndarray,
        v_bar: np.ndarray,
        s_next: float,
    ) -> StepRecord:
        """The step record (inside the step time, like ours)."""
        cfg, ocp2 = self.config, self.p2.problem.ocp
        rec = StepRecord(t=t)
        d = x_err - self.nominal_state
        rec.tau = tau.copy()
        rec.p1_qp_wall_s, rec.p1_qp_solver_s = res1.wall_s, res1.solver_s
        rec.p2_qp_wall_s, rec.p2_qp_solver_s = res2.wall_s, res2.solver_s
        rec.p1_status, rec.p2_status = res1.status, res2.status
        rec.p1_iterations, rec.p2_iterations = res1.iterations, res2.iterations
        rec.p1_fallback, rec.p2_fallback = not res1.finite, not res2.finite
        rec.fallback = rec.p1_fallback or rec.p2_fallback
        rec.tube_size, rec.tube_size_next = self.tube_size, s_next
        rec.tube_distance = float(math.sqrt(d @ cfg.Qbar @ d))
        rec.tube_violation = rec.tube_distance - self.tube_size
        # The lifted last-stage slacks (slack_N) count as stage N: never excluded.
        rec.max_slack = float(max(np.max(self._slacks(w1, w2, 0)), 0.0))
        rec.max_slack_excl0 = float(max(np.max(self._slacks(w1, w2, 1)), 0.0))
        rec.error_state, rec.nominal_state = x_err, self.nominal_state.copy()
        rec.nominal_plan, rec.nominal_inputs = z_bar.copy(), v_bar.copy()
        rec.ancillary_plan, rec.ancillary_inputs = ocp2.stack(w2, "X"), ocp2.stack(w2, "U")
        rec.tube_plan = ocp2.stack(w2, "S").ravel()
        return rec
