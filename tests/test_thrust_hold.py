"""The thrust-hold prediction (SPEC §7, ``prediction_hold="thrust"``, issue 9).

Over stage k the error dynamics are integrated with ``V(t) = M⁻¹(τ_k − F0(X(t), t))``,
``τ_k = F0(X_k, t_k) + M U_k``: without disturbance, the vehicle under zero-order-hold
thrust. Checked here:

1. the one-step prediction against the plant (10-substep RK4 in vehicle coordinates,
   thrust held, no disturbance), mapped back with ``model.error_state``, as a function
   of ``rk4_substeps``, beside the paper's error-input prediction;
2. the discrete sensitivities against central differences (hypothesis), with the
   allowance of ``tests/test_model_jacobians.py`` where a difference step moves a
   vehicle velocity across the kink of ``D s|s|`` — here at any RK4 stage;
3. tube containment under ω1 and ω2 does not get worse with the thrust hold;
plus the wiring into Problem 2.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.jacobians import PATHS, TOL, H, central_difference, error_point, inputs, paths, scaled_error, times
from hypothesis import given, settings
from hypothesis import strategies as st

from sqp_tube import model, scenarios
from sqp_tube.ancillary import AncillaryProblem
from sqp_tube.config import TubeMPCConfig
from sqp_tube.discretization import half_step_times, rk4_error_input, rk4_thrust_hold
from sqp_tube.params import AUVParams
from sqp_tube.paths import Reference, Sinusoid
from sqp_tube.plant import Plant
from sqp_tube.steptime import HorizonReference

P = AUVParams()
DT = 0.1
SUBSTEPS = (1, 2, 4, 6, 10)


# ------------------------------------------------------------------------- helpers
def plant_one_step(X: np.ndarray, U: np.ndarray, t: np.ndarray, path) -> np.ndarray:
    """Error states after one interval of the undisturbed plant under ``τ_k`` held."""
    plant = Plant(P, None, substeps=10)
    ref = path.reference(t)
    tau = model.thrust(X, U, ref, P)
    x = model.vehicle_state(X, ref)
    x1 = np.array([plant.step(x[k], tau[k], t[k], DT) for k in range(len(t))])
    return model.error_state(x1, path.reference(t + DT))


def thrust_hold_prediction(X: np.ndarray, U: np.ndarray, t0: float, path, m: int) -> np.ndarray:
    """``Φ_k`` of stages starting at ``t0 + kδ`` (the half grid of ``m`` substeps)."""
    ref_half = path.reference(half_step_times(t0, DT / m, len(X) * m))
    return rk4_thrust_hold(X, U, ref_half, DT, P, sensitivities=False, substeps=m)[0]


def error_input_prediction(X: np.ndarray, U: np.ndarray, t0: float, path) -> np.ndarray:
    r_half = path.reference(half_step_times(t0, DT, len(X))).r_m
    return rk4_error_input(X, U, r_half, DT, sensitivities=False)[0]


def mismatch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Largest component-wise difference per stage."""
    return np.max(np.abs(a - b), axis=-1)


_RUNS: dict[tuple[str, str], object] = {}


def closed_loop(name: str, hold: str):
    """The paper scenario ``name`` with ``prediction_hold=hold`` (cached per module)."""
    pytest.importorskip("clarabel")
    from sqp_tube.controller import TubeMPC
    from sqp_tube.simulation import simulate

    key = (name, hold)
    if key not in _RUNS:
        sc = scenarios.get(name)
        ctrl = TubeMPC(sc.path, config=sc.controller_config(TubeMPCConfig(prediction_hold=hold)))
        _RUNS[key] = simulate(ctrl, sc)
    return _RUNS[key]


