"""The peers by name: what each one solves with, and whether it can run here.

========== ================================ =============== ==========
name       solver                           norm rows       converged
========== ================================ =============== ==========
ipopt      IPOPT (MUMPS)                    squared         yes
fatrop     fatrop (structure detection)     squared         yes
rti-…      ``sqpmethod`` ``max_iter = 1``   smoothed + box  no (RTI)
           with qpOASES / HPIPM / qrqp
========== ================================ =============== ==========

(norm rows: :func:`sqp_tube.peers.expressions.norm_rows`.)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from sqp_tube.peers import converged, rti
from sqp_tube.peers.expressions import NormForm
from sqp_tube.peers.ocp import StagewiseOCP

__all__ = ["PEERS", "Peer", "get", "import_casadi", "unavailable_reason"]


def import_casadi() -> Any:
    """Import CasADi or raise an ImportError with the install hint."""
    try:
        import casadi
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "the CasADi peers need casadi: pip install 'sqp_tube[bench]' (or pip install casadi)"
        ) from exc
    return casadi


@dataclasses.dataclass(frozen=True)
class Peer:
    """One peer: ``nlpsol`` plugin, its options for an OCP, and the norm form."""

    name: str
    plugin: str
    qpsol: str | None
    form: NormForm
    options: Callable[[StagewiseOCP], dict[str, Any]]
    description: str
    #: Options of the cold-start solver (``ocp, iterations -> options``), RTI peers only.
    cold_options: Callable[[StagewiseOCP, int], dict[str, Any]] | None = None

    @property
    def converged(self) -> bool:
        """Solves each NLP to convergence (not one SQP iteration)."""
        return self.plugin != "sqpmethod"

    @property
    def backend_name(self) -> str:
        return self.plugin if self.qpsol is None else f"{self.plugin}+{self.qpsol}"


def _rti(qpsol: str) -> Peer:
    return Peer(
        f"rti-{qpsol}",
        "sqpmethod",
        qpsol,
        "smoothed",
        lambda ocp: rti.rti_options(qpsol, ocp),
        f"one sqpmethod iteration, QP {qpsol}",
        lambda ocp, iterations: rti.rti_options(qpsol, ocp, iterations),
    )


#: Every peer, in report order.
PEERS: dict[str, Peer] = {
    "ipopt": Peer("ipopt", "ipopt", None, "squared", converged.ipopt_options, "IPOPT to tol 1e-8"),
    "fatrop": Peer("fatrop", "fatrop", None, "squared", converged.fatrop_options, "fatrop to tol 1e-8"),
    **{f"rti-{q}": _rti(q) for q in rti.QP_SOLVERS},
}


def get(name: str) -> Peer:
    """The peer called ``name`` (ValueError naming the known ones otherwise)."""
    try:
        return PEERS[name]
    except KeyError:
        raise ValueError(f"unknown peer {name!r}; known: {', '.join(PEERS)}") from None


def unavailable_reason(name: str) -> str | None:
    """Why peer ``name`` cannot run on this machine, or None if its plugins are present."""
    peer = get(name)
    try:
        ca = import_casadi()
    except ImportError as exc:
        return str(exc)
    if not ca.has_nlpsol(peer.plugin):
        return f"this CasADi ({ca.__version__}) has no nlpsol plugin {peer.plugin!r}"
    if peer.qpsol is not None and not ca.has_conic(peer.qpsol):
        return f"this CasADi ({ca.__version__}) has no QP plugin {peer.qpsol!r}"
    return None
