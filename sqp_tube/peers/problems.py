"""Problems 1 and 2 (design §8, §9) as stage-wise parametric NLPs (:class:`~sqp_tube.peers.ocp.StagewiseOCP`).

The formulations are the design document's: the RK4 discretisation with the error input
held, the same costs, thrust limits (exact ``F0``, not linearised), slack
penalties (L1 + L2 weight) and the norm constraints exact
(:func:`~sqp_tube.peers.expressions.norm_rows`, form chosen by the caller).
Two equivalent reformulations make the NLPs fit the OCP form of fatrop and HPIPM:

* the initial state is fixed by equal bounds on ``x_0`` (set per solve), not
  by constraint rows — the first rows must be gap-closing;
* the slacks of the last stage are *lifted*: controls ``slack_to_N`` of stage
  ``N−1`` copied into states ``slack_N`` of stage ``N`` (the last stage has no
  controls in HPIPM's form); penalty and ``≥ 0`` bound sit on ``slack_N``.

Slack variables are stored scaled by the L1 weight (``s' = κ s``, the same
optimum), as :mod:`sqp_tube.nominal` does: unscaled, the QP solvers of
``sqpmethod`` return infeasible steps (qrqp: negative slacks).

Parameters of the NLPs (in this order): Problem 1 — ``r_m`` on the half-step
grid (2N+1) and the reference ``(u_m, v_m, r_m, u̇_m, v̇_m, ṙ_m)`` per stage
(6N); Problem 2 — the nominal plan ``Z̄_0 … Z̄_N`` (6(N+1)), then the same.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from sqp_tube.config import TubeMPCConfig
from sqp_tube.params import AUVParams
from sqp_tube.peers.expressions import NormForm, norm_rows, quad, rk4_step, thrust_offset
from sqp_tube.peers.ocp import StagewiseOCP

__all__ = ["PeerProblem", "nominal_problem", "ancillary_problem"]


@dataclasses.dataclass
class PeerProblem:
    """An OCP with its parameter symbol (``p``) and slack scaling."""

    ocp: StagewiseOCP
    p: Any
    kappa: float
    slack_blocks: tuple[str, ...]


def _reference_symbols(ca: Any, par: Any, start: int, N: int) -> tuple[Any, list[list[Any]]]:
    r_half = par[start : start + 2 * N + 1]
    refs = par[start + 2 * N + 1 : start + 2 * N + 1 + 6 * N]
    return r_half, [[refs[6 * k + j] for j in range(6)] for k in range(N)]


def _slack_cost(ca: Any, cfg: TubeMPCConfig, scaled: list[Any]) -> Any:
    s = ca.vertcat(*scaled) / float(cfg.slack_l1)
    return cfg.slack_l1 * ca.sum1(s) + cfg.slack_l2 * ca.dot(s, s)


def nominal_problem(ca: Any, cfg: TubeMPCConfig, p: AUVParams, form: NormForm) -> PeerProblem:
    """Problem 1 (design §8): states ``Z``; controls ``V``, ``s`` (state-set slack, scaled);
    last stage ``Z`` and ``slack_N = (s_N, s_f)``."""
    N, kappa = cfg.n1, float(cfg.slack_l1)
    par = ca.SX.sym("p", 2 * N + 1 + 6 * N)
    r_half, refs = _reference_symbols(ca, par, 0, N)
    ocp = StagewiseOCP(ca, N)
    Z = [ocp.state(k, "Z", 6) for k in range(N + 1)]
    V, s = [], []
    for k in range(N):
        V.append(ocp.control(k, "V", 3))
        s.append(ocp.control(k, "s", 1, lb=0.0))
    lift = ocp.control(N - 1, "slack_to_N", 2)
    sN = ocp.state(N, "slack_N", 2, lb=0.0)
    lo, hi = cfg.alpha * p.tau_min, cfg.alpha * p.tau_max
    eye = np.eye(6)
    for k in range(N):
        nxt = {"Z": rk4_step(ca, Z[k], V[k], r_half[2 * k], r_half[2 * k + 1], r_half[2 * k + 2], cfg.dt)}
        if k == N - 1:
            nxt["slack_N"] = lift
        ocp.dynamics(k, **nxt)
        ocp.constrain(k, "thrust", thrust_offset(ca, Z[k], refs[k], p) + ca.DM(p.mass_matrix_diag) * V[k], lo, hi)
        ocp.constrain(k, "state_set", *norm_rows(ca, Z[k], eye, cfg.varsigma + s[k] / kappa, form, True))
        ocp.add_cost(cfg.dt * (quad(ca, Z[k], cfg.Q) + quad(ca, V[k], cfg.R)))
    ocp.constrain(N, "state_set", *norm_rows(ca, Z[N], eye, cfg.varsigma + sN[0] / kappa, form, True))
    ocp.constrain(N, "terminal", *norm_rows(ca, Z[N], eye, cfg.sigma + sN[1] / kappa, form, True))
    ocp.add_cost(0.5 * quad(ca, Z[N], cfg.terminal_weight))
    ocp.add_cost(_slack_cost(ca, cfg, [*s, sN]))
    ocp.finalize()
    return PeerProblem(ocp, par, kappa, ("s", "slack_N"))


def ancillary_problem(ca: Any, cfg: TubeMPCConfig, p: AUVParams, form: NormForm) -> PeerProblem:
    """Problem 2 (design §9): states ``X``, ``S``; controls ``U``, ``gamma``, ``s_tube``,
    ``s_set`` (scaled slacks); last stage ``X``, ``S`` and
    ``slack_N = (s_tube_N, s_set_N, s_f (6))``."""
    N, kappa = cfg.n2, float(cfg.slack_l1)
    par = ca.SX.sym("p", 6 * (N + 1) + 2 * N + 1 + 6 * N)
    Zb = [par[6 * k : 6 * k + 6] for k in range(N + 1)]
    r_half, refs = _reference_symbols(ca, par, 6 * (N + 1), N)
    mu = cfg.tightening()
    ocp = StagewiseOCP(ca, N)
    X, S = [], []
    for k in range(N + 1):
        X.append(ocp.state(k, "X", 6))
        S.append(ocp.state(k, "S", 1, lb=0.0, ub=cfg.S_max))
    U, gam, st, ss = [], [], [], []
    for k in range(N):
        U.append(ocp.control(k, "U", 3))
        gam.append(ocp.control(k, "gamma", 1, ub=cfg.gamma_max))
        st.append(ocp.control(k, "s_tube", 1, lb=0.0))
        ss.append(ocp.control(k, "s_set", 1, lb=0.0))
    lift = ocp.control(N - 1, "slack_to_N", 8)
    sN = ocp.state(N, "slack_N", 8, lb=0.0)
    st.append(sN[0])
    ss.append(sN[1])
    s_f = sN[2:8] / kappa
    Qb = cfg.Qbar
    for k in range(N):
        nxt = {
            "X": rk4_step(ca, X[k], U[k], r_half[2 * k], r_half[2 * k + 1], r_half[2 * k + 2], cfg.dt),
            "S": S[k] + cfg.dt * gam[k],
        }
        if k == N - 1:
            nxt["slack_N"] = lift
        ocp.dynamics(k, **nxt)
        ocp.constrain(
            k, "thrust", thrust_offset(ca, X[k], refs[k], p) + ca.DM(p.mass_matrix_diag) * U[k], p.tau_min, p.tau_max
        )
        d = X[k] - Zb[k]
        E = ca.vertcat(S[k], gam[k])
        ocp.add_cost(cfg.dt * (quad(ca, d, cfg.Q2) + quad(ca, U[k], cfg.R2) + quad(ca, E, cfg.P_tube)))
    for k in range(N + 1):
        ocp.constrain(k, "tube", *norm_rows(ca, X[k] - Zb[k], Qb, S[k] - mu[k] + st[k] / kappa, form, False))
        ocp.constrain(k, "set", *norm_rows(ca, X[k] - Zb[N], Qb, cfg.c + ss[k] / kappa, form, True))
    dN = X[N] - Zb[N]
    ocp.constrain(N, "terminal", ca.vertcat(dN - s_f, -dN - s_f), -np.inf, 0.0)  # |X_N − Z̄_N| ≤ s_f
    ocp.add_cost(_slack_cost(ca, cfg, [*st[:N], *ss[:N], sN]))
    ocp.finalize()
    return PeerProblem(ocp, par, kappa, ("s_tube", "s_set", "slack_N"))
