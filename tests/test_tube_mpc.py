"""TubeMPC: Remark 4, fixed structure (no sparse matrices per step), timing fields,
fallback on failing QPs, warm-start shifts."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import solvers
from solvers.faults import FaultInjectingBackend
from sqp_tube import AUVParams, model, paths
from sqp_tube.config import TubeMPCConfig
from sqp_tube.controller import TubeMPC
from sqp_tube.disturbances import Omega1
from sqp_tube.plant import Plant

PARAMS = AUVParams()
X0_ERR = np.array([0.8, 0.8, 0.0, 0.0, 0.0, 0.0])


def closed_loop(ctrl, steps, disturbance=None, x_err0=X0_ERR, dt=0.1, on_step=None):
    path = ctrl.path
    plant = Plant(PARAMS, disturbance or Omega1(), substeps=10)
    x = model.vehicle_state(x_err0, path.reference(0.0))
    taus, recs = [], []
    for k in range(steps):
        if on_step is not None:
            on_step(k, ctrl)
        t = k * dt
        tau = ctrl.step(t, x)
        taus.append(tau.copy())
        recs.append(ctrl.last)
        x = plant.step(x, tau, t, dt)
    return np.array(taus), recs


@pytest.mark.parametrize("norm_mode", ["linearized", "soc"])
def test_remark4_problem1_costs_nothing_at_origin(norm_mode):
    """Remark 4: with the nominal and its plan at the origin, Problem 1 costs ~0."""
    path = paths.Sinusoid()
    cfg = TubeMPCConfig(norm_mode=norm_mode)
    ctrl = TubeMPC(path, PARAMS, cfg, backend="clarabel")
    x = model.vehicle_state(np.zeros(6), path.reference(0.0))
    plant = Plant(PARAMS, None, substeps=10)
    for k in range(5):
        tau = ctrl.step(0.1 * k, x)
        x = plant.step(x, tau, 0.1 * k, 0.1)
        rec = ctrl.last
        # vs ~7 at the paper's initial error; what is left is the slacks' L1 term at the
        # QP tolerance (the interior point keeps cone slacks strictly inside: ~3e-6)
        assert rec.nominal_cost < cfg.qp_eps_abs
        assert np.max(np.abs(rec.nominal_inputs)) < 1e-5
        assert np.max(np.abs(rec.nominal_plan)) < 1e-5
    # the vehicle stays near the path; not exactly, since it holds the thrust while the
    # prediction holds the error input (SPEC §7: prediction_hold="error_input")
    assert np.max(np.abs(ctrl.last.error_state)) < 0.05


SPARSE_CONSTRUCTORS = [
    "csc_matrix",
    "csr_matrix",
    "coo_matrix",
    "lil_matrix",
    "dok_matrix",
    "bsr_matrix",
    "dia_matrix",
    "csc_array",
    "csr_array",
    "coo_array",
    "lil_array",
    "dok_array",
    "bsr_array",
    "dia_array",
]


@pytest.mark.parametrize("backend", ["osqp", "clarabel"])
def test_step_builds_no_sparse_matrix_and_fills_every_timing(monkeypatch, backend):
    ctrl = TubeMPC(paths.Sinusoid(), PARAMS, TubeMPCConfig(), backend=backend)
    calls = []

    def forbid(name):
        def _raise(*a, **k):
            calls.append(name)
            raise AssertionError(f"scipy.sparse.{name} called in a controller step")

        return _raise

    import scipy.sparse._compressed as _c  # noqa: F401  (constructors live on the classes)

    for name in SPARSE_CONSTRUCTORS:
        if hasattr(sp, name):
            cls = getattr(sp, name)
            monkeypatch.setattr(cls, "__init__", forbid(name))
    for prob in (ctrl.p1, ctrl.p2):
        monkeypatch.setattr(prob.ws.backend, "setup", forbid("backend.setup"))
    closed_loop(ctrl, 25)  # (past the first step's look-ahead: the last step solves Problem 1 itself)
    assert calls == []
    rec = ctrl.last
    assert not rec.p1_ahead
    for field in (
        "preparation_s",
        "feedback_s",
        "total_s",
        "p1_preparation_s",
        "p1_feedback_s",
        "p1_qp_wall_s",
        "p1_qp_solver_s",
        "p2_preparation_s",
        "p2_feedback_s",
        "p2_qp_wall_s",
        "p2_qp_solver_s",
    ):
        if rec.p1_lq and field.startswith("p1_qp"):  # (no back-end: p1_lq_solve)
            assert getattr(rec, field) == 0.0 and rec.p1_iterations == 0, field
            continue
        if rec.p2_lq and field.startswith("p2_qp"):  # (no back-end: p2_lq_solve)
            assert getattr(rec, field) == 0.0 and rec.p2_iterations == 0, field
            continue
        assert getattr(rec, field) > 0.0, field
    assert rec.total_s >= rec.feedback_s
    assert rec.p2_qp_wall_s <= rec.p2_feedback_s


def test_fallback_flags_step_keeps_thrust_safe_and_recovers():
    made = []

    def factory():
        b = FaultInjectingBackend(solvers.get("clarabel"), rate=1.0, seed=len(made))
        b.enabled = False
        made.append(b)
        return b

    ctrl = TubeMPC(paths.Sinusoid(), PARAMS, TubeMPCConfig(), backend=factory)
    ctrl.p2.use_interior_point(False)  # (so that Problem 2's QPs reach the faulty back-end)

    def schedule(k, _ctrl):
        for b in made:
            b.enabled = 30 <= k < 45

    taus, recs = closed_loop(ctrl, 150, on_step=schedule)
    flags = np.array([r.fallback for r in recs])
    assert flags[30:45].all() and not flags[:30].any() and not flags[46:].any()
    assert np.all(np.isfinite(taus))
    assert np.all(taus <= PARAMS.tau_max + 1e-9) and np.all(taus >= PARAMS.tau_min - 1e-9)
    assert sum(b.faults for b in made) >= 15
    err = np.array([r.error_state for r in recs])
    assert np.max(np.abs(err[120:, :3])) < 0.3  # tracking recovered after the faults
    assert recs[31].fallback_reason  # the record says why


def test_bad_input_raises_named_errors():
    ctrl = TubeMPC(paths.Sinusoid(), PARAMS, TubeMPCConfig(), backend="clarabel")
    x = model.vehicle_state(X0_ERR, paths.Sinusoid().reference(0.0))
    with pytest.raises(ValueError, match="x"):
        ctrl.step(0.0, x[:5])
    with pytest.raises(ValueError, match="finite"):
        ctrl.step(0.0, np.r_[x[:5], np.nan])
    ctrl.step(0.0, x)
    with pytest.raises(ValueError, match="t must increase"):
        ctrl.step(0.0, x)


def test_hold_mode_returns_last_safe_thrust():
    cfg = TubeMPCConfig(on_bad_measurement="hold")
    ctrl = TubeMPC(paths.Sinusoid(), PARAMS, cfg, backend="clarabel")
    x = model.vehicle_state(X0_ERR, paths.Sinusoid().reference(0.0))
    tau0 = ctrl.step(0.0, x)
    tau1 = ctrl.step(0.1, np.full(6, np.nan))
    assert np.array_equal(tau0, tau1)
    assert ctrl.last.bad_measurement and ctrl.last.fallback


def test_config_rejects_inconsistent_settings():
    with pytest.raises(ValueError, match="N2"):
        TubeMPCConfig(n1=5, n2=7)
    with pytest.raises(ValueError, match="positive definite"):
        TubeMPCConfig(Q=-np.eye(6))
    with pytest.raises(ValueError, match="sigma"):
        TubeMPCConfig(sigma=0.0)
    with pytest.raises(ValueError, match="alpha"):
        TubeMPCConfig(alpha=1.5)
    weak = AUVParams(f_u_max=10.0)
    with pytest.raises(ValueError, match="feed-forward"):
        TubeMPC(paths.Sinusoid(), weak, TubeMPCConfig())


def test_initial_tube_auto_matches_spec():
    assert TubeMPCConfig().initial_tube() == pytest.approx(0.586, abs=5e-3)
    cfg2 = TubeMPCConfig(alpha=0.8, omega_bar=[180.0, 700.0, 40.0])
    assert cfg2.initial_tube() == pytest.approx(1.716, abs=5e-3)
    assert TubeMPCConfig(initial_tube_size=0.0).initial_tube() == 0.0


def test_prepare_feedback_split_equals_step():
    """Calling prepare() then feedback() gives the same thrust as step()."""
    path = paths.Sinusoid()
    a = TubeMPC(path, PARAMS, TubeMPCConfig(), backend="clarabel")
    b = TubeMPC(path, PARAMS, TubeMPCConfig(), backend="clarabel")
    plant = Plant(PARAMS, Omega1(), substeps=10)
    x = model.vehicle_state(X0_ERR, path.reference(0.0))
    for k in range(15):
        t = 0.1 * k
        ta = a.step(t, x)
        if k > 0:
            b.prepare()
        tb = b.feedback(t, x)
        np.testing.assert_allclose(ta, tb, rtol=1e-7, atol=1e-6)
        x = plant.step(x, ta, t, 0.1)
    assert b.last.preparation_s > 0 and b.last.feedback_s > 0


def test_long_fault_burst_falls_back_to_local_feedback_and_stays_bounded():
    """When Problem 2 keeps failing past its horizon, the shifted plan is used up:
    the fallback switches to U = V̄_0 + K (X̃ − Z̄_0) around the nominal."""
    made = []

    def factory():
        b = FaultInjectingBackend(solvers.get("clarabel"), rate=1.0, seed=len(made), modes=("max_iter",))
        b.enabled = False
        made.append(b)
        return b

    ctrl = TubeMPC(paths.Sinusoid(), PARAMS, TubeMPCConfig(), backend=factory)
    ctrl.p2.use_interior_point(False)  # (so that Problem 2's QPs reach the faulty back-end)

    def schedule(k, _ctrl):
        made[1].enabled = 30 <= k < 90  # Problem 2 only

    taus, recs = closed_loop(ctrl, 150, on_step=schedule)
    err = np.array([r.error_state for r in recs])
    assert all(r.p2_fallback for r in recs[30:90])
    assert np.all(taus <= PARAMS.tau_max + 1e-9) and np.all(taus >= PARAMS.tau_min - 1e-9)
    # measured: 0.92 m/rad with the local feedback; replaying the stale plan alone drifts to 3.1
    assert np.max(np.abs(err[30:90, :3])) < 1.5
    assert np.max(np.abs(err[130:, :3])) < 0.3


@pytest.mark.parametrize("backend", ["osqp", "clarabel"])
def test_the_record_times_the_back_ends_data_updates(backend):
    """``qp_update_s`` is the increase of the back-ends' ``update_wall_s`` over the step
    (positive where a back-end solved: its new matrices are sent; zero where the Riccati
    solves or the compiled interior points took both problems: nothing is sent), part of the step's time; the updates of
    ``initialize()`` are not the first step's."""
    ctrl = TubeMPC(paths.Sinusoid(), config=TubeMPCConfig(), backend=backend)
    # Problem 1's and 2's and the cold start's solvers' (a step may re-iterate with them)
    backends = ctrl._qp_backends()
    assert backends[:2] == (ctrl.p1.ws.backend, ctrl.p2.ws.backend) and len(backends) >= 3
    x = model.vehicle_state(X0_ERR, ctrl.path.reference(0.0))
    ctrl.initialize(0.0, x)
    plant = Plant(PARAMS, Omega1(), substeps=10)
    for k in range(6):
        before = sum(b.update_wall_s for b in backends)
        tau = ctrl.step(k * 0.1, x)
        rec = ctrl.last
        assert rec.qp_update_s == pytest.approx(sum(b.update_wall_s for b in backends) - before, abs=1e-12)
        # (k = 0: Problem 1 is initialize()'s; the interior points send nothing either)
        if (rec.p2_lq or rec.p2_ipm) and (rec.p1_lq or rec.p1_ipm or rec.p1_ahead or k == 0):
            assert rec.qp_update_s == 0.0
        else:
            assert rec.qp_update_s > 0.0
        if k > 0:  # (the first record's Problem 1 times are initialize()'s)
            assert rec.qp_update_s + rec.p1_qp_wall_s + rec.p2_qp_wall_s < rec.total_s
        x = plant.step(x, tau, k * 0.1, 0.1)
    assert ctrl.history.column("qp_update_s")[-1] == rec.qp_update_s
