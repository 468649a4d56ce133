"""Error coordinates (SPEC §3): exact round trips and a heading without jumps."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sqp_tube import model
from sqp_tube.paths import Circle, Lemniscate, Sinusoid, Waypoints

PATHS = {
    "sinusoid": Sinusoid(),
    "circle": Circle(radius=5.0, speed=2.0),
    "circle_cw": Circle(radius=2.0, speed=-1.0, center=(3.0, 1.0), phase=2.0),
    "lemniscate": Lemniscate(),
    "waypoints": Waypoints([(0, 0), (5, 0), (5, 5), (0, 5), (0, 0.5)], speed=1.0),
}
_fin = dict(allow_nan=False, allow_infinity=False)
TWO_PI = 2.0 * math.pi


def angle_gap(a, b) -> np.ndarray:
    """Distance of two angles modulo 2π."""
    return np.abs(model.wrap_angle(np.asarray(a) - np.asarray(b)))


def close(a: np.ndarray, b: np.ndarray, tol: float = 1e-12) -> bool:
    """``|a − b| ≤ tol · max(1, ‖b‖∞)``: relative to the vector's scale (positions far
    from the origin cancel in the map, so entry-wise relative errors are not meaningful)."""
    return bool(np.all(np.abs(a - b) <= tol * max(1.0, float(np.max(np.abs(b))))))


@st.composite
def reference(draw):
    name = draw(st.sampled_from(sorted(PATHS)))
    return PATHS[name].reference(draw(st.floats(-5.0, 80.0, **_fin)))


@settings(max_examples=200, deadline=None)
@given(
    reference(),
    st.lists(st.floats(-3.0, 3.0, **_fin), min_size=5, max_size=5),
    st.floats(-math.pi, math.pi, **_fin),
)
def test_error_state_of_vehicle_state_is_identity(ref, rest, psi_e):
    Z = np.array([rest[0], rest[1], psi_e, rest[2], rest[3], rest[4]])
    back = model.error_state(model.vehicle_state(Z, ref), ref)
    keep = [0, 1, 3, 4, 5]
    assert close(back[keep], Z[keep])
    assert angle_gap(back[2], Z[2]) <= 1e-12
    assert -math.pi < back[2] <= math.pi or abs(back[2] + math.pi) <= 1e-15


@settings(max_examples=200, deadline=None)
@given(
    reference(),
    st.lists(st.floats(-50.0, 50.0, **_fin), min_size=2, max_size=2),
    st.floats(-40.0, 40.0, **_fin),
    st.lists(st.floats(-3.0, 3.0, **_fin), min_size=3, max_size=3),
)
def test_vehicle_state_of_error_state_is_identity(ref, pos, psi, vel):
    """Any heading branch in, the same heading modulo 2π out (on the reference's branch)."""
    x = np.array([pos[0] + ref.x_m, pos[1] + ref.y_m, psi, *vel])
    back = model.vehicle_state(model.error_state(x, ref), ref)
    keep = [0, 1, 3, 4, 5]
    assert close(back[keep], x[keep])
    assert angle_gap(back[2], x[2]) <= 1e-12 * max(1.0, abs(psi))
    assert abs(back[2] - ref.psi_m) <= math.pi + 1e-12  # branch nearest the reference


def test_round_trip_batched():
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 60.0, 601)
    for path in PATHS.values():
        ref = path.reference(t)
        Z = rng.uniform(-2.0, 2.0, (t.size, 6))
        Z[:, 2] = rng.uniform(-math.pi, math.pi, t.size)
        back = model.error_state(model.vehicle_state(Z, ref), ref)
        assert np.max(np.abs(back[:, [0, 1, 3, 4, 5]] - Z[:, [0, 1, 3, 4, 5]])) <= 1e-12
        assert np.max(angle_gap(back[:, 2], Z[:, 2])) <= 1e-12


def _three_laps(path: Circle, dt: float = 0.05) -> np.ndarray:
    lap = TWO_PI * path.radius / abs(path.speed)
    return np.arange(0.0, 3.0 * lap + dt, dt)


def test_circle_reference_heading_is_continuous_and_monotone_over_three_laps():
    for name, sign in (("circle", 1.0), ("circle_cw", -1.0)):
        path = PATHS[name]
        t = _three_laps(path)
        psi = path.reference(t).psi_m
        steps = sign * np.diff(psi)
        w = abs(path.speed) / path.radius
        assert np.all(steps > 0.0)
        np.testing.assert_allclose(steps, w * 0.05, rtol=1e-9)
        assert sign * (psi[-1] - psi[0]) > 3.0 * TWO_PI - w * 0.05 - 1e-9
        # Scalar calls pick the same branch as the array call.
        for i in (0, len(t) // 3, len(t) - 1):
            assert path.reference(t[i]).psi_m == psi[i]


def test_heading_error_has_no_jumps_when_the_vehicle_heading_is_wrapped():
    """A vehicle near the reference reports ψ wrapped into (−π, π]; ψ_e stays smooth."""
    for name in ("circle", "circle_cw", "lemniscate"):
        path = PATHS[name]
        t = _three_laps(path) if isinstance(path, Circle) else np.arange(0.0, 200.0, 0.05)
        ref = path.reference(t)
        Z = np.zeros((t.size, 6))
        Z[:, 0] = 0.3 * np.sin(0.2 * t)
        Z[:, 2] = 0.4 * np.sin(0.5 * t)  # true heading error, smooth, |ψ_e| ≤ 0.4
        Z[:, 3] = 0.1
        x = model.vehicle_state(Z, ref)
        wrapped = x.copy()
        wrapped[:, 2] = model.wrap_angle(x[:, 2])
        assert np.max(np.abs(np.diff(wrapped[:, 2]))) > math.pi  # the report does wrap ...
        Z_back = model.error_state(wrapped, ref)
        assert np.max(np.abs(np.diff(Z_back[:, 2]))) < 0.05  # ... the heading error does not
        np.testing.assert_allclose(Z_back, Z, atol=1e-11)


def test_lemniscate_heading_is_continuous_across_table_extensions():
    """The heading branch table is built for [0, 200] s and extended on demand:
    a scalar query far beyond it, then an array, give one continuous heading."""
    fresh = Lemniscate(size=5.0, frequency=0.3)
    late = fresh.reference(555.5).psi_m
    t = np.arange(0.0, 600.0, 0.02)
    psi = fresh.reference(t).psi_m
    assert np.max(np.abs(np.diff(psi))) < 0.1
    assert late == fresh.reference(np.array([0.0, 555.5])).psi_m[1]
    # A figure eight has turning number 0: the heading stays bounded, lap after lap.
    assert np.ptp(psi) < TWO_PI
    reference_heading = Lemniscate(size=5.0, frequency=0.3).reference(t).psi_m
    np.testing.assert_array_equal(psi, reference_heading)


def test_sinusoid_heading_error_sign_convention():
    """ψ_e = ψ_m − ψ (SPEC §3): a vehicle turned left of the path has ψ_e < 0."""
    ref = PATHS["sinusoid"].reference(0.0)
    x = np.array([0.0, 0.0, ref.psi_m + 0.2, ref.u_m, 0.0, 0.0])
    Z = model.error_state(x, ref)
    assert math.isclose(Z[2], -0.2, abs_tol=1e-15)
