"""Peer implementations that users would pick instead of ``sqp_tube``, for benchmarks.

:mod:`sqp_tube.peers.casadi_nlp` — Problems 1 and 2 as NLPs in CasADi (IPOPT, or
one ``sqpmethod`` iteration); needs the optional ``bench`` extra
(``pip install sqp_tube[bench]``), imported lazily.
"""
