"""Solver settings of the RTI peers: one CasADi ``sqpmethod`` iteration per problem and step.

``max_iter = 1`` with a full step (``max_iter_ls = 0``), the exact Hessian of
the Lagrangian regularised to be convex, warm-started from the shifted previous
solution and multipliers (:class:`~sqp_tube.peers.nlp.ParametricNLP`): the
closest CasADi gets to real-time iterations. As in :class:`sqp_tube.TubeMPC`, a
cold start (the first step) takes ``cold_start_iterations`` line-searched SQP
iterations instead, and so does Problem 1 after a plan that left its sets
(``nominal_reiterate_tol``). The QP solver is one of
``qpoases`` (dense active set), ``hpipm`` (the OCP-structured interior point of
acados, given the stage dimensions) and ``qrqp`` (CasADi's own active set).
"""

from __future__ import annotations

from typing import Any

from sqp_tube.peers.ocp import StagewiseOCP

__all__ = ["QP_SOLVERS", "rti_options", "qp_options"]

#: QP solvers of the RTI peers.
QP_SOLVERS = ("qpoases", "hpipm", "qrqp")


def qp_options(qpsol: str, ocp: StagewiseOCP) -> dict[str, Any]:
    """``qpsol_options`` of ``sqpmethod`` for ``qpsol``: quiet, no exception on failure;
    HPIPM gets the OCP dimensions (``N``, ``nx``, ``nu``, ``ng``)."""
    if qpsol not in QP_SOLVERS:
        raise ValueError(f"qpsol must be one of {QP_SOLVERS}, got {qpsol!r}")
    opts: dict[str, Any] = {"error_on_fail": False}
    if qpsol == "qrqp":
        opts.update(print_iter=False, print_header=False, print_info=False)
    elif qpsol == "qpoases":
        opts.update(printLevel="none")
    else:
        opts.update(ocp.dims.hpipm())
    return opts


def rti_options(qpsol: str, ocp: StagewiseOCP, iterations: int = 1) -> dict[str, Any]:
    """``nlpsol("sqpmethod")`` options of one RTI iteration with ``qpsol`` (full step);
    ``iterations > 1``: the cold start's SQP, ``iterations`` at most, with line search."""
    if not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"iterations must be a positive int, got {iterations!r}")
    return {
        "qpsol": qpsol,
        "qpsol_options": qp_options(qpsol, ocp),
        "max_iter": iterations,
        "max_iter_ls": 0 if iterations == 1 else 3,
        "hessian_approximation": "exact",
        "convexify_strategy": "regularize",
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "print_time": False,
        "error_on_fail": False,
        "record_time": True,
    }
