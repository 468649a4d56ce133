"""Acceptance 6b: FaultInjectingBackend injects at the asked rate; each mode does what it says."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.qp import backend_params

import solvers
from solvers.base import QPStatus
from solvers.faults import FAULT_MODES, FaultInjectingBackend, InjectedFault
from solvers.problems import mpc_qp
from sqp_tube.ocp.qp import QPWorkspace

CASE = mpc_qp(0, horizon=3, n_soft=2)


def _wrapped(rate: float, modes=FAULT_MODES, seed: int = 0) -> FaultInjectingBackend:
    inner = solvers.get("osqp", eps_abs=1e-4, eps_rel=1e-4)
    backend = FaultInjectingBackend(inner, rate=rate, modes=modes, seed=seed)
    backend.setup(*CASE.data())
    return backend


def _run(backend: FaultInjectingBackend, solves: int) -> list[str | None]:
    seen = []
    for _ in range(solves):
        try:
            backend.solve()
        except InjectedFault:
            pass
        seen.append(backend.last_fault)
    return seen


@pytest.mark.parametrize("rate", [0.0, 0.1, 0.3, 1.0])
def test_rate(rate: float):
    backend = _wrapped(rate)
    solves = 400
    _run(backend, solves)
    share = backend.faults / solves
    assert abs(share - rate) <= 3 * np.sqrt(rate * (1 - rate) / solves) + 1e-12
    assert sum(backend.counts.values()) == backend.faults


def test_deterministic_given_seed():
    a, b, c = _wrapped(0.4, seed=5), _wrapped(0.4, seed=5), _wrapped(0.4, seed=6)
    assert _run(a, 50) == _run(b, 50)
    assert _run(a, 50) != _run(c, 50)


def test_enabled_switch():
    backend = _wrapped(1.0)
    backend.enabled = False
    for _ in range(10):
        assert backend.solve().status.usable
    assert backend.faults == 0
    backend.enabled = True
    _run(backend, 5)
    assert backend.faults == 5


def test_modes_do_what_they_say():
    expected = {
        "infeasible": QPStatus.PRIMAL_INFEASIBLE,
        "nan": QPStatus.NUMERICAL_ERROR,
        "nan_solved": QPStatus.SOLVED,
        "time_limit": QPStatus.TIME_LIMIT,
        "max_iter": QPStatus.MAX_ITER,
    }
    clean = _wrapped(0.0).solve()
    for mode, status in expected.items():
        res = _wrapped(1.0, modes=(mode,)).solve()
        assert res.status is status
        if mode in ("infeasible", "nan", "nan_solved"):
            assert np.all(np.isnan(res.z))
        else:  # the "last iterate" is the inner solve's finite z
            assert np.allclose(res.z, clean.z)
    assert QPStatus.SOLVED.usable  # nan_solved is the lying solver callers must catch
    with pytest.raises(InjectedFault):
        _wrapped(1.0, modes=("exception",)).solve()
    assert issubclass(InjectedFault, RuntimeError)


def test_default_modes_exclude_nan_solved():
    backend = FaultInjectingBackend(solvers.get("osqp"), rate=0.5)
    assert "nan_solved" not in backend.modes
    assert set(backend.modes) == {"exception", "infeasible", "nan", "time_limit", "max_iter"}


@pytest.mark.parametrize("name", backend_params(("osqp", "clarabel", "qpsolvers:piqp")))
def test_delegates(name: str):
    inner = solvers.get(name)
    backend = FaultInjectingBackend(inner, rate=0.0)
    assert backend.stateful == inner.stateful and backend.supports_cones == inner.supports_cones
    backend.setup(*CASE.data())
    assert (backend.n, backend.m) == (CASE.n, CASE.m)
    backend.update(q=CASE.q * 1.01)
    backend.warm_start(z=np.zeros(CASE.n))
    res = backend.solve()
    ref = solvers.get(name)
    ref.setup(CASE.P, CASE.q * 1.01, CASE.A, CASE.l, CASE.u)
    assert np.allclose(res.z, ref.solve().z, atol=1e-3)


def test_validation():
    inner = solvers.get("osqp")
    with pytest.raises(ValueError, match="rate"):
        FaultInjectingBackend(inner, rate=1.5)
    with pytest.raises(ValueError, match="modes"):
        FaultInjectingBackend(inner, rate=0.1, modes=("bogus",))
    with pytest.raises(ValueError, match="modes"):
        FaultInjectingBackend(inner, rate=0.1, modes=())
    with pytest.raises(TypeError):
        FaultInjectingBackend(object(), rate=0.1)  # type: ignore[arg-type]


@pytest.mark.parametrize("mode", ["infeasible", "nan", "nan_solved", "time_limit", "max_iter"])
def test_a_fault_is_never_a_checked_finite_result(mode: str):
    """The inner OSQP back-end marks its arrays checked finite (``QPResult.finite``); a fault
    that replaces them must clear the mark, so that the workspace checks them itself and
    never takes the lying solver's NaN plan (``nan_solved``) as usable."""
    assert solvers.get("osqp") is not None
    clean = _wrapped(0.0).solve()
    assert clean.finite
    res = _wrapped(1.0, modes=(mode,)).solve()
    assert not res.finite
    inner = solvers.get("osqp", eps_abs=1e-4, eps_rel=1e-4)
    ws = QPWorkspace(CASE.P, CASE.A, FaultInjectingBackend(inner, rate=1.0, modes=(mode,), seed=0))
    ws.P_data[:], ws.A_data[:], ws.q[:], ws.l[:], ws.u[:] = CASE.P.data, CASE.A.data, CASE.q, CASE.l, CASE.u
    ws.setup()
    info = ws.solve()
    assert not info.usable
    if mode in ("infeasible", "nan", "nan_solved"):
        assert info.z is None