# ------------------------------------------------------------- 1. one-step prediction
def test_first_rk4_stage_realises_the_error_input():
    """At ``(X_k, t_k)`` the held thrust gives exactly ``U_k`` as error acceleration: the
    two holds agree to first order in h, their difference is O(h²)."""
    path = Sinusoid()
    rng = np.random.default_rng(3)
    X = rng.uniform(-0.5, 0.5, (5, 6))
    U = rng.uniform(-1.0, 1.0, (5, 3))

    def gap(h):
        ref_half = path.reference(half_step_times(0.7, h, 5))
        a = rk4_thrust_hold(X, U, ref_half, h, P, False)[0]
        b = rk4_error_input(X, U, ref_half.r_m, h, False)[0]
        return np.max(np.abs(a - b))

    ratio = gap(2e-3) / gap(1e-3)
    assert 3.8 < ratio < 4.2, ratio


def test_one_step_prediction_matches_plant_along_closed_loop_w1():
    """Along the paper's ω1 closed loop (200 instants, states and applied U_k), the
    thrust-hold prediction matches the undisturbed plant; the error-input one does not."""
    res = closed_loop("paper-w1", "error_input")
    path = Sinusoid()
    X, U = res.error_states[:-1], res.error_inputs
    t = res.times
    assert len(t) == 200
    truth = plant_one_step(X, U, t, path)
    err = {m: mismatch(thrust_hold_prediction(X, U, 0.0, path, m), truth) for m in SUBSTEPS}
    e_in = np.linalg.norm(error_input_prediction(X, U, 0.0, path) - truth, axis=1)
    # the error-input prediction is off by ≈ 0.3 after the first step (SPEC §7)
    assert 0.2 < e_in[0] < 0.5
    # one RK4 step of δ: ≈ 1e-3 at worst (the first, hardest steps), 2e-5 typically
    assert err[1].max() < 5e-3 and np.median(err[1]) < 1e-4
    assert np.median(err[1]) < 1e-2 * np.median(e_in)
    # more substeps converge; the plant's own grid (10 substeps) meets 1e-6 everywhere
    for a, b in zip(SUBSTEPS[:-1], SUBSTEPS[1:], strict=True):
        assert err[b].max() < err[a].max()
    assert err[10].max() <= 1e-6


def test_one_step_prediction_matches_plant_on_random_states():
    """Random error states along the sinusoid at t = 0.1k, k < 200, under random thrust
    over the whole actuator range: only the plant's own grid (10 substeps) meets 1e-6."""
    path = Sinusoid()
    rng = np.random.default_rng(11)
    n = 200
    t = DT * np.arange(n)
    ref = path.reference(t)
    X = np.column_stack(
        [rng.uniform(-1.0, 1.0, (n, 2)), rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, (n, 3))]
    )
    tau = rng.uniform(P.tau_min, P.tau_max, (n, 3))
    U = (tau - model.thrust_offset(X, ref, P)) / P.mass_matrix_diag
    truth = plant_one_step(X, U, t, path)
    err = {m: mismatch(thrust_hold_prediction(X, U, 0.0, path, m), truth) for m in SUBSTEPS}
    e_in = mismatch(error_input_prediction(X, U, 0.0, path), truth)
    assert err[10].max() <= 1e-6
    assert err[1].max() < 0.2 and err[6].max() < 1e-3
    assert np.median(err[1]) < 5e-2 * np.median(e_in)  # ≈ 0.013 with this seed


# -------------------------------------------------------------- 2. sensitivities
def _vehicle_velocities(Y: np.ndarray, ref: Reference) -> np.ndarray:
    return model.vehicle_state(Y, ref)[3:]


def _stage_velocities(X: np.ndarray, U: np.ndarray, ref_half: Reference, h: float, m: int) -> np.ndarray:
    """``ū, v̄, r̄`` at every RK4 stage state of one stage (4m, 3): an independent,
    pointwise re-implementation of the thrust-hold RK4 with the model's functions."""
    minv = 1.0 / P.mass_matrix_diag
    at = [ref_half.at(j) for j in range(2 * m + 1)]
    tau = model.thrust(X, U, at[0], P)

    def f(Y, ref):
        return model.error_rhs(Y, minv * (tau - model.thrust_offset(Y, ref, P)), ref)

    hs = h / m
    out, Y = [], X
    for i in range(m):
        r0, r1, r2 = at[2 * i], at[2 * i + 1], at[2 * i + 2]
        k1 = f(Y, r0)
        k2 = f(Y + 0.5 * hs * k1, r1)
        k3 = f(Y + 0.5 * hs * k2, r1)
        k4 = f(Y + hs * k3, r2)
        for Ys, r in ((Y, r0), (Y + 0.5 * hs * k1, r1), (Y + 0.5 * hs * k2, r1), (Y + hs * k3, r2)):
            out.append(_vehicle_velocities(Ys, r))
        Y = Y + hs / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(out)


