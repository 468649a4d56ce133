"""The math under the comparison controllers: vehicle RK4 sensitivities, the backstepping
law and its Lyapunov derivative, the contraction projection, the extended state observer."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sqp_tube import model, paths
from sqp_tube.baselines.eso import LinearESO, body_acceleration
from sqp_tube.baselines.lyapunov import (
    backstepping,
    desired_motion,
    lyapunov_derivative,
    project_contraction,
)
from sqp_tube.baselines.vehicle_rk4 import rk4_vehicle
from sqp_tube.disturbances import Constant
from sqp_tube.params import AUVParams
from sqp_tube.plant import Plant

PARAMS = AUVParams()
I3 = np.eye(3)
# non-identity gains, so that a transposed gain or a missing Λ would show
LAM = np.diag([0.7, 1.3, 0.9])
KP = np.array([[1.5, 0.2, 0.0], [0.2, 1.0, 0.1], [0.0, 0.1, 2.0]])
KD = np.diag([2.0, 1.0, 3.0])


def _random_states(rng, n, path, t):
    ref = path.reference(t)
    x = np.empty((n, 6))
    x[:, 0] = ref.x_m + rng.normal(0, 0.5, n)
    x[:, 1] = ref.y_m + rng.normal(0, 0.5, n)
    x[:, 2] = ref.psi_m + rng.normal(0, 0.4, n)
    x[:, 3] = 1.0 + rng.normal(0, 0.3, n)
    x[:, 4] = rng.normal(0, 0.2, n)
    x[:, 5] = rng.normal(0, 0.4, n)
    return x


# ------------------------------------------------------------------ vehicle RK4
@pytest.mark.parametrize("substeps", [1, 3])
def test_rk4_vehicle_sensitivities_match_central_differences(substeps):
    rng = np.random.default_rng(3)
    x = _random_states(rng, 5, paths.Sinusoid(), 1.0)
    tau = rng.normal(0, 600, (5, 3))
    d = np.array([80.0, -150.0, 8.0])
    _, Ad, Bd = rk4_vehicle(x, tau, 0.1, PARAMS, d, substeps)
    Ad_fd, Bd_fd = np.empty_like(Ad), np.empty_like(Bd)
    for j in range(6):
        e = np.zeros(6)
        e[j] = 1e-6
        hi = rk4_vehicle(x + e, tau, 0.1, PARAMS, d, substeps, False)[0]
        lo = rk4_vehicle(x - e, tau, 0.1, PARAMS, d, substeps, False)[0]
        Ad_fd[:, :, j] = (hi - lo) / 2e-6
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1e-2
        hi = rk4_vehicle(x, tau + e, 0.1, PARAMS, d, substeps, False)[0]
        lo = rk4_vehicle(x, tau - e, 0.1, PARAMS, d, substeps, False)[0]
        Bd_fd[:, :, j] = (hi - lo) / 2e-2
    assert np.max(np.abs(Ad - Ad_fd)) < 1e-7
    assert np.max(np.abs(Bd - Bd_fd)) < 1e-7 * np.max(np.abs(Bd))
    assert np.max(np.abs(Bd)) > 1e-5  # not trivially zero


def test_rk4_vehicle_is_the_plant_with_held_thrust():
    """With the plant's substeps, the prediction is the plant's own integration (ZOH)."""
    rng = np.random.default_rng(4)
    d = np.array([60.0, -90.0, 4.0])
    plant = Plant(PARAMS, Constant(d), substeps=10)
    x = _random_states(rng, 3, paths.Sinusoid(), 2.0)
    tau = rng.normal(0, 500, (3, 3))
    pred = rk4_vehicle(x, tau, 0.1, PARAMS, d, substeps=10, sensitivities=False)[0]
    for i in range(3):
        np.testing.assert_allclose(pred[i], plant.step(x[i], tau[i], 0.0, 0.1), rtol=0, atol=1e-12)


# ------------------------------------------------------------------ backstepping
def test_desired_motion_matches_the_path_derivatives():
    path = paths.Lemniscate()
    t = np.linspace(0.0, 12.0, 25)
    eta, deta, ddeta = desired_motion(path.reference(t))
    p, dp, ddp, _ = path.derivatives(t)
    np.testing.assert_allclose(eta[:, :2], p.T, atol=1e-12)
    np.testing.assert_allclose(deta[:, :2], dp.T, atol=1e-10)
    np.testing.assert_allclose(ddeta[:, :2], ddp.T, atol=1e-9)
    ref = path.reference(t)
    np.testing.assert_allclose(deta[:, 2], ref.r_m)
    np.testing.assert_allclose(ddeta[:, 2], ref.dr_m)


def test_lyapunov_derivative_is_the_time_derivative_of_V_along_the_vehicle():
    """SPEC §12: V̇(x, τ) = sᵀR(τ − M v̇_r − C v_r − D v_r + Rᵀ K_p η̃) − sᵀRDRᵀs − η̃ᵀK_pΛη̃
    equals d/dt V(x(t), t) along M ν̇ = τ + d − Cν − Dν (central differences)."""
    path = paths.Sinusoid()
    rng = np.random.default_rng(5)
    h = 1e-5
    for t in rng.uniform(0.0, 10.0, 6):
        x = _random_states(rng, 1, path, t)[0]
        tau, d = rng.normal(0, 400, 3), rng.normal(0, 60, 3)
        terms = backstepping(x, path.reference(t), PARAMS, LAM, KP, KD)
        f = model.vehicle_rhs(x, tau, d, PARAMS)

        def V(tt, xx):
            return float(backstepping(xx, path.reference(tt), PARAMS, LAM, KP, KD).V)

        fd = (V(t + h, x + h * f) - V(t - h, x - h * f)) / (2 * h)
        assert float(lyapunov_derivative(terms, tau, d)) == pytest.approx(fd, rel=1e-6, abs=1e-5)
        # ∂V̇/∂τ = σ = Rᵀ s (the contraction row), checked against the differenced V̇
        f2 = model.vehicle_rhs(x, tau + np.array([10.0, 0.0, 0.0]), d, PARAMS)
        fd2 = (V(t + h, x + h * f2) - V(t - h, x - h * f2)) / (2 * h)
        assert (fd2 - fd) / 10.0 == pytest.approx(terms.sigma[0], rel=1e-5, abs=1e-6)


def test_auxiliary_law_makes_V_dot_negative_definite():
    """With τ = τ_aux − d: V̇ = −sᵀK_d s − σᵀDσ − η̃ᵀK_pΛη̃ < 0."""
    path = paths.Circle()
    rng = np.random.default_rng(6)
    x = _random_states(rng, 50, path, 3.0)
    ref = path.reference(np.full(50, 3.0))
    d = rng.normal(0, 80, (50, 3))
    terms = backstepping(x, ref, PARAMS, LAM, KP, KD)
    vdot = lyapunov_derivative(terms, terms.tau_aux - d, d)
    s, sig, e = terms.s, terms.sigma, terms.eta_tilde
    damping = PARAMS.linear_damping + PARAMS.quadratic_damping * np.abs(x[:, 3:])
    expected = (
        -np.einsum("ki,ij,kj->k", s, KD, s)
        - np.sum(damping * sig * sig, axis=1)
        - np.einsum("ki,ij,kj->k", e, KP @ LAM, e)
    )
    np.testing.assert_allclose(vdot, expected, rtol=1e-10, atol=1e-9)
    assert np.all(vdot < 0.0)


def test_auxiliary_law_alone_stabilises_the_undisturbed_vehicle():
    """The backstepping law (SPEC §12, Λ = K_p = K_d = I3), saturated, on the undisturbed
    plant from the paper's initial error. Applied at a fast rate (ZOH 10 ms) it drives
    V and the tracking error to ~0; at the controllers' δ = 0.1 s the zero-order hold
    leaves a bounded residual oscillation (measured: V(0) = 281 → 2…8 after 20 s, |ψ_e| ≲ 0.14 rad) — the
    sampled-data law is practically, not asymptotically, stable."""
    path = paths.Sinusoid()
    x0 = model.vehicle_state(np.array([0.8, 0.8, 0.0, 0.0, 0.0, 0.0]), path.reference(0.0))
    for dt, duration in ((0.01, 30.0), (0.1, 30.0)):
        plant = Plant(PARAMS, None, substeps=1 if dt < 0.05 else 10)
        x = x0.copy()
        V, vdot = [], []
        n = int(round(duration / dt))
        for k in range(n):
            t = k * dt
            terms = backstepping(x, path.reference(t), PARAMS, I3, I3, I3)
            tau = np.clip(terms.tau_aux, PARAMS.tau_min, PARAMS.tau_max)
            V.append(float(terms.V))
            vdot.append(float(lyapunov_derivative(terms, tau)))
            x = plant.step(x, tau, t, dt)
        V, vdot = np.array(V), np.array(vdot)
        err = model.error_state(x, path.reference(n * dt))
        assert np.all(vdot < 0.0)  # the saturated law decreases V at every sampling instant
        if dt < 0.05:
            assert V[-1] < 1e-4 * V[0]  # measured 5e-6 · V(0)
            assert np.max(np.abs(err[:3])) < 5e-3
        else:
            assert np.max(V[int(20 / dt) :]) < 0.05 * V[0]  # measured ≤ 0.03 V(0)
            assert np.max(np.abs(err[:3])) < 0.2


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    active=st.lists(st.booleans(), min_size=3, max_size=3),
)
def test_project_contraction_is_the_exact_projection(seed, active):
    rng = np.random.default_rng(seed)
    lo, hi = PARAMS.tau_min, PARAMS.tau_max
    g = rng.normal(size=3) * np.array(active, dtype=float)
    tau_a = np.clip(rng.normal(0, 1500, 3), lo, hi)  # the saturated auxiliary law: feasible
    bound = float(g @ tau_a)
    tau = rng.normal(0, 3000, 3)
    p = project_contraction(tau, g, bound, lo, hi)
    assert np.all(p >= lo) and np.all(p <= hi)
    assert g @ p <= bound + 1e-9 * (1.0 + abs(bound))
    # optimal: no feasible point is closer (KKT: p = clip(tau − λg), λ ≥ 0, λ·(gᵀp − b) = 0)
    for cand in (tau_a, np.clip(tau, lo, hi), 0.5 * (tau_a + p)):
        feasible = g @ cand <= bound + 1e-9 * (1.0 + abs(bound))
        if feasible:
            assert np.linalg.norm(p - tau) <= np.linalg.norm(cand - tau) + 1e-6


# ------------------------------------------------------------------ ESO
def test_body_acceleration_is_the_vehicle_model():
    rng = np.random.default_rng(7)
    x = _random_states(rng, 10, paths.Sinusoid(), 0.0)
    tau = rng.normal(0, 500, (10, 3))
    np.testing.assert_allclose(body_acceleration(x[:, 3:], tau, PARAMS), model.vehicle_rhs(x, tau, None, PARAMS)[:, 3:])


@pytest.mark.parametrize("bandwidth", [3.0, 6.0])
def test_eso_estimate_follows_the_double_pole_law_for_a_constant_disturbance(bandwidth):
    """Known constant disturbance, a vehicle under constant thrust: the sampled ESO's
    error follows e2(t)/e2(0) = (1 + ω_o t) e^{−ω_o t} per channel (measured within
    1.7 %), so it is within 5 % after 4.74/ω_o (1.58 s at the default ω_o = 3 rad/s)."""
    d = np.array([100.0, -200.0, 10.0])
    tau = np.array([200.0, 50.0, -5.0])
    plant = Plant(PARAMS, Constant(d), substeps=10)
    x = np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    eso = LinearESO(PARAMS, bandwidth, substeps=10)
    eso.reset(x[3:])
    rel, times = [], []
    for k in range(40):
        t = 0.1 * k
        rel.append((eso.estimate - d) / (-d))
        times.append(t)
        x_next = plant.step(x, tau, t, 0.1)
        eso.update(x[3:], tau, x_next[3:], 0.1)  # the interval [t, t + δ] once ν(t + δ) is measured
        x = x_next
    rel, times = np.array(rel), np.array(times)
    law = (1.0 + bandwidth * times) * np.exp(-bandwidth * times)
    assert np.max(np.abs(rel - law[:, None])) < 0.025
    after = times >= 4.74 / bandwidth + 0.1
    assert np.max(np.abs(rel[after])) < 0.05
    assert np.max(np.abs(rel[times >= 3.0])) < 0.01
