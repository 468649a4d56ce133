"""Controllers and back-ends that are dropped are given back to the collector.

A budgeted controller freezes the heap at construction (``sqp_tube.budget.freeze_heap``),
and Clarabel's solver holds a Python termination callback under a per-solve limit. Either
could keep a dropped object alive for the rest of the process — in a campaign, a benchmark
or a test session that builds hundreds of controllers.
"""

from __future__ import annotations

import gc
import weakref

import numpy as np

import solvers
from solvers.base import QPStatus
from solvers.problems import mpc_qp
from sqp_tube import TubeMPC
from sqp_tube.scenarios import paper_w1


def test_a_clarabel_back_end_with_a_time_limit_is_collected_when_dropped():
    case = mpc_qp(0)
    backend = solvers.get("clarabel")
    backend.setup(*case.data())
    backend.set_time_limit(0.05)  # the termination callback on our clock
    res = backend.solve()
    assert res.status is QPStatus.SOLVED and np.all(np.isfinite(res.z))
    ref = weakref.ref(backend)
    del backend, res
    gc.collect()
    assert ref() is None


def test_the_deadline_still_stops_a_clarabel_solve_after_a_rebuild():
    """The callback that replaced the bound method stops the solve at the deadline, also
    on a solver rebuilt with the limit kept."""
    case = mpc_qp(0)
    backend = solvers.get("clarabel", eps_abs=1e-12, eps_rel=1e-12, max_iter=10**6)
    backend.setup(*case.data())
    backend.set_time_limit(0.0)
    assert backend.solve().status is QPStatus.TIME_LIMIT
    backend._build_solver()
    assert backend.solve().status is QPStatus.TIME_LIMIT
    backend.set_time_limit(1.0)
    assert backend.solve().status.usable


def test_a_dropped_budgeted_controller_is_not_kept_frozen():
    """A controller in a reference cycle (here: an attribute holding its own bound method,
    as a benchmark's wrapper does) is collected once the next budgeted controller is built,
    although the first one's construction froze it."""
    sc = paper_w1()
    cfg = sc.controller_config().replace(step_budget=0.02)
    first = TubeMPC(sc.path, config=cfg, backend="clarabel")
    first.loop_step = first.step  # a cycle: only the collector can free it
    ref = weakref.ref(first)
    del first
    second = TubeMPC(sc.path, config=cfg, backend="clarabel")
    gc.collect()
    assert ref() is None
    assert gc.get_freeze_count() > 0  # the live one is frozen again
    u = second.step(0.0, sc.initial_state())
    assert np.all(np.isfinite(u))
