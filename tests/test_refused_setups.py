"""No silent failure, at construction and per step: setups that cannot work are refused
with an error naming the field and the limit; timing mistakes are errors or flagged;
a failing path in hold mode is reported as the path's, and a long hold gives way."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import solvers
from sqp_tube import AUVParams, ControllerDegraded, TubeMPC, TubeMPCConfig, model, paths, scenarios
from sqp_tube.ancillary import P2_CLARABEL_OPTIONS, P2_OSQP_OPTIONS
from sqp_tube.baselines import ErrorModelMPC
from sqp_tube.baselines.config import ErrorModelMPCConfig
from sqp_tube.feasibility import RK4_REAL_STABILITY, fastest_mode
from sqp_tube.nominal import P1_OSQP_OPTIONS

PARAMS = AUVParams()
W1 = scenarios.paper_w1()


def x0(path=W1.path):
    return model.vehicle_state(np.array([0.8, 0.8, 0, 0, 0, 0]), path.reference(0.0))


# ----------------------------------------------------------- refused at construction
def test_sampling_interval_too_long_for_the_model_names_dt_and_the_limit():
    lam, _ = fastest_mode(W1.path, PARAMS, 60.0)
    limit = RK4_REAL_STABILITY / lam
    assert 0.4 < limit < 0.5  # |λ| = 6.2 1/s: the heading rate's quadratic damping
    with pytest.raises(ValueError, match=r"TubeMPCConfig\.dt = 1 s is too long.*dt ≤ 2\.785/\|λ\| = 0\.44"):
        TubeMPC(W1.path, PARAMS, W1.controller_config().replace(dt=1.0))
    TubeMPC(W1.path, PARAMS, W1.controller_config().replace(dt=0.4, n2=2, n1=2))  # below the limit: accepted


def test_disturbance_bound_beyond_the_thrust_margin_names_omega_bar():
    with pytest.raises(ValueError, match=r"TubeMPCConfig\.omega_bar\[0\] = 1e\+06 exceeds .* at most 1442"):
        TubeMPC(W1.path, PARAMS, W1.controller_config().replace(omega_bar=[1e6] * 3))
    # the paper's ω̄2 exceeds (1 − α) F_max = 400 N in sway (700 N) and is accepted: the
    # necessary bound is what the feed-forward leaves, 1716 N
    w2 = scenarios.paper_w2()
    TubeMPC(w2.path, PARAMS, w2.controller_config())


@pytest.mark.parametrize("backend", ["clarabel", "osqp"])
def test_time_limit_shorter_than_one_solve_names_qp_time_limit(backend):
    # 1 µs: shorter than any solve of the first QP (5 OSQP iterations take 0.13-0.15 ms here,
    # and a 0.1 ms limit was accepted in a fast phase of a CI machine)
    with pytest.raises(ValueError, match=rf"TubeMPCConfig\.qp_time_limit = 1e-06 s is shorter .* on {backend}"):
        TubeMPC(W1.path, PARAMS, W1.controller_config().replace(qp_time_limit=1e-6), backend=backend)


def test_qp_options_checked_against_the_backends_own_settings():
    with pytest.raises(TypeError, match=r"qp_options\['max_iter'\]: OSQP setting 'max_iter' takes a int, got 'a lot'"):
        TubeMPC(W1.path, PARAMS, TubeMPCConfig(qp_options={"max_iter": "a lot"}), backend="osqp")
    with pytest.raises(ValueError, match=r"qp_options: unknown OSQP setting 'rhoo'; known: .*\brho\b"):
        TubeMPC(W1.path, PARAMS, TubeMPCConfig(qp_options={"rhoo": 0.1}), backend="osqp")
    with pytest.raises(TypeError, match=r"qp_options\['tol_feas'\]: Clarabel setting 'tol_feas' takes a float"):
        TubeMPC(W1.path, PARAMS, TubeMPCConfig(qp_options={"tol_feas": "tight"}), backend="clarabel")
    with pytest.raises(ValueError, match=r"unknown Clarabel setting 'nope'"):
        ErrorModelMPC(W1.path, PARAMS, ErrorModelMPCConfig(qp_options={"nope": 1}), backend="clarabel")
    ok = TubeMPC(W1.path, PARAMS, TubeMPCConfig(qp_options={"rho": 0.2, "alpha": 1.5}), backend="osqp")
    # the user's options reach both problems, over the library's own per-problem ones
    assert ok.p1.ws.backend.settings.options == {**P1_OSQP_OPTIONS, "rho": 0.2, "alpha": 1.5}
    assert ok.p2.ws.backend.settings.options == {**P2_OSQP_OPTIONS, "rho": 0.2, "alpha": 1.5}
    # the same for Clarabel: Problem 2's refinement tolerance, under the user's options
    tight = {"iterative_refinement_reltol": 1e-10}
    ok = TubeMPC(W1.path, PARAMS, TubeMPCConfig(qp_options=tight), backend="clarabel")
    assert ok.p1.ws.backend.settings.options == tight
    assert ok.p2.ws.backend.settings.options == {**P2_CLARABEL_OPTIONS, **tight}
    built = ok.p2.ws.backend._settings()
    assert built.iterative_refinement_reltol == 1e-10
    assert built.iterative_refinement_abstol == P2_CLARABEL_OPTIONS["iterative_refinement_abstol"] == 1e-7
    default = TubeMPC(W1.path, PARAMS, backend="clarabel")
    assert default.p2.ws.backend._settings().iterative_refinement_reltol == 1e-7
    assert default.p1.ws.backend._settings().iterative_refinement_reltol == 1e-9  # (MPC_DEFAULTS)


@pytest.mark.parametrize("backend", [None, 3, 2.5])
def test_backend_of_a_wrong_type_is_a_type_error_naming_it(backend):
    with pytest.raises(TypeError, match=rf"backend must be a back-end name .* got {type(backend).__name__}"):
        TubeMPC(W1.path, PARAMS, backend=backend)


def test_feedforward_check_over_the_runs_duration_names_the_failing_time():
    """A path that speeds up after the mission's 20 s (x_m = t + c (t − 20)⁴ beyond): its
    feed-forward surge thrust leaves α F_max after 20 s. Checked over the default 60 s it is
    refused, naming the time; built for a 20 s run it is accepted and runs."""
    c = 5e-4

    def fn(t):
        t = np.asarray(t, dtype=float)
        s = np.maximum(t - 20.0, 0.0)
        z = np.zeros_like(t)
        return (np.array([t + c * s**4, np.sin(t)]), np.array([1 + 4 * c * s**3, np.cos(t)]),
                np.array([12 * c * s**2, -np.sin(t)]), np.array([24 * c * s + z, -np.cos(t)]))

    mission = paths.FromFunction(fn, name="mission")
    with pytest.raises(ValueError, match=r"F0\[u\] = .* at t = 2\d\.\d+ s is outside alpha"):
        TubeMPC(mission, PARAMS)
    ctrl = TubeMPC(mission, PARAMS, duration=20.0)
    assert np.all(np.isfinite(ctrl.step(0.0, x0(mission))))
    with pytest.raises(ValueError, match="duration must be positive"):
        TubeMPC(mission, PARAMS, duration=0.0)


# --------------------------------------------------------------------- sampling times
@pytest.mark.parametrize("t1", [5.0, 0.137, 0.05])
def test_off_grid_time_is_a_value_error_naming_t_and_the_expected_time(t1):
    ctrl = TubeMPC(W1.path, PARAMS, W1.controller_config())
    ctrl.step(0.0, x0())
    with pytest.raises(ValueError, match=rf"t = {t1:g} s is off the sampling grid: expected t = 0\.1 s"):
        ctrl.step(t1, x0())
    ctrl.step(0.1, x0())  # the rejected step left no trace
    assert not ctrl.last.off_grid and not ctrl.last.fallback


def test_prepare_then_feedback_at_another_time_is_refused_or_flagged():
    ctrl = TubeMPC(W1.path, PARAMS, W1.controller_config())
    ctrl.step(0.0, x0())
    ctrl.prepare(0.1)
    with pytest.raises(ValueError, match=r"t = 0\.3 s is off the sampling grid"):
        ctrl.feedback(0.3, x0())
    free = TubeMPC(W1.path, PARAMS, W1.controller_config().replace(on_time_gap="reanchor"))
    free.step(0.0, x0())
    free.prepare(0.2)  # off the grid too, accepted
    free.feedback(0.1, x0())  # on the grid, but not the prepared time
    assert free.last.reprepared and not free.last.off_grid
    free.prepare(0.2)
    free.feedback(0.2, x0())
    assert not free.last.reprepared and not free.last.off_grid


def test_reanchor_restarts_the_nominal_from_the_measurement_and_flags_the_step():
    cfg = W1.controller_config().replace(on_time_gap="reanchor")
    ctrl = TubeMPC(W1.path, PARAMS, cfg)
    ctrl.step(0.0, x0())
    x = model.vehicle_state(np.array([0.3, -0.2, 0.1, 0, 0, 0]), W1.path.reference(5.0))
    tau = ctrl.step(5.0, x)
    rec = ctrl.last
    assert rec.off_grid and not rec.fallback and np.all(np.isfinite(tau))
    np.testing.assert_allclose(rec.nominal_state, model.error_state(x, W1.path.reference(5.0)), atol=1e-12)
    assert ctrl.expected_time == pytest.approx(5.1)


def test_comparison_controllers_check_the_grid_too():
    ctrl = ErrorModelMPC(W1.path, PARAMS, ErrorModelMPCConfig.from_tube_config(W1.controller_config()))
    ctrl.step(0.0, x0())
    with pytest.raises(ValueError, match=r"t = 5 s is off the sampling grid: expected t = 0\.1 s"):
        ctrl.step(5.0, x0())


# ------------------------------------------------------------------- paths in hold mode
def _turns_nan(at: float):
    def fn(t):
        t = np.asarray(t, dtype=float)
        bad = np.where(t >= at, np.nan, 0.0)
        z = np.zeros_like(t)
        return (np.array([t + bad, np.sin(t)]), np.array([1 + z, np.cos(t)]), np.array([z, -np.sin(t)]),
                np.array([z, -np.cos(t)]))

    return paths.FromFunction(fn, name=f"nan-from-{at:g}s")


def test_failing_path_in_hold_mode_is_the_paths_fault_and_a_long_hold_escalates():
    """The path turns NaN at 2 s (its horizon reaches it from t = 1.3 s): the held steps say
    "bad path", not "bad measurement"; after hold_limit_s (1 s here) the held thrust gives
    way to zero thrust, with one warning."""
    path = _turns_nan(2.0)
    cfg = W1.controller_config().replace(on_bad_measurement="hold", hold_limit_s=1.0)
    ctrl = TubeMPC(path, PARAMS, cfg, duration=1.9)
    x = x0(path)
    taus, recs = [], []
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        for k in range(40):
            taus.append(ctrl.step(0.1 * k, x))
            recs.append(ctrl.last)
    msgs = [str(w.message) for w in rec if issubclass(w.category, ControllerDegraded)]
    first_bad = next(k for k, r in enumerate(recs) if r.fallback)
    assert first_bad == 13  # t = 1.3 s: the horizon [1.3, 2.0] s reaches the NaN
    held = recs[first_bad:]
    assert all(r.fallback_reason.startswith("bad path: path reference") for r in held)
    assert not any(r.bad_measurement for r in held)
    # held for 10 steps (1 s), then zero thrust
    for j, r in enumerate(held, start=1):
        if j * cfg.dt <= cfg.hold_limit_s + 1e-9:
            np.testing.assert_array_equal(taus[first_bad + j - 1], taus[first_bad - 1])
        else:
            np.testing.assert_array_equal(taus[first_bad + j - 1], np.zeros(3))
            assert "zero thrust" in r.fallback_reason
    assert sum("thrust held for" in s for s in msgs) == 1
    assert sum("fell back at t = 1.3 s (bad path" in s for s in msgs) == 1
    assert "check the path" in msgs[0]


def test_path_that_turns_nan_inside_the_runs_duration_is_refused_naming_the_time():
    path = _turns_nan(65.0)
    with pytest.raises(ValueError, match=r"path cannot be evaluated at t = 65 s \(checked over \[0, 70\] s"):
        TubeMPC(path, PARAMS, duration=70.0)
    TubeMPC(path, PARAMS)  # the default 60 s do not reach it: in hold mode the run holds there (above)


def test_hold_limit_counts_consecutive_holds_only():
    ctrl = TubeMPC(W1.path, PARAMS, W1.controller_config().replace(on_bad_measurement="hold", hold_limit_s=0.25))
    tau0 = ctrl.step(0.0, x0())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ControllerDegraded)
        held = [ctrl.step(0.1, np.full(6, np.nan)) for _ in range(2)]  # 0.2 s ≤ 0.25 s
        ctrl.step(0.1, x0())  # a good step resets the count
        held += [ctrl.step(0.2, np.full(6, np.nan)) for _ in range(3)]  # the third: 0.3 s > 0.25 s
    np.testing.assert_array_equal(held[0], tau0)
    np.testing.assert_array_equal(held[1], tau0)
    assert not np.array_equal(held[2], np.zeros(3)) and not np.array_equal(held[3], np.zeros(3))
    np.testing.assert_array_equal(held[4], np.zeros(3))


# ---------------------------------------------------------------------- back-ends
def test_available_backends_pass_the_self_check_and_quadprog_does_not():
    names = solvers.available()
    assert "clarabel" in names and "osqp" in names
    for name in names:
        assert solvers.self_check(name) is None
    if "qpsolvers:quadprog" in solvers.available(include_failing=True):
        assert "qpsolvers:quadprog" not in names
        assert "numerical_error" in solvers.failing()["qpsolvers:quadprog"]


def test_backends_listed_as_available_run_the_paper_scenario_without_fallback():
    """Every back-end solvers.available() lists runs 3 s of paper-w1 without a fallback
    (and without a ControllerDegraded warning)."""
    from sqp_tube.simulation import simulate

    sc = W1.replace(duration=3.0)
    for name in solvers.available():
        ctrl = TubeMPC(sc.path, PARAMS, sc.controller_config(), backend=name)
        with warnings.catch_warnings():
            warnings.simplefilter("error", ControllerDegraded)
            m = simulate(ctrl, sc, progress=False).metrics()
        assert m["fallbacks"] == 0 and ctrl.health.fallbacks == 0, name
