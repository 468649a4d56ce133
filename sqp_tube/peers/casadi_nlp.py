"""The tube MPC as CasADi NLPs: what a do-mpc / CasADi user would run (benchmark peer).

Problem 1 (design §8) and Problem 2 (design §9) are written as two parametric NLPs
with CasADi ``SX`` expressions, built **once** (``nlpsol`` with parameters) and
re-solved every step from a warm start (the previous solution shifted one
stage, as in :class:`sqp_tube.TubeMPC`, with the previous multipliers):

* ``solver="ipopt"`` — each NLP solved to convergence by IPOPT (MUMPS);
* ``solver="sqpmethod"`` — one CasADi ``sqpmethod`` iteration per NLP
  (``max_iter=1``, full step, exact Hessian regularised to be convex), the QP
  solved by ``qpsol`` (``"qrqp"`` by default, or ``"osqp"``): the RTI-like peer.

The formulations are those of design §7–9: the same RK4 discretisation with the error
input held, the same costs, thrust limits (exact ``F0``, not linearised), slack
penalties (L1 weight + L2 weight) and the norm constraints **exact** —
``‖d‖_Q̄ ≤ ρ`` as the smooth pair ``dᵀQ̄d ≤ ρ²``, ``ρ ≥ 0`` (equivalent, and
twice differentiable, unlike ``sqrt``) for IPOPT; for the one-iteration SQP
peer the smoothed norm ``sqrt(dᵀQ̄d + ε²) − ε ≤ ρ`` (ε = 1e-6) plus the implied
box ``|d_i| ≤ w_i ρ``, whose linearisation is the one :mod:`sqp_tube.ocp.norms`
uses (see :func:`_norm_rows`). Slack variables are stored scaled by the L1
weight (``s' = 10⁴ s``, the same optimum), as :mod:`sqp_tube.nominal` does:
unscaled, the QP solvers of ``sqpmethod`` return infeasible steps (qrqp: negative
slacks). The closed loop is the same as ours:
``τ = clip(F0(X̃_e, t0) + M U_0)``, the nominal state advanced by the discrete
map, the tube size carried (``S ← S_1``).

CasADi is **not** a dependency of ``sqp_tube``: it is imported when a
controller is built (``pip install sqp_tube[bench]`` or ``pip install casadi``).
The construction time is reported in :attr:`CasadiTubeMPC.build_time_s` and is
not part of any step time.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from sqp_tube.config import TubeMPCConfig
from sqp_tube.discretization import rk4_error_input
from sqp_tube.model import error_state, thrust_offset
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.records import StepRecord
from sqp_tube.steptime import HorizonReference

__all__ = ["CasadiTubeMPC", "import_casadi", "SOLVERS"]

#: Peers this module provides.
SOLVERS = ("ipopt", "sqpmethod")

#: IPOPT settings: deterministic, quiet, capped; warm start from primal and duals.
IPOPT_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.max_iter": 200,
    "ipopt.tol": 1e-8,
    "ipopt.linear_solver": "mumps",
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_mult_bound_push": 1e-6,
    "ipopt.mu_init": 1e-4,
    "print_time": False,
}

_REF_KEYS = ("u_m", "v_m", "r_m", "du_m", "dv_m", "dr_m")


def import_casadi():
    """Import CasADi or raise an ImportError with the install hint."""
    try:
        import casadi
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "the CasADi peer needs casadi: pip install 'sqp_tube[bench]' (or pip install casadi)"
        ) from exc
    return casadi


# ------------------------------------------------------------------ expressions
def _kin(ca, Z, V, r_m):
    """Error dynamics ``f_e(Z, V)`` (design §4) for one stage (SX column vectors)."""
    r_bar = Z[5] + r_m
    return ca.vertcat(Z[1] * r_bar - Z[3], -Z[0] * r_bar - Z[4], -Z[5], V[0], V[1], V[2])


def _rk4(ca, Z, V, r1, r2, r4, h):
    """One RK4 step with V held; ``r_m`` at the start, middle and end (design §7)."""
    k1 = _kin(ca, Z, V, r1)
    k2 = _kin(ca, Z + 0.5 * h * k1, V, r2)
    k3 = _kin(ca, Z + 0.5 * h * k2, V, r2)
    k4 = _kin(ca, Z + h * k3, V, r4)
    return Z + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def _thrust_offset(ca, Z, ref, p: AUVParams):
    """``F0(Z, t)`` (design §5, eq. 10); ``ref`` = (u_m, v_m, r_m, du_m, dv_m, dr_m)."""
    u_m, v_m, r_m, du_m, dv_m, dr_m = ref
    ce, se = ca.cos(Z[2]), ca.sin(Z[2])
    ub = Z[3] + u_m * ce - v_m * se
    vb = Z[4] + u_m * se + v_m * ce
    rb = Z[5] + r_m
    re = Z[5]
    fu = (
        -p.m_y * vb * rb
        + (p.x_u + p.d_u * ca.fabs(ub)) * ub
        + p.m_x * (du_m * ce + u_m * se * re - dv_m * se + v_m * ce * re)
    )
    fv = (
        p.m_x * ub * rb
        + (p.y_v + p.d_v * ca.fabs(vb)) * vb
        + p.m_y * (du_m * se - u_m * ce * re + dv_m * ce + v_m * se * re)
    )
    fr = -(p.m_x - p.m_y) * ub * vb + (p.n_r + p.d_r * ca.fabs(rb)) * rb + p.m_psi * dr_m
    return ca.vertcat(fu, fv, fr)


def _quad(ca, d, W: np.ndarray):
    return ca.mtimes([d.T, ca.DM(W), d])


#: Smoothing of ``‖d‖`` in the SQP form, ``sqrt(dᵀQ̄d + ε²) − ε`` (error below ε).
NORM_EPS = 1e-6


def _norm_rows(ca, d, W: np.ndarray, rho, sqp: bool, rho_positive: bool):
    """Rows (g, lbg, ubg) of ``‖d‖_W ≤ ρ``.

    IPOPT form: ``dᵀWd − ρ² ≤ 0`` (plus ``ρ ≥ 0`` unless ρ is positive by
    construction) — exact and twice differentiable. SQP form (one iteration from
    a shifted guess): ``sqrt(dᵀWd + ε²) − ε ≤ ρ``, whose linearisation is the cut
    along the iterate, plus the box ``|d_i| ≤ w_i ρ`` (``w_i = sqrt((W⁻¹)_ii)``),
    implied by the norm, which keeps the linearised constraint meaningful where
    ``d ≈ 0`` (design §9.3); the squared form linearises into a much weaker cut far
    from the set, and the plain cut is vacuous at ``d = 0``.
    """
    if not sqp:
        g, lbg, ubg = [_quad(ca, d, W) - rho**2], [-np.inf], [0.0]
        if not rho_positive:
            g.append(rho)
            lbg.append(0.0)
            ubg.append(np.inf)
        return g, lbg, ubg
    w = np.sqrt(np.diag(np.linalg.inv(W)))
    g = [ca.sqrt(_quad(ca, d, W) + NORM_EPS**2) - NORM_EPS - rho]
    g += [d - ca.DM(w) * rho, -d - ca.DM(w) * rho]
    n = d.shape[0]
    return g, [-np.inf] * (1 + 2 * n), [0.0] * (1 + 2 * n)


class _Layout:
    """Index ranges of the variables of one NLP (flat vector)."""

    def __init__(self, blocks: list[tuple[str, tuple[int, ...]]]) -> None:
        self.slices: dict[str, tuple[slice, tuple[int, ...]]] = {}
        i = 0
        for name, shape in blocks:
            size = int(np.prod(shape))
            self.slices[name] = (slice(i, i + size), shape)
            i += size
        self.n = i

    def get(self, w: np.ndarray, name: str) -> np.ndarray:
        sl, shape = self.slices[name]
        return w[sl].reshape(shape)

    def put(self, w: np.ndarray, name: str, value) -> None:
        sl, shape = self.slices[name]
        w[sl] = np.broadcast_to(np.asarray(value, dtype=float), shape).ravel()

    def sym(self, ca, x, name: str):
        sl, shape = self.slices[name]
        v = x[sl.start : sl.stop]
        if len(shape) == 1:
            return [v[i] for i in range(shape[0])]
        return [v[k * shape[1] : (k + 1) * shape[1]] for k in range(shape[0])]


class _NLP:
    """One parametric NLP: ``nlpsol`` built once, with its bounds and layout."""

    def __init__(self, ca, x, p, f, g, lbg, ubg, lbx, ubx, layout, solver, options, warm_duals: bool) -> None:
        prob = {"x": x, "p": p, "f": f, "g": g}
        self.warm_duals = warm_duals
        self.solver = ca.nlpsol("peer", solver, prob, options)
        self.lbg, self.ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        self.lbx, self.ubx = np.asarray(lbx, float), np.asarray(ubx, float)
        self.layout = layout
        self.lam_x: np.ndarray | None = None
        self.lam_g: np.ndarray | None = None

    def solve(self, w0: np.ndarray, p: np.ndarray):
        args = {"x0": w0, "p": p, "lbx": self.lbx, "ubx": self.ubx, "lbg": self.lbg, "ubg": self.ubg}
        if self.warm_duals and self.lam_x is not None:
            args["lam_x0"], args["lam_g0"] = self.lam_x, self.lam_g
        t0 = time.perf_counter_ns()
        sol = self.solver(**args)
        wall = (time.perf_counter_ns() - t0) * 1e-9
        stats = self.solver.stats()
        w = np.asarray(sol["x"]).ravel()
        self.lam_x = np.asarray(sol["lam_x"]).ravel()
        self.lam_g = np.asarray(sol["lam_g"]).ravel()
        return w, wall, stats


class CasadiTubeMPC:
    """Problems 1 and 2 of the tube MPC as CasADi NLPs, behind the ``TubeMPC`` interface.

    Parameters
    ----------
    path : sqp_tube.paths.Path
    params : AUVParams, optional
    config : TubeMPCConfig, optional
        Horizons, weights, tube and slack parameters (the QP settings are not used).
    solver : {"ipopt", "sqpmethod"}
        Converged NLPs (IPOPT) or one SQP iteration per step (RTI-like).
    qpsol : str
        QP solver plugin of ``sqpmethod`` (``"qrqp"``, ``"osqp"``, …).

    Attributes
    ----------
    build_time_s : float
        Time to build both NLP solvers (not part of any step).
    last : StepRecord
        ``total_s`` (the whole step), ``p1_qp_wall_s`` / ``p2_qp_wall_s`` (the NLP
        solver calls), iterations, statuses, nominal and tube data.
    """

    def __init__(
        self,
        path: Path,
        params: AUVParams | None = None,
        config: TubeMPCConfig | None = None,
        solver: str = "ipopt",
        qpsol: str = "qrqp",
        warm_duals: bool | None = None,
    ) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        ca = import_casadi()
        self.path = path
        self.params = AUVParams() if params is None else params
        self.config = TubeMPCConfig() if config is None else config
        self.solver_name = solver
        self.warm_duals = (solver == "ipopt") if warm_duals is None else bool(warm_duals)
        self.name = f"casadi-{solver}"
        self.backend_name = "ipopt" if solver == "ipopt" else f"sqpmethod+{qpsol}"
        t0 = time.perf_counter()
        opts = self._options(solver, qpsol)
        self.p1 = self._build_p1(ca, solver, opts)
        self.p2 = self._build_p2(ca, solver, opts)
        self.build_time_s = time.perf_counter() - t0
        self.reset()

    @staticmethod
    def _options(solver: str, qpsol: str) -> dict:
        if solver == "ipopt":
            return dict(IPOPT_OPTIONS)
        qp_opts: dict[str, Any] = {"error_on_fail": False}
        if qpsol == "qrqp":
            qp_opts.update(print_iter=False, print_header=False)
        elif qpsol == "osqp":
            qp_opts.update(
                osqp={
                    "verbose": False,
                    "polish": False,
                    "adaptive_rho_interval": 25,
                    "check_termination": 5,
                    "eps_abs": 1e-5,
                    "eps_rel": 1e-5,
                    "max_iter": 4000,
                },
                warm_start_primal=True,
                warm_start_dual=True,
            )
        return {
            "qpsol": qpsol,
            "qpsol_options": qp_opts,
            "max_iter": 1,
            "max_iter_ls": 0,
            "hessian_approximation": "exact",
            "convexify_strategy": "regularize",
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "error_on_fail": False,
        }

    # -- Problem 1 ----------------------------------------------------------------------
    def _build_p1(self, ca, solver: str, opts: dict) -> _NLP:
        cfg, p, N = self.config, self.params, self.config.n1
        lay = _Layout([("Z", (N + 1, 6)), ("V", (N, 3)), ("s_state", (N + 1,)), ("s_term", (1,))])
        x = ca.SX.sym("w", lay.n)
        par = ca.SX.sym("p", 6 + (2 * N + 1) + 6 * N)
        z0, r_half, refs = par[:6], par[6 : 6 + 2 * N + 1], par[6 + 2 * N + 1 :]
        Z, V = lay.sym(ca, x, "Z"), lay.sym(ca, x, "V")
        kappa = float(cfg.slack_l1)  # slacks stored scaled, s' = κ s, as in sqp_tube (see _slack)
        s = [v / kappa for v in lay.sym(ca, x, "s_state")]
        sf = lay.sym(ca, x, "s_term")[0] / kappa
        f = 0
        g, lbg, ubg = [Z[0] - z0], [0.0] * 6, [0.0] * 6
        lo, hi = cfg.alpha * p.tau_min, cfg.alpha * p.tau_max
        for k in range(N):
            f += cfg.dt * (_quad(ca, Z[k], cfg.Q) + _quad(ca, V[k], cfg.R))
            nxt = _rk4(ca, Z[k], V[k], r_half[2 * k], r_half[2 * k + 1], r_half[2 * k + 2], cfg.dt)
            g.append(Z[k + 1] - nxt)
            lbg += [0.0] * 6
            ubg += [0.0] * 6
            ref_k = [refs[6 * k + j] for j in range(6)]
            g.append(_thrust_offset(ca, Z[k], ref_k, p) + ca.DM(p.mass_matrix_diag) * V[k])
            lbg += list(lo)
            ubg += list(hi)
        f += 0.5 * _quad(ca, Z[N], cfg.terminal_weight)
        sqp, eye = solver == "sqpmethod", np.eye(6)
        rows = [_norm_rows(ca, Z[k], eye, cfg.varsigma + s[k], sqp, True) for k in range(N + 1)]  # ‖Z_k‖ ≤ ς + s_k
        rows.append(_norm_rows(ca, Z[N], eye, cfg.sigma + sf, sqp, True))  # ‖Z_N‖ ≤ σ + s_f
        for gi, lo_i, hi_i in rows:
            g += gi
            lbg += lo_i
            ubg += hi_i
        slacks = ca.vertcat(*s, sf)
        f += cfg.slack_l1 * ca.sum1(slacks) + cfg.slack_l2 * ca.dot(slacks, slacks)
        lbx, ubx = np.full(lay.n, -np.inf), np.full(lay.n, np.inf)
        lay.put(lbx, "s_state", 0.0)
        lay.put(lbx, "s_term", 0.0)
        return _NLP(ca, x, par, f, ca.vertcat(*g), lbg, ubg, lbx, ubx, lay, solver, opts, self.warm_duals)

    # -- Problem 2 ----------------------------------------------------------------------
    def _build_p2(self, ca, solver: str, opts: dict) -> _NLP:
        cfg, p, N = self.config, self.params, self.config.n2
        lay = _Layout(
            [
                ("X", (N + 1, 6)),
                ("U", (N, 3)),
                ("S", (N + 1,)),
                ("gamma", (N,)),
                ("s_tube", (N + 1,)),
                ("s_set", (N + 1,)),
                ("s_term", (6,)),
            ]
        )
        x = ca.SX.sym("w", lay.n)
        npar = 6 + 1 + 6 * (N + 1) + (2 * N + 1) + 6 * N
        par = ca.SX.sym("p", npar)
        x0, s0 = par[:6], par[6]
        zb = par[7 : 7 + 6 * (N + 1)]
        Zb = [zb[6 * k : 6 * k + 6] for k in range(N + 1)]
        r_half = par[7 + 6 * (N + 1) : 7 + 6 * (N + 1) + 2 * N + 1]
        refs = par[7 + 6 * (N + 1) + 2 * N + 1 :]
        X, U = lay.sym(ca, x, "X"), lay.sym(ca, x, "U")
        S, gam = lay.sym(ca, x, "S"), lay.sym(ca, x, "gamma")
        kappa = float(cfg.slack_l1)  # scaled slacks, see _build_p1
        st, ss, sterm = ([v / kappa for v in lay.sym(ca, x, n)] for n in ("s_tube", "s_set", "s_term"))
        mu = cfg.tightening()
        Qb = cfg.Qbar
        f = 0
        g, lbg, ubg = [X[0] - x0, S[0] - s0], [0.0] * 7, [0.0] * 7
        for k in range(N):
            d = X[k] - Zb[k]
            E = ca.vertcat(S[k], gam[k])
            f += cfg.dt * (_quad(ca, d, cfg.Q2) + _quad(ca, U[k], cfg.R2) + _quad(ca, E, cfg.P_tube))
            nxt = _rk4(ca, X[k], U[k], r_half[2 * k], r_half[2 * k + 1], r_half[2 * k + 2], cfg.dt)
            g += [X[k + 1] - nxt, S[k + 1] - S[k] - cfg.dt * gam[k]]
            lbg += [0.0] * 7
            ubg += [0.0] * 7
            ref_k = [refs[6 * k + j] for j in range(6)]
            g.append(_thrust_offset(ca, X[k], ref_k, p) + ca.DM(p.mass_matrix_diag) * U[k])
            lbg += list(p.tau_min)
            ubg += list(p.tau_max)
        sqp = solver == "sqpmethod"
        for k in range(N + 1):
            tube = _norm_rows(ca, X[k] - Zb[k], Qb, S[k] - mu[k] + st[k], sqp, False)  # tightened tube
            xset = _norm_rows(ca, X[k] - Zb[N], Qb, cfg.c + ss[k], sqp, True)  # set 𝕏_e
            for gi, lo_i, hi_i in (tube, xset):
                g += gi
                lbg += lo_i
                ubg += hi_i
        dN = X[N] - Zb[N]
        sv = ca.vertcat(*sterm)
        g += [dN - sv, -dN - sv]  # |X_N − Z̄_N| ≤ s_f
        lbg += [-np.inf] * 12
        ubg += [0.0] * 12
        slacks = ca.vertcat(*st, *ss, sv)
        f += cfg.slack_l1 * ca.sum1(slacks) + cfg.slack_l2 * ca.dot(slacks, slacks)
        lbx, ubx = np.full(lay.n, -np.inf), np.full(lay.n, np.inf)
        lay.put(lbx, "S", 0.0)
        lay.put(ubx, "S", cfg.S_max)
        lay.put(ubx, "gamma", cfg.gamma_max)
        for name in ("s_tube", "s_set", "s_term"):
            lay.put(lbx, name, 0.0)
        self._mu = mu
        return _NLP(ca, x, par, f, ca.vertcat(*g), lbg, ubg, lbx, ubx, lay, solver, opts, self.warm_duals)

    # -- interface ----------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the run (nominal state, tube size, warm starts)."""
        self.nominal_state: np.ndarray | None = None
        self.tube_size = self.config.initial_tube()
        self.last = StepRecord()
        self._w1 = self._w2 = None
        for nlp in (self.p1, self.p2):
            nlp.lam_x = nlp.lam_g = None
        self._t_last: float | None = None

    @staticmethod
    def _ref_params(ref: HorizonReference, n: int) -> np.ndarray:
        grid = ref.grid
        return np.stack([np.asarray(getattr(grid, k), float)[:n] for k in _REF_KEYS], axis=1).ravel()

    def _guess_p1(self, ref: HorizonReference) -> np.ndarray:
        lay, N, cfg = self.p1.layout, self.config.n1, self.config
        w = np.zeros(lay.n)
        r_half = ref.half.r_m
        if self._w1 is None:  # roll-out of the local controller V^L = K Z (design §8)
            Z, V = np.empty((N + 1, 6)), np.empty((N, 3))
            Z[0] = self.nominal_state
            for k in range(N):
                V[k] = cfg.local_gain @ Z[k]
                Z[k + 1] = rk4_error_input(Z[k : k + 1], V[k : k + 1], r_half[2 * k : 2 * k + 3], cfg.dt, False)[0][0]
        else:  # shift; the last stage extended by V^L
            Z, V = lay.get(self._w1, "Z").copy(), lay.get(self._w1, "V").copy()
            Z[:-1], V[:-1] = Z[1:].copy(), V[1:].copy()
            V[-1] = cfg.local_gain @ Z[-2]
            Z[-1] = rk4_error_input(Z[-2:-1], V[-1:], r_half[2 * N - 2 : 2 * N + 1], cfg.dt, False)[0][0]
            s = lay.get(self._w1, "s_state").copy()
            s[:-1] = s[1:].copy()
            lay.put(w, "s_state", s)
            lay.put(w, "s_term", lay.get(self._w1, "s_term"))
        Z[0] = self.nominal_state
        lay.put(w, "Z", Z)
        lay.put(w, "V", V)
        return w

    def _guess_p2(self, z_bar: np.ndarray, v_bar: np.ndarray, x_err: np.ndarray) -> np.ndarray:
        lay, N = self.p2.layout, self.config.n2
        if self._w2 is None:
            w = np.zeros(lay.n)
            lay.put(w, "X", z_bar[: N + 1])
            lay.put(w, "U", v_bar[:N])
            lay.put(w, "S", self.tube_size)
        else:
            w = self._w2.copy()
            for name in ("X", "U", "S", "gamma", "s_tube", "s_set"):
                v = lay.get(w, name).copy()
                v[:-1] = v[1:].copy()
                lay.put(w, name, v)
            X, U, gm = lay.get(w, "X").copy(), lay.get(w, "U").copy(), lay.get(w, "gamma").copy()
            X[N], U[N - 1], gm[N - 1] = z_bar[N], v_bar[N - 1], 0.0
            lay.put(w, "X", X)
            lay.put(w, "U", U)
            lay.put(w, "gamma", gm)
        X = lay.get(w, "X").copy()
        X[0] = x_err
        lay.put(w, "X", X)
        S = lay.get(w, "S").copy()
        S[0] = self.tube_size
        lay.put(w, "S", S)
        return w

    def step(self, t: float, x) -> np.ndarray:
        """One sampling instant: solve Problem 1 then Problem 2; returns the thrust (3,)."""
        t_start = time.perf_counter_ns()
        t = float(t)
        x = np.asarray(x, dtype=float)
        cfg, p = self.config, self.params
        N1, N2 = cfg.n1, cfg.n2
        ref = HorizonReference.evaluate(self.path, t, cfg.dt, N1)
        ref0 = ref.grid.at(0)
        x_err = error_state(x, ref0)
        if self.nominal_state is None:
            self.nominal_state = x_err.copy()
            self.tube_size = cfg.initial_tube()
        rec = StepRecord(t=t)
        # Problem 1
        w1g = self._guess_p1(ref)
        par1 = np.concatenate([self.nominal_state, ref.half.r_m[: 2 * N1 + 1], self._ref_params(ref, N1)])
        w1, wall1, st1 = self.p1.solve(w1g, par1)
        ok1 = bool(np.all(np.isfinite(w1)))
        if not ok1:
            w1, self.p1.lam_x, self.p1.lam_g = w1g, None, None
        self._w1 = w1
        z_bar, v_bar = self.p1.layout.get(w1, "Z"), self.p1.layout.get(w1, "V")
        # Problem 2
        w2g = self._guess_p2(z_bar, v_bar, x_err)
        par2 = np.concatenate(
            [x_err, [self.tube_size], z_bar[: N2 + 1].ravel(), ref.half.r_m[: 2 * N2 + 1], self._ref_params(ref, N2)]
        )
        w2, wall2, st2 = self.p2.solve(w2g, par2)
        ok2 = bool(np.all(np.isfinite(w2)))
        if not ok2:
            w2, self.p2.lam_x, self.p2.lam_g = w2g, None, None
        self._w2 = w2
        lay2 = self.p2.layout
        u0 = lay2.get(w2, "U")[0]
        s_next = float(np.clip(lay2.get(w2, "S")[1], 0.0, cfg.S_max))
        tau = np.clip(thrust_offset(x_err, ref0, p) + p.mass_matrix_diag * u0, p.tau_min, p.tau_max)
        if not np.all(np.isfinite(tau)):
            tau = np.zeros(3)
        # bookkeeping (inside the step time, like ours)
        d = x_err - self.nominal_state
        rec.tau = tau.copy()
        rec.p1_qp_wall_s = rec.p1_qp_solver_s = wall1
        rec.p2_qp_wall_s = rec.p2_qp_solver_s = wall2
        rec.p1_status, rec.p2_status = str(st1.get("return_status", "")), str(st2.get("return_status", ""))
        rec.p1_iterations, rec.p2_iterations = int(st1.get("iter_count", 0)), int(st2.get("iter_count", 0))
        rec.p1_fallback, rec.p2_fallback = not ok1, not ok2
        rec.fallback = not (ok1 and ok2)
        rec.tube_size, rec.tube_size_next = self.tube_size, s_next
        rec.tube_distance = float(math.sqrt(d @ cfg.Qbar @ d))
        rec.tube_violation = rec.tube_distance - self.tube_size
        slacks = np.concatenate(
            [lay2.get(w2, n) for n in ("s_tube", "s_set", "s_term")]
            + [self.p1.layout.get(w1, n) for n in ("s_state", "s_term")]
        )
        kappa = float(cfg.slack_l1)  # stored scaled
        rec.max_slack = float(max(np.max(slacks) / kappa, 0.0))
        excl0 = np.concatenate(
            [
                lay2.get(w2, "s_tube")[1:],
                lay2.get(w2, "s_set")[1:],
                lay2.get(w2, "s_term"),
                self.p1.layout.get(w1, "s_state")[1:],
                self.p1.layout.get(w1, "s_term"),
            ]
        )
        rec.max_slack_excl0 = float(max(np.max(excl0) / kappa, 0.0))
        rec.error_state, rec.nominal_state = x_err, self.nominal_state.copy()
        rec.nominal_plan, rec.nominal_inputs = z_bar.copy(), v_bar.copy()
        rec.ancillary_plan, rec.ancillary_inputs = lay2.get(w2, "X").copy(), lay2.get(w2, "U").copy()
        rec.tube_plan = lay2.get(w2, "S").copy()
        self.nominal_state = rk4_error_input(self.nominal_state[None], v_bar[:1], ref.half.r_m[:3], cfg.dt, False)[0][0]
        self.tube_size = s_next
        self._t_last = t
        rec.total_s = (time.perf_counter_ns() - t_start) * 1e-9
        rec.preparation_s = 0.0
        rec.feedback_s = rec.total_s
        self.last = rec
        return tau
