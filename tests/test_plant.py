"""The plant's fixed-step RK4 against a tight reference integration (SPEC §1)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sqp_tube import model
from sqp_tube.disturbances import FromCallable, Omega2
from sqp_tube.params import AUVParams
from sqp_tube.paths import Sinusoid
from sqp_tube.plant import Plant

P = AUVParams()
DT = 0.1


def reference_solution(x0, tau, t0, dt, disturbance, params=P):
    """DOP853 (rtol 1e-10, atol 1e-12) over one interval, dense: thrust held, ω at
    the solver's own (t, x)."""

    def rhs(t, x):
        w = None if disturbance is None else disturbance(t, x)
        return model.vehicle_rhs(x, tau, w, params)

    sol = solve_ivp(
        rhs, (t0, t0 + dt), x0, method="DOP853", rtol=1e-10, atol=1e-12, dense_output=True
    )
    assert sol.success
    return sol


def reference_step(x0, tau, t0, dt, disturbance, params=P) -> np.ndarray:
    return reference_solution(x0, tau, t0, dt, disturbance, params).y[:, -1]


def closed_loop_like_states(n: int, seed: int = 0):
    """States near the paper's path at t = 0.1 k (vehicle_state of small random error
    states along the sinusoid) and random thrust up to half the limits."""
    rng = np.random.default_rng(seed)
    t = DT * np.arange(n)
    ref = Sinusoid().reference(t)
    Z = rng.normal(scale=[0.3, 0.3, 0.2, 0.2, 0.1, 0.2], size=(n, 6))
    x = model.vehicle_state(Z, ref)
    tau = rng.uniform(-0.5, 0.5, (n, 3)) * P.tau_max
    return t, x, tau


def interval_errors(plant: Plant, n: int = 200, seed: int = 0):
    """Per interval: max |plant − solve_ivp| over the state, and whether u, v or r
    crosses zero inside it (the damping ``D s|s|`` is only C¹ there)."""
    t, x, tau = closed_loop_like_states(n, seed)
    errors, crossed = np.empty(n), np.empty(n, dtype=bool)
    for k in range(n):
        mine = plant.step(x[k], tau[k], t[k], DT)
        sol = reference_solution(x[k], tau[k], t[k], DT, plant.disturbance, plant.params)
        errors[k] = np.max(np.abs(mine - sol.y[:, -1]))
        signs = np.sign(sol.sol(np.linspace(t[k], t[k] + DT, 201))[3:])
        crossed[k] = bool(np.any(signs.min(axis=1) != signs.max(axis=1)))
    return errors, crossed


def test_plant_matches_solve_ivp_interval_by_interval_under_omega2():
    """200 intervals of 0.1 s, each from the same state, ω2 and random thrust: within 1e-5.

    The error is largest (≈ 8e-6) where a velocity crosses zero inside the interval:
    the RHS is only C¹ there and RK4 loses an order on that substep. Elsewhere it is
    ≈ 1.5e-6.
    """
    errors, crossed = interval_errors(Plant(P, Omega2(), substeps=10))
    assert errors.max() <= 1e-5
    assert crossed.any() and (~crossed).any()
    assert errors[~crossed].max() <= 3e-6


def test_plant_matches_solve_ivp_without_disturbance():
    errors, _ = interval_errors(Plant(P, None, substeps=10), n=50, seed=1)
    assert errors.max() <= 1e-5


def test_rk4_is_fourth_order_with_the_disturbance_at_every_stage():
    """Halving the substep divides the error by ≈ 16 with a fast time-varying,
    state-dependent disturbance: it is evaluated at each stage's (t, x) (sampled once
    per substep it would be first order). No velocity crosses zero here."""
    fast = FromCallable(
        lambda t, x: np.array(
            [300 * math.sin(7 * t), 400 * math.cos(5 * t) * x[3], 30 * math.sin(9 * t)]
        ),
        bound=[300.0, 1000.0, 30.0],
        name="fast",
    )
    x0 = np.array([0.0, 0.0, 0.3, 1.0, 0.2, -0.3])
    tau = np.array([800.0, -500.0, 120.0])
    exact = reference_step(x0, tau, 1.3, DT, fast)
    errors = [np.max(np.abs(Plant(P, fast, n).step(x0, tau, 1.3, DT) - exact)) for n in (2, 4, 8)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(12.0 < r < 20.0 for r in ratios), (errors, ratios)


def test_disturbance_is_called_at_every_stage_time_and_state():
    calls: list[tuple[float, np.ndarray]] = []

    def record(t, x):
        calls.append((t, x.copy()))
        return np.array([10.0, -5.0, 1.0])

    plant = Plant(P, FromCallable(record, bound=[10.0, 5.0, 1.0]), substeps=3)
    x0 = np.array([1.0, 2.0, 0.5, 0.8, -0.1, 0.2])
    tau = np.array([100.0, 50.0, -10.0])
    plant.step(x0, tau, 2.0, 0.3)
    h = 0.1
    expected_times = [2.0 + j * h + c for j in range(3) for c in (0.0, h / 2, h / 2, h)]
    np.testing.assert_allclose([c[0] for c in calls], expected_times, rtol=0, atol=1e-15)
    # First stage: the state at the start; second: x + h/2 k1.
    np.testing.assert_array_equal(calls[0][1], x0)
    k1 = model.vehicle_rhs(x0, tau, np.array([10.0, -5.0, 1.0]), P)
    np.testing.assert_allclose(calls[1][1], x0 + 0.5 * h * k1, rtol=1e-15)


def test_step_does_not_modify_its_input_and_keeps_the_heading_unwrapped():
    plant = Plant(P, Omega2())
    x0 = np.array([0.0, 0.0, math.pi - 0.01, 0.5, 0.0, 1.0])
    before = x0.copy()
    x1 = plant.step(x0, np.zeros(3), 0.0, DT)
    np.testing.assert_array_equal(x0, before)
    assert x1[2] > math.pi  # ψ passes π and is not wrapped
    assert x1.shape == (6,) and x1 is not x0


def test_zero_disturbance_and_disturbance_at():
    x0 = np.array([0.0, 0.0, 0.1, 1.0, 0.1, 0.1])
    tau = np.array([300.0, 0.0, 10.0])
    none = Plant(P)
    zero = Plant(P, FromCallable(lambda t, x: np.zeros(3), bound=np.zeros(3)))
    np.testing.assert_array_equal(none.step(x0, tau, 0.0, DT), zero.step(x0, tau, 0.0, DT))
    np.testing.assert_array_equal(none.disturbance_at(1.0, x0), np.zeros(3))
    w2 = Plant(P, Omega2())
    np.testing.assert_array_equal(w2.disturbance_at(1.0, x0), Omega2()(1.0, x0))


def test_other_parameters_are_used():
    light = AUVParams(m_x=100.0, m_y=200.0, m_psi=10.0)
    x0 = np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    tau = np.array([500.0, 0.0, 0.0])
    a = Plant(light).step(x0, tau, 0.0, DT)
    assert np.max(np.abs(a - reference_step(x0, tau, 0.0, DT, None, light))) <= 1e-7
    assert not np.allclose(a, Plant(P).step(x0, tau, 0.0, DT))


@pytest.mark.parametrize("substeps", [0, -1, 2.5, True])
def test_bad_substeps(substeps):
    with pytest.raises(ValueError, match="substeps"):
        Plant(P, None, substeps)


def test_bad_constructor_types():
    with pytest.raises(TypeError, match="disturbance"):
        Plant(P, lambda t, x: np.zeros(3))
    with pytest.raises(TypeError, match="params"):
        Plant(params={"m_x": 1.0})
