"""One parametric NLP solver built once and re-solved from a warm start every step."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from sqp_tube.peers.problems import PeerProblem

__all__ = ["ParametricNLP", "SolveResult"]


class SolveResult:
    """Primal solution, wall time of the solver call, CasADi's time and statistics."""

    __slots__ = ("w", "wall_s", "solver_s", "status", "iterations", "success", "finite")

    def __init__(self, w: np.ndarray, wall_s: float, stats: dict[str, Any]) -> None:
        self.w = w
        self.wall_s = wall_s
        #: CasADi's own wall time of the call (``t_wall_total``; the wall time if absent).
        self.solver_s = float(stats.get("t_wall_total", wall_s))
        self.status = str(stats.get("return_status", ""))
        self.iterations = int(stats.get("iter_count", 0))
        self.success = bool(stats.get("success", False))
        self.finite = bool(np.all(np.isfinite(w)))


class ParametricNLP:
    """``nlpsol`` of one :class:`~sqp_tube.peers.problems.PeerProblem`, with its bounds.

    Parameters
    ----------
    ca : module
        ``casadi``.
    problem : PeerProblem
    plugin : str
        ``nlpsol`` plugin (``"ipopt"``, ``"fatrop"``, ``"sqpmethod"``).
    options : dict
        Options of the plugin.
    cold_options : dict, optional
        Options of a second solver of the same NLP for cold starts
        (``solve(..., cold=True)``; RTI peers: several SQP iterations).

    Notes
    -----
    Every solve takes a primal guess and, when the previous solve succeeded, the
    previous multipliers (``lam_x0``, ``lam_g0``) shifted one stage with the
    problem's block layout (:meth:`~sqp_tube.peers.ocp.StagewiseOCP.shift`).
    """

    def __init__(
        self,
        ca: Any,
        problem: PeerProblem,
        plugin: str,
        options: dict[str, Any],
        cold_options: dict[str, Any] | None = None,
    ) -> None:
        ocp = problem.ocp
        nlp = {"x": ocp.x, "p": problem.p, "f": ocp.cost, "g": ocp.g}
        self.problem = problem
        self.solver = ca.nlpsol("peer", plugin, nlp, options)
        self.cold_solver = None if cold_options is None else ca.nlpsol("peer_cold", plugin, nlp, cold_options)
        self.lbx0, self.ubx0 = ocp.lbx.copy(), ocp.ubx.copy()
        self.lam_x: np.ndarray | None = None
        self.lam_g: np.ndarray | None = None

    def forget(self) -> None:
        """Drop the multipliers (the next solve starts from zero duals)."""
        self.lam_x = self.lam_g = None

    def solve(self, w0: np.ndarray, p: np.ndarray, fixed: dict[str, np.ndarray], cold: bool = False) -> SolveResult:
        """Solve from ``w0`` with parameters ``p``; ``fixed`` = blocks of stage 0 fixed by
        equal bounds (the initial state); ``cold`` uses the cold-start solver if there is one."""
        ocp = self.problem.ocp
        lbx, ubx = self.lbx0.copy(), self.ubx0.copy()
        for name, value in fixed.items():
            sl = ocp.x_index[(name, 0)]
            lbx[sl] = ubx[sl] = value
        args = {"x0": w0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": ocp.lbg, "ubg": ocp.ubg}
        if self.lam_x is not None:
            args["lam_x0"] = ocp.shift(self.lam_x, ocp.x_index)
            args["lam_g0"] = ocp.shift(self.lam_g, ocp.g_index)
        t0 = time.perf_counter_ns()
        solver = self.cold_solver if (cold and self.cold_solver is not None) else self.solver
        sol = solver(**args)
        wall = (time.perf_counter_ns() - t0) * 1e-9
        res = SolveResult(np.asarray(sol["x"]).ravel(), wall, solver.stats())
        if res.finite:
            self.lam_x = np.asarray(sol["lam_x"]).ravel()
            self.lam_g = np.asarray(sol["lam_g"]).ravel()
        else:
            self.forget()
        return res
