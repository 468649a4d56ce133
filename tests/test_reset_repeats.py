"""``reset()`` forgets the QP solvers' own state: a second run repeats the first.

OSQP adapts its step size ρ during a run and keeps it; without
:meth:`solvers.QPBackend.reset` a second ``simulate`` of the same controller
started from the first run's last ρ and its thrust differed from a freshly
built controller's by 3.2 N within the first 3 s of paper-w1.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from solvers import get as get_backend
from solvers.faults import FaultInjectingBackend
from sqp_tube import TubeMPC
from sqp_tube.params import AUVParams
from sqp_tube.registry import CONTROLLERS
from sqp_tube.scenarios import paper_w1
from sqp_tube.simulation import simulate

#: Thrust agreement (fraction of each axis' actuator range) of OSQP runs: the solver's
#: KKT refactorisation on reset leaves rounding-level differences (measured 1.7e-10 N).
REPEAT_TOL = 1e-9


def _thrust(controller, scenario) -> np.ndarray:
    return np.array([rec.tau for rec in simulate(controller, scenario).records])


def _range() -> np.ndarray:
    params = AUVParams()
    return np.asarray(params.tau_max) - np.asarray(params.tau_min)


@pytest.mark.parametrize("backend", ["osqp", "clarabel"])
def test_second_run_repeats_a_fresh_controller(backend: str) -> None:
    sc = paper_w1().replace(duration=3.0)
    cfg = sc.controller_config().replace(qp_time_limit=None)  # (the solvers' result, not the machine's speed)
    ctrl = TubeMPC(sc.path, config=cfg, backend=backend)
    first = _thrust(ctrl, sc)
    second = _thrust(ctrl, sc)
    fresh = _thrust(TubeMPC(sc.path, config=cfg, backend=backend), sc)
    np.testing.assert_array_equal(first, fresh)  # (construction is deterministic)
    err = np.max(np.abs(second - fresh) / _range())
    if backend == "clarabel":  # an interior-point solver carries nothing over
        assert err == 0.0
    else:
        assert err <= REPEAT_TOL, f"second run differs by {err:.3g} of the actuator range"


@pytest.mark.parametrize("name", ["mpc1", "mpc2", "lmpc", "mpc3"])
def test_comparison_controller_repeats(name: str) -> None:
    """The comparison controllers share ``ControllerBase.reset`` and the OCP layer — the
    single-problem ones too (their problem is ``problem``, not ``p1`` / ``p2``: its OSQP
    state was not reset, and a second run of mpc1 differed from the first by 0.63 N, lmpc's
    by 0.36 N, mpc3's by 0.085 N within 6 s of paper-w1)."""
    sc = paper_w1().replace(duration=2.0)
    # no wall-clock QP limit: mpc1's first OSQP QP takes 5 700 iterations (38 ms on an idle
    # machine), and the 50 ms default cut it short in one of the two runs on a busy one
    cfg = sc.controller_config().replace(qp_time_limit=None)
    ctrl = CONTROLLERS[name](sc.path, AUVParams(), cfg, "osqp")
    first = _thrust(ctrl, sc)
    second = _thrust(ctrl, sc)
    assert np.max(np.abs(second - first) / _range()) <= REPEAT_TOL


def _qp():
    """A small QP whose first solve makes OSQP adapt ρ (0.1 → 1.23 with these data)."""
    rng = np.random.default_rng(0)
    n, m = 8, 12
    M = rng.standard_normal((n, n))
    P = sp.csc_matrix(np.triu(1e-3 * (M @ M.T + np.eye(n))))
    A = sp.csc_matrix(rng.standard_normal((m, n)))
    q = 100.0 * rng.standard_normal(n)
    return P, q, A, -np.ones(m), np.ones(m)


def test_osqp_reset_restores_rho_and_the_first_solve() -> None:
    P, q, A, l, u = _qp()
    opts = {"adaptive_rho_interval": 5}
    used = get_backend("osqp", **opts)
    used.setup(P, q, A, l, u)
    rho0 = used._ext.get_settings().rho
    first = used.solve()
    assert used._ext.get_settings().rho != pytest.approx(rho0)  # (the QP makes ρ adapt)
    used.solve()
    used.reset()
    assert used._ext.get_settings().rho == rho0
    again = used.solve()
    fresh = get_backend("osqp", **opts)
    fresh.setup(P, q, A, l, u)
    ref = fresh.solve()
    assert again.iterations == ref.iterations == first.iterations
    np.testing.assert_allclose(again.z, ref.z, rtol=0, atol=1e-12)


def test_reset_before_setup_and_through_the_fault_wrapper() -> None:
    backend = get_backend("osqp")
    backend.reset()  # nothing to forget yet: no error
    P, q, A, l, u = _qp()
    wrapped = FaultInjectingBackend(get_backend("osqp", adaptive_rho_interval=5), rate=0.0)
    wrapped.setup(P, q, A, l, u)
    rho0 = wrapped.inner._ext.get_settings().rho
    wrapped.solve()
    wrapped.reset()
    assert wrapped.inner._ext.get_settings().rho == rho0
