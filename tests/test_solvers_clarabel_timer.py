"""Clarabel's time limit stays per solve over long runs.

Clarabel 0.11 checks ``time_limit`` against a timer that accumulates over all
solves of one solver object; without the back-end's rebuild, a 100k-step run
with a 50 ms limit reported ``time_limit`` on every solve after ~45 000 solves.
"""

from __future__ import annotations

import pytest

import solvers
from solvers.problems import mpc_qp

pytest.importorskip("clarabel")


def test_time_limit_does_not_run_out_over_many_solves():
    qp = mpc_qp(seed=0)
    # 4 ms (solves take ~0.6 ms): the accumulated timer (~1 µs per solve) would use it up
    # after ~4000 solves, and the last ~2000 of these 6000 would all report time_limit
    backend = solvers.get("clarabel", time_limit=4e-3)
    backend.setup(qp.P, qp.q, qp.A, qp.l, qp.u)
    statuses = [backend.solve().status.value for _ in range(6000)]
    # without the rebuild every one of the last ~2000 solves reports time_limit; with it, only
    # solves that a busy machine delays past 4 ms do (a few, or some hundreds under heavy load)
    assert statuses[-1000:].count("time_limit") < 500
    assert backend.rebuilds >= 1
    ref = solvers.get("clarabel")
    ref.setup(qp.P, qp.q, qp.A, qp.l, qp.u)
    z_ref = ref.solve().z
    # a solve that a busy machine delays past 4 ms is cut short (above): the first that is not
    # is the unlimited solver's solution
    solved = next((r for r in (backend.solve() for _ in range(50)) if r.status.value == "solved"), None)
    assert solved is not None
    assert abs(solved.z - z_ref).max() < 1e-6