def kink_allowance(X: np.ndarray, U: np.ndarray, ref_half: Reference, h: float, m: int) -> np.ndarray:
    """Extra tolerance per column of ``[Ad | Bd]`` (9,) where a difference step moves a
    vehicle velocity ``s`` across zero at some RK4 stage.

    There the difference of ``D s|s|`` is off by at most ``D (Δs/2)²/H`` (``Δs`` the
    change of ``s`` over the ±H step, ≈ ``2H ∂s/∂z_j``: the ``D H (∂s/∂z_j)²`` of
    test_model_jacobians.py); it enters the acceleration with ``1/M`` and the discrete
    map with the RK4 weight ≤ h, and is doubled for its propagation over the step.
    """
    D_over_M = P.quadratic_damping / P.mass_matrix_diag
    z = np.concatenate([X, U])
    allow = np.zeros(9)
    for j in range(9):
        e = np.zeros(9)
        e[j] = H
        sp = _stage_velocities(*np.split(z + e, [6]), ref_half, h, m)
        sm = _stage_velocities(*np.split(z - e, [6]), ref_half, h, m)
        straddle = sp * sm <= 0.0
        half_change = 0.5 * np.abs(sp - sm)
        extra = np.where(straddle, D_over_M * half_change**2 / H, 0.0)
        allow[j] = 2.0 * h * np.sum(extra) + (1e-12 if straddle.any() else 0.0)
    return allow


def thrust_hold_jacobian_check(X, U, ref_half, h, m):
    _, Ad, Bd = rk4_thrust_hold(X[None], U[None], ref_half, h, P, substeps=m)

    def phi(zu):
        return rk4_thrust_hold(zu[None, :6], zu[None, 6:], ref_half, h, P, False, substeps=m)[0][0]

    fd = central_difference(phi, np.concatenate([X, U]))
    err = scaled_error(fd, np.concatenate([Ad[0], Bd[0]], axis=1))
    if err.max() <= TOL:  # the allowance (costly to compute) only widens the tolerance
        return err, np.full_like(err, TOL)
    return err, TOL + kink_allowance(X, U, ref_half, h, m)[None, :]


@settings(max_examples=200, deadline=None)
@given(
    paths,
    times,
    error_point(),
    inputs,
    st.sampled_from([0.05, 0.1, 0.2]),
    st.sampled_from([1, 1, 2, 3]),
)
def test_thrust_hold_sensitivities_match_finite_differences(name, t0, point, U, h, m):
    X, _ = point
    ref_half = PATHS[name].reference(half_step_times(t0, h / m, m))
    err, tol = thrust_hold_jacobian_check(X, U, ref_half, h, m)
    assert np.all(err <= tol), (err / tol).max()


def test_sensitivities_at_zero_velocity_are_the_one_sided_slopes():
    """The vehicle at rest relative to the water at the stage start (ū = v̄ = r̄ = 0)."""
    ref = Sinusoid().reference(half_step_times(2.0, DT, 1))
    r0 = ref.at(0)
    X = np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0])
    X[3:] = -model.vehicle_state(X, r0)[3:] + X[3:]  # ū = v̄ = r̄ = 0
    assert np.allclose(model.vehicle_state(X, r0)[3:], 0.0, atol=1e-15)
    err, tol = thrust_hold_jacobian_check(X, np.zeros(3), ref, DT, 1)
    assert np.all(err <= tol)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 8), st.floats(0.0, 40.0, allow_nan=False), st.sampled_from([1, 2]), st.data())
