"""The thrust map (SPEC §5, paper eq. 10) inverts the plant.

For a vehicle state ``x`` at time ``t``, ``Z = error_state(x, ref(t))`` and
``τ = thrust(Z, V, ref)``, the plant's ``ẋ = vehicle_rhs(x, τ, ω)`` gives an error
rate ``Ż`` computed here independently of the thrust map and of ``error_rhs``:
by the chain rule on the definition of the error coordinates (SPEC §3), with the
path's exact derivatives ``ṗ_m`` and the reference rates ``u̇_m, v̇_m, r_m``.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sqp_tube import model
from sqp_tube.disturbances import Omega2
from sqp_tube.params import AUVParams
from sqp_tube.paths import Circle, Lemniscate, Sinusoid, Waypoints

PATHS = {
    "sinusoid": Sinusoid(),
    "circle": Circle(radius=4.0, speed=1.5, phase=1.0),
    "lemniscate": Lemniscate(size=8.0, frequency=0.15),
    "waypoints": Waypoints([(0, 0), (4, 1), (6, 5), (3, 8), (-1, 6)], speed=1.2),
}
PARAMS = {
    "falcon": AUVParams(),
    "other": AUVParams(
        m_x=120.0, m_y=250.0, m_psi=14.0, x_u=5.0, d_u=80.0, d_r=10.0, f_r_max=400.0
    ),
}
TOL = 1e-9

_fin = dict(allow_nan=False, allow_infinity=False)
small = st.floats(-1.5, 1.5, **_fin)


def error_rate_by_chain_rule(x, xdot, t, path) -> np.ndarray:
    """``d/dt error_state(x(t), ref(t))`` from ``ẋ`` and the path's exact derivatives."""
    ref = path.reference(t)
    _, dp, _, _ = (a[:, 0] for a in path.derivatives(np.array([t])))
    psi, r = x[2], x[5]
    c, s = math.cos(psi), math.sin(psi)
    dx, dy = ref.x_m - x[0], ref.y_m - x[1]
    ddx, ddy = dp[0] - xdot[0], dp[1] - xdot[1]
    psi_e = float(model.wrap_angle(ref.psi_m - psi))
    dpsi_e = ref.r_m - xdot[2]
    ce, se = math.cos(psi_e), math.sin(psi_e)
    um, vm = ref.u_m, ref.v_m
    return np.array(
        [
            r * (-s * dx + c * dy) + c * ddx + s * ddy,  # d/dt of  c dx + s dy  (ψ̇ = r)
            -r * (c * dx + s * dy) - s * ddx + c * ddy,  # d/dt of −s dx + c dy
            dpsi_e,
            xdot[3] - ref.du_m * ce + um * se * dpsi_e + ref.dv_m * se + vm * ce * dpsi_e,
            xdot[4] - ref.du_m * se - um * ce * dpsi_e - ref.dv_m * ce + vm * se * dpsi_e,
            xdot[5] - ref.dr_m,
        ]
    )


@st.composite
def scenario(draw):
    name = draw(st.sampled_from(sorted(PATHS)))
    t = draw(st.floats(0.0, 30.0, **_fin))
    ref = PATHS[name].reference(t)
    Z = np.array(
        [
            draw(small),
            draw(small),
            draw(st.floats(-math.pi, math.pi, **_fin)),
            draw(small),
            draw(small),
            draw(small),
        ]
    )
    x = model.vehicle_state(Z, ref)
    # Report the heading on an arbitrary branch: the error state must not care.
    x[2] += 2.0 * math.pi * draw(st.integers(-3, 3))
    V = np.array([draw(small) for _ in range(3)])
    return name, t, x, V


@settings(max_examples=200, deadline=None)
@given(scenario(), st.sampled_from(sorted(PARAMS)))
def test_thrust_makes_error_accelerations_equal_V(case, pname):
    name, t, x, V = case
    params, path = PARAMS[pname], PATHS[name]
    ref = path.reference(t)
    Z = model.error_state(x, ref)
    tau = model.thrust(Z, V, ref, params)
    xdot = model.vehicle_rhs(x, tau, None, params)
    Zdot = error_rate_by_chain_rule(x, xdot, t, path)
    np.testing.assert_allclose(Zdot[3:], V, rtol=0.0, atol=TOL)
    # The kinematic rows agree with the error dynamics of SPEC §4 as well.
    np.testing.assert_allclose(Zdot, model.error_rhs(Z, V, ref), rtol=0.0, atol=TOL)


@settings(max_examples=200, deadline=None)
@given(scenario(), st.lists(st.floats(-800.0, 800.0, **_fin), min_size=3, max_size=3))
def test_disturbed_error_accelerations_are_V_plus_M_inverse_omega(case, omega):
    name, t, x, V = case
    params, path = PARAMS["falcon"], PATHS[name]
    ref = path.reference(t)
    Z = model.error_state(x, ref)
    for w in (np.array(omega), Omega2()(t, x)):
        tau = model.thrust(Z, V, ref, params)
        xdot = model.vehicle_rhs(x, tau, w, params)
        Zdot = error_rate_by_chain_rule(x, xdot, t, path)
        np.testing.assert_allclose(Zdot[3:], V + w / params.mass_matrix_diag, rtol=0.0, atol=TOL)
        np.testing.assert_allclose(
            Zdot, model.error_rhs(Z, V, ref, omega=w, params=params), rtol=0.0, atol=TOL
        )


@settings(max_examples=50, deadline=None)
@given(scenario())
def test_thrust_offset_is_the_thrust_for_zero_V(case):
    name, t, x, _ = case
    ref = PATHS[name].reference(t)
    Z = model.error_state(x, ref)
    np.testing.assert_array_equal(model.thrust(Z, np.zeros(3), ref), model.thrust_offset(Z, ref))
    V = np.array([0.3, -0.2, 0.1])
    np.testing.assert_allclose(
        model.thrust(Z, V, ref) - model.thrust_offset(Z, ref),
        AUVParams().mass_matrix_diag * V,
        rtol=1e-12,
        atol=1e-9,
    )


@settings(max_examples=50, deadline=None)
@given(
    st.sampled_from(sorted(PATHS)),
    st.sampled_from(sorted(PARAMS)),
    st.floats(0.0, 30.0, **_fin),
    st.integers(1, 8),
    st.integers(0, 2**31 - 1),
)
def test_stage_offsets_and_jacobians_from_the_horizon_table_are_the_model_functions(name, pname, t0, n, seed):
    """``ThrustRows.offsets`` and ``offset_jacobians`` (F0 and ∂F0/∂Z from the horizon's
    half-step table) are :func:`model.thrust_offset` and its Jacobian at ``t0 + kδ``."""
    from sqp_tube.model import reference_table
    from sqp_tube.ocp.shooting import ThrustRows

    path, params, dt = PATHS[name], PARAMS[pname], 0.1
    half = path.reference(t0 + 0.5 * dt * np.arange(2 * n + 1))
    table = reference_table(half)
    Z = np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 6))
    expected = model.thrust_offset(Z, path.reference(t0 + dt * np.arange(n)), params)
    got = ThrustRows.offsets(Z, table, params.kernel_vector)
    assert got.shape == (n, 3)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-9)
    J = ThrustRows.offset_jacobians(Z, table, params.kernel_vector)
    assert J.shape == (n, 3, 6)
    np.testing.assert_allclose(
        J, model.thrust_offset_jacobian(Z, path.reference(t0 + dt * np.arange(n)), params), rtol=1e-12, atol=1e-9
    )
