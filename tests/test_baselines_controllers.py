"""The comparison controllers MPC1, MPC2, LMPC, MPC3 (SPEC §12) in closed loop: the paper's
scenarios on both native back-ends, the step records, the contraction constraint, the
ESO in the loop, the fallback contract, the TubeMPC interface."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import solvers
from solvers.faults import FaultInjectingBackend
from sqp_tube import model, paths, scenarios
from sqp_tube.baselines import (
    AncillaryTubeNMPC,
    AncillaryTubeNMPCConfig,
    ErrorModelMPC,
    ErrorModelMPCConfig,
    LyapunovMPC,
    LyapunovMPCConfig,
    LyapunovMPCESO,
    LyapunovMPCESOConfig,
)
from sqp_tube.config import TubeMPCConfig
from sqp_tube.disturbances import Constant
from sqp_tube.params import AUVParams
from sqp_tube.plant import Plant
from sqp_tube.registry import CONTROLLERS as FACTORIES
from sqp_tube.simulation import simulate

PARAMS = AUVParams()
NAMES = ("mpc1", "mpc2", "mpc3", "lmpc")
CLASSES = {"mpc1": ErrorModelMPC, "mpc2": AncillaryTubeNMPC, "mpc3": LyapunovMPCESO, "lmpc": LyapunovMPC}
DURATION = 5.0


def build(name, scenario, backend="clarabel", **changes):
    config = scenario.controller_config(TubeMPCConfig(**changes))
    return FACTORIES[name](scenario.path, PARAMS, config, backend)


_RUNS: dict = {}


def run(name, scenario_name, backend):
    """One 5 s closed-loop run per (controller, scenario, back-end), cached for the module,
    without the wall-clock QP limit: these runs judge the solvers' results, and MPC1's first
    OSQP QP takes 5 700 ADMM iterations (19-38 ms here), near the 50 ms default."""
    key = (name, scenario_name, backend)
    if key not in _RUNS:
        sc = scenarios.get(scenario_name).replace(duration=DURATION)
        ctrl = build(name, sc, backend, qp_time_limit=None)
        _RUNS[key] = (ctrl, simulate(ctrl, sc))
    return _RUNS[key]


# Measured over the 5 s runs (t ≥ 2 s), with margin: the LMPC family tracks position to
# millimetres (Q = 1e5 on position), MPC2 like the tube MPC, MPC1 loosest (soft terminal
# set of radius 0.33 instead of a terminal equality).
POSITION_BOUND = {"mpc1": 0.35, "mpc2": 0.2, "mpc3": 0.03, "lmpc": 0.05}


@pytest.mark.parametrize("scenario_name", ["paper-w1", "paper-w2"])
@pytest.mark.parametrize("name", NAMES)
def test_paper_scenarios_with_clarabel_no_fallback_thrust_in_limits(name, scenario_name):
    ctrl, res = run(name, scenario_name, "clarabel")
    m = res.metrics()
    # norm_mode "auto": exact cones on Clarabel for the controllers with norm constraints
    assert res.controller == name and res.backend == ("clarabel+soc" if name in ("mpc1", "mpc2") else "clarabel")
    assert m["fallbacks"] == 0 and m["thrust_within_limits"]
    assert np.all(np.isfinite(res.thrust))
    assert set(m["p1_status_counts"]) == {"solved"}
    if name == "mpc2":
        assert set(m["p2_status_counts"]) == {"solved"}
    late = res.all_times >= 2.0
    assert np.max(np.abs(res.error_states[late, :2])) < POSITION_BOUND[name]
    assert np.max(np.abs(res.error_states[late, 2])) < 0.45
    # the record's error state is the measured one (SPEC §3)
    for k in (0, 17, 49):
        np.testing.assert_allclose(res.records[k].error_state, res.error_states[k], atol=1e-12)


@pytest.mark.parametrize("scenario_name", ["paper-w1", "paper-w2"])
@pytest.mark.parametrize("name", NAMES)
def test_paper_scenarios_with_osqp(name, scenario_name):
    """OSQP: no fallback, except MPC2's nominal Problem 1 on its cold first step (ADMM
    needs > 4000 iterations there, as for the tube MPC's Problem 1; a false
    primal-infeasibility certificate under ω2). The ancillary problem never fails."""
    ctrl, res = run(name, scenario_name, "osqp")
    m = res.metrics()
    assert m["thrust_within_limits"] and np.all(np.isfinite(res.thrust))
    flagged = np.nonzero(res.columns["fallback"])[0]
    if name == "mpc2":
        assert set(flagged.tolist()) <= {0}
        assert not np.any(res.columns["p2_fallback"])
    else:
        assert flagged.size == 0


@pytest.mark.parametrize("name", NAMES)
def test_step_record_is_filled_like_tube_mpc(name):
    ctrl, res = run(name, "paper-w1", "clarabel")
    rec = res.records[-1]
    for field in ("preparation_s", "feedback_s", "total_s", "p1_preparation_s", "p1_feedback_s", "p1_qp_wall_s"):
        assert getattr(rec, field) > 0.0, field
    assert rec.total_s >= rec.feedback_s and rec.p1_iterations > 0 and rec.p1_status == "solved"
    assert rec.t == pytest.approx(DURATION - 0.1) and rec.tau.shape == (3,)
    assert not res.has_tube  # no tube size: no containment metric
    assert len(ctrl.history) == res.n_steps
    if name == "mpc2":
        assert rec.p2_qp_wall_s > 0.0 and rec.p2_status == "solved" and rec.p2_feedback_s > 0.0
        assert np.all(np.isfinite(res.nominal_states))
        np.testing.assert_allclose(res.nominal_states[0], scenarios.PAPER_INITIAL_ERROR)
        assert rec.ancillary_plan.shape == (8, 6) and rec.nominal_plan.shape == (8, 6)
    else:
        assert rec.p2_status == "" and rec.p2_qp_wall_s == 0.0
        assert np.all(np.isnan(res.nominal_states))
    if name == "mpc1":
        assert rec.nominal_plan.shape == (8, 6)
        np.testing.assert_allclose(rec.nominal_plan[0], rec.error_state)  # X_0 = measurement


@pytest.mark.parametrize("backend", ["clarabel", "osqp"])
@pytest.mark.parametrize("scenario_name", ["paper-w1", "paper-w2"])
@pytest.mark.parametrize("name", ["lmpc", "mpc3"])
def test_contraction_constraint_holds_at_every_step(name, scenario_name, backend):
    """V̇(x, τ_0) ≤ V̇(x, τ_a) for the applied thrust at every step (projection after the QP);
    the QP's own solution violates it at most by the solver tolerance (measured over
    20 s: Clarabel never, −5e-4 at worst; OSQP ≤ 6e-3 against |V̇| ~ 1–3000)."""
    ctrl, res = run(name, scenario_name, backend)
    log = ctrl.contraction_log
    assert len(log) == res.n_steps
    vdot, vdot_aux = log.column("vdot"), log.column("vdot_aux")
    scale = 1.0 + np.abs(vdot_aux)
    assert np.all(log.column("violation") <= 1e-9 * scale)
    assert np.all(vdot <= vdot_aux + 1e-9 * scale)
    assert np.max(log.column("violation_qp")) < 0.05
    assert np.all(vdot_aux < 0.0)  # τ_a (saturated) decreases V along the model
    assert ctrl.max_contraction_violation <= 1e-9 * np.max(scale)
    V = log.column("V")
    assert V[-1] < 0.01 * V[0]


def test_contraction_constraint_is_binding():
    """Without the constraint the same LMPC violates V̇(x, τ_0) ≤ V̇(x, τ_a) on some steps."""
    sc = scenarios.get("paper-w1").replace(duration=DURATION)
    ctrl = LyapunovMPC(sc.path, PARAMS, LyapunovMPCConfig(contraction=False))
    simulate(ctrl, sc)
    assert np.sum(ctrl.contraction_log.column("violation") > 1e-6) >= 3


def test_eso_in_the_loop_estimates_a_constant_current():
    """MPC3 on a straight line with a known constant disturbance: the estimate is within
    5 % of it after 4.74/ω_o + one interval (1.68 s at ω_o = 3 rad/s; measured 1.6 s) and
    the prediction with d̂ keeps the vehicle on the path."""
    path = paths.Line()
    d = np.array([150.0, -300.0, 20.0])
    ctrl = LyapunovMPCESO(path, PARAMS, LyapunovMPCESOConfig())
    plant = Plant(PARAMS, Constant(d), substeps=10)
    x = model.vehicle_state(np.zeros(6), path.reference(0.0))
    for k in range(50):
        tau = ctrl.step(0.1 * k, x)
        x = plant.step(x, tau, 0.1 * k, 0.1)
    t = ctrl.estimate_log.column("t")
    rel = np.abs(ctrl.estimate_log.column("d_hat") - d) / np.abs(d)
    worst = rel.max(axis=1)
    settle = t[np.nonzero(worst > 0.05)[0][-1] + 1]
    assert settle <= 4.74 / ctrl.config.observer_bandwidth + 0.1 + 1e-9
    assert np.max(rel[t >= 3.0]) < 0.01
    np.testing.assert_allclose(ctrl.disturbance_estimate, d, rtol=0.01)
    assert np.max(np.abs(model.error_state(x, path.reference(5.0))[:2])) < 0.01


@pytest.mark.parametrize("name", NAMES)
def test_fallback_flags_keeps_thrust_safe_and_recovers(name):
    made = []

    def factory():
        b = FaultInjectingBackend(solvers.get("clarabel"), rate=1.0, seed=len(made))
        b.enabled = False
        made.append(b)
        return b

    path = paths.Sinusoid()
    ctrl = FACTORIES[name](path, PARAMS, TubeMPCConfig(), factory)
    plant = Plant(PARAMS, None, substeps=10)
    x = model.vehicle_state(np.array(scenarios.PAPER_INITIAL_ERROR), path.reference(0.0))
    taus, flags, errs = [], [], []
    for k in range(60):
        for b in made:
            b.enabled = 15 <= k < 30
        tau = ctrl.step(0.1 * k, x)
        taus.append(tau)
        flags.append(ctrl.last.fallback)
        errs.append(ctrl.last.error_state)
        if 15 <= k < 30:
            assert ctrl.last.fallback_reason
        x = plant.step(x, tau, 0.1 * k, 0.1)
    taus, flags, errs = np.array(taus), np.array(flags), np.array(errs)
    assert flags[15:30].all() and not flags[:15].any() and not flags[31:].any()
    assert np.all(np.isfinite(taus))
    assert np.all(taus <= PARAMS.tau_max) and np.all(taus >= PARAMS.tau_min)
    assert sum(b.faults for b in made) >= 15
    assert np.max(np.abs(errs[50:, :2])) < 0.3  # tracking recovered


@pytest.mark.parametrize("name", NAMES)
def test_prepare_then_feedback_equals_step_and_reset_repeats_the_run(name):
    sc = scenarios.get("paper-w1")
    a, b = build(name, sc), build(name, sc)
    plant = Plant(PARAMS, sc.disturbance, substeps=10)
    x = sc.initial_state()
    first = []
    for k in range(8):
        t = 0.1 * k
        ta = a.step(t, x)
        if k > 0:
            b.prepare()
        tb = b.feedback(t, x)
        np.testing.assert_allclose(ta, tb, rtol=1e-7, atol=1e-6)
        first.append(ta)
        x = plant.step(x, ta, t, 0.1)
    assert b.last.preparation_s > 0.0 and b.last.feedback_s > 0.0
    a.reset()
    x = sc.initial_state()
    for k in range(8):
        tau = a.step(0.1 * k, x)
        np.testing.assert_allclose(tau, first[k], rtol=1e-9, atol=1e-7)
        x = plant.step(x, tau, 0.1 * k, 0.1)


SPARSE_CONSTRUCTORS = ("csc_matrix", "csr_matrix", "coo_matrix", "csc_array", "csr_array", "coo_array")


@pytest.mark.parametrize("backend", ["clarabel", "osqp"])
@pytest.mark.parametrize("name", NAMES)
def test_steps_build_no_sparse_matrix_and_no_backend_setup(monkeypatch, name, backend):
    sc = scenarios.get("paper-w1")
    ctrl = build(name, sc, backend)
    calls = []

    def forbid(label):
        def _raise(*a, **k):
            calls.append(label)
            raise AssertionError(f"{label} called in a controller step")

        return _raise

    for cname in SPARSE_CONSTRUCTORS:
        monkeypatch.setattr(getattr(sp, cname), "__init__", forbid(cname))
    problems = [ctrl.p1, ctrl.p2] if name == "mpc2" else [ctrl.problem]
    for prob in problems:
        monkeypatch.setattr(prob.ws.backend, "setup", forbid("backend.setup"))
    plant = Plant(PARAMS, sc.disturbance, substeps=10)
    x = sc.initial_state()
    for k in range(5):
        tau = ctrl.step(0.1 * k, x)
        x = plant.step(x, tau, 0.1 * k, 0.1)
    assert calls == []


def test_full_sqp_converges_the_lmpc_nlp():
    """sqp_iterations > 1: the merit line search drives the NLP's dynamics defects
    (``_nlp_rows``) to ~0 and stops early once converged (measured: 1e-12 from the
    second step on; the cold first step, thrust saturated, is left at 3e-2 after 15)."""
    sc = scenarios.get("paper-w1")
    ctrl = LyapunovMPC(sc.path, PARAMS, LyapunovMPCConfig(sqp_iterations=15, sqp_tol=1e-9, qp_time_limit=None))
    plant = Plant(PARAMS, sc.disturbance, substeps=10)
    x = sc.initial_state()
    p = ctrl.problem
    for k in range(8):
        tau = ctrl.step(0.1 * k, x)
        if k >= 3:
            assert p.constraint_violation(p.z) < 1e-8
        x = plant.step(x, tau, 0.1 * k, 0.1)
    assert 1 < ctrl.last.p1_sqp_iterations < 15


def test_bad_input_and_hold_mode():
    sc = scenarios.get("paper-w1")
    ctrl = build("lmpc", sc)
    x = sc.initial_state()
    with pytest.raises(ValueError, match="x"):
        ctrl.step(0.0, x[:5])
    ctrl.step(0.0, x)
    with pytest.raises(ValueError, match="t must increase"):
        ctrl.step(0.0, x)
    held = build("mpc1", sc, on_bad_measurement="hold")
    tau0 = held.step(0.0, x)
    tau1 = held.step(0.1, np.full(6, np.nan))
    assert np.array_equal(tau0, tau1) and held.last.bad_measurement and held.last.fallback


def test_interface_names_and_backends():
    sc = scenarios.get("paper-w2")
    for name in NAMES:
        ctrl = build(name, sc, "osqp")
        assert isinstance(ctrl, CLASSES[name])
        assert ctrl.name == name and ctrl.backend_name == "osqp"
        assert ctrl.path is sc.path and ctrl.params is PARAMS and ctrl.config.dt == 0.1
    assert build("mpc1", sc, norm_mode="soc").backend_name == "clarabel+soc"
    with pytest.raises(ValueError, match="cones"):
        build("mpc2", sc, "osqp", norm_mode="soc")
    with pytest.raises(ValueError, match="back-end instances"):
        ErrorModelMPC(sc.path, backend=[solvers.get("clarabel"), solvers.get("clarabel")])
    with pytest.raises(NotImplementedError):
        build("mpc1", sc, prediction_hold="thrust")
    with pytest.raises(TypeError, match="config"):
        LyapunovMPC(sc.path, config=ErrorModelMPCConfig())
    with pytest.raises(TypeError, match="path"):
        ErrorModelMPC("sinusoid")


def test_configs_hold_spec_defaults_and_take_the_scenario_settings():
    lm = LyapunovMPCConfig()
    assert lm.horizon == 5
    np.testing.assert_array_equal(np.diag(lm.Q), [1e5, 1e5, 1e3, 1e2, 1e2, 1e2])
    np.testing.assert_array_equal(lm.R, 1e-4 * np.eye(3))
    np.testing.assert_array_equal(np.diag(lm.Q_f), [1e3, 1e3, 1e2, 10, 10, 10])
    for gain in (lm.Lambda, lm.K_p, lm.K_d):
        np.testing.assert_array_equal(gain, np.eye(3))
    assert LyapunovMPCESOConfig().observer_bandwidth == 3.0
    e1 = ErrorModelMPCConfig()
    assert e1.horizon == 7 and e1.sigma == 0.33 and e1.problem_config().alpha == 1.0
    tube2 = scenarios.get("paper-w2").controller_config()
    assert AncillaryTubeNMPCConfig.from_tube_config(tube2).alpha == 0.8
    assert ErrorModelMPCConfig.from_tube_config(tube2).problem_config().alpha == 1.0  # MPC1: α = 1
    assert AncillaryTubeNMPCConfig().n2 == 7 and np.array_equal(AncillaryTubeNMPCConfig().R2, 0.1 * np.eye(3))
    with pytest.raises(ValueError, match="LyapunovMPCConfig.R must be positive definite"):
        LyapunovMPCConfig(R=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="horizon"):
        ErrorModelMPCConfig(horizon=0)
    with pytest.raises(ValueError, match="N2"):
        AncillaryTubeNMPCConfig(n1=5, n2=7)
    with pytest.raises(ValueError, match="observer_bandwidth"):
        LyapunovMPCESOConfig(observer_bandwidth=-3.0)
    with pytest.raises(TypeError, match="no field"):
        lm.replace(nonsense=1)
    assert lm.replace(horizon=8).horizon == 8
