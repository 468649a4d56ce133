"""Peers a user would pick instead of ``sqp_tube``: the same problems in CasADi, for benchmarks.

Problems 1 and 2 (design §8, §9) as stage-wise parametric NLPs, solved every
step of the same closed loop by IPOPT or fatrop (converged), or by one
``sqpmethod`` iteration with qpOASES, HPIPM or qrqp (RTI). Needs the optional
``bench`` extra (``pip install sqp_tube[bench]``); CasADi is imported when a
peer is built.

:mod:`~sqp_tube.peers.expressions`  model pieces and norm rows as ``SX`` expressions
:mod:`~sqp_tube.peers.ocp`          stage-wise NLP builder (fatrop/HPIPM ordering)
:mod:`~sqp_tube.peers.problems`     Problems 1 and 2 on that builder
:mod:`~sqp_tube.peers.nlp`          one ``nlpsol`` built once, warm-started solves
:mod:`~sqp_tube.peers.converged`    IPOPT and fatrop settings
:mod:`~sqp_tube.peers.rti`          one-iteration ``sqpmethod`` settings
:mod:`~sqp_tube.peers.registry`     the peers by name, availability
:mod:`~sqp_tube.peers.controller`   :class:`CasadiTubeMPC`, the closed-loop controller
"""

from sqp_tube.peers.registry import PEERS, unavailable_reason

__all__ = ["PEERS", "unavailable_reason", "CasadiTubeMPC"]


def __getattr__(name: str):
    if name == "CasadiTubeMPC":
        from sqp_tube.peers.controller import CasadiTubeMPC

        return CasadiTubeMPC
    raise AttributeError(name)