def test_batched_equals_per_stage(n, t0, m, data):
    """All stages in one call equal one call per stage with its own slice of the grid."""
    X = np.stack([data.draw(error_point())[0] for _ in range(n)])
    U = np.stack([data.draw(inputs) for _ in range(n)])
    ref = PATHS["lemniscate"].reference(half_step_times(t0, DT / m, n * m))
    Xn, Ad, Bd = rk4_thrust_hold(X, U, ref, DT, P, substeps=m)
    for k in range(n):
        sl = slice(2 * m * k, 2 * m * (k + 1) + 1)
        ref_k = Reference(*(getattr(ref, f)[sl] for f in ref.__dataclass_fields__))
        xk, ak, bk = rk4_thrust_hold(X[k : k + 1], U[k : k + 1], ref_k, DT, P, substeps=m)
        np.testing.assert_allclose(Xn[k], xk[0], rtol=1e-14, atol=1e-13)
        np.testing.assert_allclose(Ad[k], ak[0], rtol=1e-14, atol=1e-12)
        np.testing.assert_allclose(Bd[k], bk[0], rtol=1e-14, atol=1e-12)
    assert rk4_thrust_hold(X, U, ref, DT, P, False, substeps=m)[1:] == (None, None)
    np.testing.assert_array_equal(rk4_thrust_hold(X, U, ref, DT, P, False, substeps=m)[0], Xn)


# --------------------------------------------------------------- Problem 2 wiring
def _problem(config: TubeMPCConfig, **kw) -> AncillaryProblem:
    pytest.importorskip("clarabel")
    return AncillaryProblem(P, config, "clarabel", **kw)


def test_problem2_predicts_with_the_selected_hold():
    path = Sinusoid()
    cfg = TubeMPCConfig(prediction_hold="thrust", n1=9, n2=6)
    prob = _problem(cfg)
    ref = HorizonReference.evaluate(path, 1.3, cfg.dt, cfg.n1)
    prob.ref = ref
    rng = np.random.default_rng(5)
    X, U = rng.uniform(-0.5, 0.5, (6, 6)), rng.uniform(-1, 1, (6, 3))
    r_half = ref.r_half(6)
    got = prob._predict(X, U, r_half)
    want = rk4_thrust_hold(X, U, path.reference(half_step_times(1.3, cfg.dt, 6)), cfg.dt, P)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-15, atol=1e-15)
    # the default stays the paper's error-input hold
    prob_ei = _problem(TubeMPCConfig(n1=9, n2=6))
    prob_ei.ref = ref
    for a, b in zip(prob_ei._predict(X, U, r_half), rk4_error_input(X, U, r_half, cfg.dt), strict=True):
        np.testing.assert_array_equal(a, b)
    # rk4_substeps > 1 evaluates the path on the finer grid
    prob10 = _problem(cfg.replace(rk4_substeps=10), path=path)
    prob10.ref = ref
    got10 = prob10._predict(X, U, r_half, False)[0]
    want10 = thrust_hold_prediction(X, U, 1.3, path, 10)
    np.testing.assert_allclose(got10, want10, rtol=1e-15, atol=1e-15)


def test_rk4_substeps_validated_and_needs_the_path():
    with pytest.raises(ValueError, match="rk4_substeps"):
        TubeMPCConfig(rk4_substeps=0)
    with pytest.raises(ValueError, match="rk4_substeps"):
        _problem(TubeMPCConfig(prediction_hold="thrust", rk4_substeps=4))
    _problem(TubeMPCConfig(rk4_substeps=4))  # ignored by the error-input hold


# ------------------------------------------------------------------- 3. containment
@pytest.mark.parametrize("name", ["paper-w1", "paper-w2"])
def test_containment_not_worse_with_thrust_hold(name):
    base = closed_loop(name, "error_input").metrics()
    hold = closed_loop(name, "thrust").metrics()
    assert hold["tube_containment_share"] >= base["tube_containment_share"]
    assert hold["tube_violations"] <= base["tube_violations"]
    assert hold["fallbacks"] == 0
    assert math.isfinite(hold["rms_x_e"]) and hold["rms_y_e"] < 0.5
