"""Every hand-derived Jacobian against central finite differences (SPEC §1, §4, §5, §7).

Error measure: ``|J_fd − J| / max(1, |J|) ≤ 1e-6`` entry-wise. The damping terms
``s|s|`` are only once differentiable at ``s = 0``: where a difference step moves
an affected velocity ``s`` across zero (``|s| < h |∂s/∂z_j|``), the difference of
``D s|s|`` is off by at most ``D h (∂s/∂z_j)²``, and that much more is allowed on
that entry (a tolerance of the step's own size, O(h·D)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.jacobians import (
    PATHS,
    TOL,
    H,
    P,
    _fin,
    central_difference,
    error_point,
    inputs,
    many,
    paths,
    scaled_error,
    times,
    vehicle_point,
)
from hypothesis import given, settings
from hypothesis import strategies as st

from sqp_tube import model
from sqp_tube.discretization import half_step_times, rk4_error_input
from sqp_tube.paths import Reference


# ------------------------------------------------------------------------- helpers
def thrust_offset_jacobian_check(Z: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
    """Scaled error of ``∂F0/∂Z`` and its tolerance, both (3, 6)."""
    J = model.thrust_offset_jacobian(Z, ref, P)
    fd = central_difference(lambda z: model.thrust_offset(z, ref, P), Z)
    ce, se = math.cos(Z[2]), math.sin(Z[2])
    ub, vb, rb = (
        Z[3] + ref.u_m * ce - ref.v_m * se,
        Z[4] + ref.u_m * se + ref.v_m * ce,
        Z[5] + ref.r_m,
    )
    # ∂s/∂Z for s = ū, v̄, r̄ (rows), and the quadratic damping acting on each.
    grad = np.zeros((3, 6))
    grad[0, 2], grad[0, 3] = -ref.u_m * se - ref.v_m * ce, 1.0
    grad[1, 2], grad[1, 4] = ref.u_m * ce - ref.v_m * se, 1.0
    grad[2, 5] = 1.0
    tol = np.full((3, 6), TOL)
    for i, (s, d) in enumerate(zip((ub, vb, rb), P.quadratic_damping, strict=True)):
        reach = H * np.abs(grad[i]) + H * H * abs(ref.u_m)
        straddle = abs(s) < reach
        tol[i, straddle] += 1.01 * d * H * grad[i, straddle] ** 2 + 1e-12
    err = scaled_error(fd, J)
    return err, tol


def vehicle_jacobian_check(x: np.ndarray, tau: np.ndarray):
    """Scaled errors and tolerances of ``∂f/∂x`` (6, 6) and ``∂f/∂τ`` (6, 3)."""
    A, B = model.vehicle_jacobians(x, P)
    fd_x = central_difference(lambda z: model.vehicle_rhs(z, tau, None, P), x)
    fd_u = central_difference(lambda w: model.vehicle_rhs(x, w, None, P), tau)
    tol = np.full((6, 6), TOL)
    for k, d, m in zip((3, 4, 5), P.quadratic_damping, P.mass_matrix_diag, strict=True):
        if abs(x[k]) < H:
            tol[k, k] += 1.01 * d / m * H
    return scaled_error(fd_x, A), tol, scaled_error(fd_u, B)


def error_jacobian_check(Z: np.ndarray, V: np.ndarray, r_m: float):
    A, B = model.error_jacobians(Z, r_m=r_m)
    fd_z = central_difference(lambda z: model.error_rhs(z, V, r_m=r_m), Z)
    fd_v = central_difference(lambda w: model.error_rhs(Z, w, r_m=r_m), V)
    return scaled_error(fd_z, A), scaled_error(fd_v, B)


def discrete_jacobian_check(Z: np.ndarray, V: np.ndarray, r_half: np.ndarray, h: float):
    _, Ad, Bd = rk4_error_input(Z[None], V[None], r_half, h)

    def phi(zv):
        return rk4_error_input(zv[None, :6], zv[None, 6:], r_half, h, sensitivities=False)[0][0]

    fd = central_difference(phi, np.concatenate([Z, V]))
    return scaled_error(fd[:, :6], Ad[0]), scaled_error(fd[:, 6:], Bd[0])


# --------------------------------------------------------------------------- tests
@many
@given(error_point(), inputs)
def test_error_jacobians_match_finite_differences(point, V):
    Z, ref = point
    err_a, err_b = error_jacobian_check(Z, V, ref.r_m)
    assert err_a.max() <= TOL
    assert err_b.max() <= TOL
    A, B = model.error_jacobians(Z, ref)  # via the Reference too
    assert np.array_equal(A, model.error_jacobians(Z, r_m=ref.r_m)[0])
    assert np.array_equal(B, np.vstack([np.zeros((3, 3)), np.eye(3)]))


@many
@given(error_point())
def test_thrust_offset_jacobian_matches_finite_differences(point):
    Z, ref = point
    err, tol = thrust_offset_jacobian_check(Z, ref)
    assert np.all(err <= tol), (err / tol).max()
    J = model.thrust_offset_jacobian(Z, ref, P)
    assert np.all(J[:, :2] == 0.0)  # F0 does not depend on x_e, y_e


@many
@given(vehicle_point())
def test_vehicle_jacobians_match_finite_differences(point):
    x, tau = point
    err_x, tol, err_u = vehicle_jacobian_check(x, tau)
    assert np.all(err_x <= tol), (err_x / tol).max()
    assert err_u.max() <= TOL


@many
@given(paths, times, error_point(), inputs, st.sampled_from([0.05, 0.1, 0.2]))
def test_discrete_sensitivities_match_finite_differences(name, t0, point, V, h):
    Z, _ = point
    r_half = PATHS[name].reference(half_step_times(t0, h, 1)).r_m  # r_m at t0, t0 + h/2, t0 + h
    err_a, err_b = discrete_jacobian_check(Z, V, r_half, h)
    assert err_a.max() <= TOL
    assert err_b.max() <= TOL


# ------------------------------------------------------------------ batched == pointwise
@settings(max_examples=50, deadline=None)
@given(paths, st.lists(st.tuples(times, error_point(), inputs), min_size=2, max_size=7))
def test_batched_evaluation_equals_pointwise(name, draws):
    """Leading axes (N, …) give exactly what N separate calls give."""
    t = np.array([d[0] for d in draws])
    ref = PATHS[name].reference(t)
    Z = np.stack([d[1][0] for d in draws])
    V = np.stack([d[2] for d in draws])
    x = model.vehicle_state(Z, ref)
    batched = {
        "F0": model.thrust_offset(Z, ref, P),
        "dF0": model.thrust_offset_jacobian(Z, ref, P),
        "F": model.thrust(Z, V, ref, P),
        "A": model.error_jacobians(Z, ref)[0],
        "fe": model.error_rhs(Z, V, ref),
        "Av": model.vehicle_jacobians(x, P)[0],
        "fv": model.vehicle_rhs(x, model.thrust(Z, V, ref, P), None, P),
        "Z": model.error_state(x, ref),
    }
    for i in range(len(draws)):
        r = ref.at(i)
        single = {
            "F0": model.thrust_offset(Z[i], r, P),
            "dF0": model.thrust_offset_jacobian(Z[i], r, P),
            "F": model.thrust(Z[i], V[i], r, P),
            "A": model.error_jacobians(Z[i], r)[0],
            "fe": model.error_rhs(Z[i], V[i], r),
            "Av": model.vehicle_jacobians(x[i], P)[0],
            "fv": model.vehicle_rhs(x[i], model.thrust(Z[i], V[i], r, P), None, P),
            "Z": model.error_state(x[i], r),
        }
        for key, value in single.items():
            np.testing.assert_allclose(batched[key][i], value, rtol=1e-15, atol=1e-13, err_msg=key)


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 8), st.floats(0.0, 40.0, **_fin), st.sampled_from([0.05, 0.1]), st.data())
def test_discrete_map_batched_equals_per_stage(n, t0, h, data):
    """All stages of a horizon in one call equal one call per stage (own r_m slice)."""
    Z = np.stack([data.draw(error_point())[0] for _ in range(n)])
    V = np.stack([data.draw(inputs) for _ in range(n)])
    r_half = PATHS["lemniscate"].reference(half_step_times(t0, h, n)).r_m
    Zn, Ad, Bd = rk4_error_input(Z, V, r_half, h)
    for k in range(n):
        zk, ak, bk = rk4_error_input(Z[k : k + 1], V[k : k + 1], r_half[2 * k : 2 * k + 3], h)
        np.testing.assert_allclose(Zn[k], zk[0], rtol=1e-15, atol=1e-14)
        np.testing.assert_allclose(Ad[k], ak[0], rtol=1e-15, atol=1e-14)
        np.testing.assert_allclose(Bd[k], bk[0], rtol=1e-15, atol=1e-14)


@pytest.mark.parametrize("velocities", [(0.0, 0.0, 0.0), (1e-9, -1e-9, 0.0)])
def test_kink_uses_the_one_sided_slope_zero(velocities):
    """At ``s = 0`` the hand-derived slope of ``D s|s|`` is ``2 D |s| = 0``: the
    Jacobians then hold the linear damping alone."""
    x = np.array([0.0, 0.0, 0.3, *velocities])
    A, _ = model.vehicle_jacobians(x, P)
    np.testing.assert_allclose(np.diag(A)[3:], -P.linear_damping / P.mass_matrix_diag, rtol=1e-7)
