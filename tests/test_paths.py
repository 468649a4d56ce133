"""Paths and their references (SPEC §2): derivatives, reference rates, closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sqp_tube.paths import Circle, FromFunction, Lemniscate, Line, Sinusoid, Waypoints


def _spiral(t):
    """A vectorised user path: x = 2t, y = 3 sin(0.4t) + 0.05 t²."""
    t = np.asarray(t, dtype=float)
    return (
        np.stack([2.0 * t, 3.0 * np.sin(0.4 * t) + 0.05 * t**2]),
        np.stack([np.full_like(t, 2.0), 1.2 * np.cos(0.4 * t) + 0.1 * t]),
        np.stack([np.zeros_like(t), -0.48 * np.sin(0.4 * t) + 0.1]),
        np.stack([np.zeros_like(t), -0.192 * np.cos(0.4 * t)]),
    )


def _scalar_only(t: float):
    """The same kind of path written with ``math`` (fails on arrays)."""
    c, s = math.cos(0.3 * t), math.sin(0.3 * t)
    return (
        (4.0 * s + t, 4.0 * (1.0 - c)),
        (1.2 * c + 1.0, 1.2 * s),
        (-0.36 * s, 0.36 * c),
        (-0.108 * c, -0.108 * s),
    )


SQUARE = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0), (0.0, 20.0), (7.0, 22.0)]
PATHS = {
    "sinusoid": Sinusoid(),
    "sinusoid_scaled": Sinusoid(amplitude=2.0, frequency=0.5, speed=1.5),
    "circle": Circle(),
    "circle_cw": Circle(radius=3.0, speed=-2.0, center=(1.0, 2.0), phase=0.3),
    "lemniscate": Lemniscate(size=6.0, frequency=0.25),
    "line": Line(start=(1.0, -2.0), heading=2.5, speed=2.0),
    "waypoints": Waypoints(SQUARE, speed=1.5),
    "waypoints_3": Waypoints([(0.0, 0.0), (3.0, 1.0), (5.0, -1.0)], speed=0.8),
    "from_function": FromFunction(_spiral, name="spiral"),
    "from_scalar_function": FromFunction(_scalar_only, name="trochoid"),
}
T = np.linspace(-3.0, 40.0, 431)
H = 1e-3


def five_point(fun, t: np.ndarray, h: float = H) -> np.ndarray:
    """Fourth-order central difference of ``fun`` (array of times → array (…, n))."""
    return (-fun(t + 2 * h) + 8 * fun(t + h) - 8 * fun(t - h) + fun(t - 2 * h)) / (12 * h)


def assert_close(approx, exact, tol: float = 1e-7) -> None:
    err = np.abs(np.asarray(approx) - np.asarray(exact)) / np.maximum(1.0, np.abs(exact))
    assert err.max() <= tol, float(err.max())


def _smooth(path) -> np.ndarray:
    """Mask of ``T`` away from the ends of a Waypoints path, where the jerk jumps
    (only C² there: differences of ``ṗ``, ``p̈``, ``ψ_m``, ``r_m`` straddling an end
    are O(h) off)."""
    if not isinstance(path, Waypoints):
        return np.ones(T.size, dtype=bool)
    return (np.abs(T) > 2.5 * H) & (np.abs(T - path.t_end) > 2.5 * H)


@pytest.mark.parametrize("name", sorted(PATHS))
def test_derivatives_match_finite_differences(name):
    path = PATHS[name]
    for k in range(3):
        fd = five_point(lambda t, k=k: path.derivatives(t)[k], T)
        ok = _smooth(path) if k > 0 else slice(None)
        assert_close(fd[:, ok], path.derivatives(T)[k + 1][:, ok])


@pytest.mark.parametrize("name", sorted(PATHS))
def test_reference_rates_match_finite_differences(name):
    path = PATHS[name]
    ref = path.reference(T)
    ok = _smooth(path)
    for field, rate in (("psi_m", "r_m"), ("u_m", "du_m"), ("r_m", "dr_m")):
        fd = five_point(lambda t, f=field: getattr(path.reference(t), f), T)
        assert_close(fd[ok], getattr(ref, rate)[ok])
    assert np.all(ref.v_m == 0.0) and np.all(ref.dv_m == 0.0)
    p, dp, _, _ = path.derivatives(T)
    np.testing.assert_allclose(ref.x_m, p[0], rtol=1e-15)
    np.testing.assert_allclose(ref.u_m * np.cos(ref.psi_m), dp[0], atol=1e-12)
    np.testing.assert_allclose(ref.u_m * np.sin(ref.psi_m), dp[1], atol=1e-12)


def test_sinusoid_matches_closed_forms():
    """x_m = t, y_m = sin t: u_m = √(1+cos²t), ψ_m = atan(cos t), r_m = −sin t/(1+cos²t),
    u̇_m = −sin t cos t/√(1+cos²t), ṙ_m = −cos t (2 + sin²t)/(1+cos²t)²."""
    t = np.linspace(-10.0, 30.0, 2001)
    ref = PATHS["sinusoid"].reference(t)
    c, s = np.cos(t), np.sin(t)
    q = 1.0 + c * c
    np.testing.assert_allclose(ref.x_m, t, atol=1e-15)
    np.testing.assert_allclose(ref.y_m, s, atol=1e-15)
    np.testing.assert_allclose(ref.u_m, np.sqrt(q), rtol=1e-14)
    np.testing.assert_allclose(ref.psi_m, np.arctan(c), atol=1e-14)
    np.testing.assert_allclose(ref.r_m, -s / q, atol=1e-14)
    np.testing.assert_allclose(ref.du_m, -s * c / np.sqrt(q), atol=1e-14)
    np.testing.assert_allclose(ref.dr_m, -c * (2.0 + s * s) / q**2, atol=1e-14)


def test_circle_and_line_closed_forms():
    t = np.linspace(0.0, 50.0, 101)
    c = PATHS["circle_cw"]  # radius 3, speed −2: clockwise, r_m = −2/3
    ref = c.reference(t)
    np.testing.assert_allclose(ref.u_m, 2.0, rtol=1e-14)
    np.testing.assert_allclose(ref.r_m, -2.0 / 3.0, rtol=1e-13)
    np.testing.assert_allclose(ref.du_m, 0.0, atol=1e-13)
    np.testing.assert_allclose(ref.dr_m, 0.0, atol=1e-13)
    np.testing.assert_allclose(np.hypot(ref.x_m - 1.0, ref.y_m - 2.0), 3.0, rtol=1e-14)
    line = PATHS["line"].reference(t)
    np.testing.assert_allclose(line.psi_m, 2.5)
    np.testing.assert_allclose(line.u_m, 2.0, rtol=1e-15)
    np.testing.assert_allclose(line.x_m, 1.0 + 2.0 * math.cos(2.5) * t, rtol=1e-14, atol=1e-13)


@settings(max_examples=100, deadline=None)
@given(
    st.sampled_from(sorted(PATHS)),
    st.lists(st.floats(-5.0, 60.0, allow_nan=False), min_size=1, max_size=6),
)
def test_scalar_and_array_calls_agree(name, ts):
    path = PATHS[name]
    arr = path.reference(np.array(ts))
    for i, t in enumerate(ts):
        one = path.reference(t)
        for field in ("x_m", "y_m", "psi_m", "u_m", "v_m", "r_m", "du_m", "dv_m", "dr_m"):
            value = getattr(one, field)
            assert isinstance(value, float)
            assert value == pytest.approx(float(getattr(arr, field)[i]), rel=1e-14, abs=1e-14)
        np.testing.assert_allclose(path.position(t), [one.x_m, one.y_m], rtol=1e-15)


def test_from_function_vectorised_and_scalar_only():
    vec, scal = PATHS["from_function"], PATHS["from_scalar_function"]
    t = np.linspace(0.0, 10.0, 11)
    assert vec.reference(t).u_m.shape == (11,)
    assert vec._vectorised is True
    ref = scal.reference(t)
    assert scal._vectorised is False
    # Trochoid x = 4 sin(0.3t) + t, y = 4 (1 − cos 0.3t): speed² = (1.2c + 1)² + (1.2s)².
    np.testing.assert_allclose(ref.u_m, np.sqrt(2.44 + 2.4 * np.cos(0.3 * t)), rtol=1e-14)
    spiral = FromFunction(lambda t: _spiral(t))
    np.testing.assert_allclose(spiral.reference(2.0).u_m, vec.reference(2.0).u_m, rtol=1e-15)


# ---------------------------------------------------------------------------- waypoints
@pytest.mark.parametrize(
    "points",
    [
        SQUARE,
        [(0, 0), (3, 1), (5, -1)],
        [(1, 1), (2, 3)],
        [(0, 0), (2, 0), (2, 2), (0, 2)],
        [(0, 0), (1, 1), (2, 0), (3, 1), (4, 0)],
    ],
)
def test_waypoints_pass_through_points_at_chord_times(points):
    w = Waypoints(points, speed=1.3)
    pts = np.asarray(points, dtype=float)
    chords = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    np.testing.assert_allclose(w.knots, np.r_[0.0, np.cumsum(chords)] / 1.3, rtol=1e-15)
    np.testing.assert_allclose(w.position(w.knots).T, pts, atol=1e-12)
    # End conditions: velocity `speed` along the end chords, zero acceleration.
    _, dp, ddp, _ = w.derivatives(np.array([0.0, w.t_end]))
    np.testing.assert_allclose(dp[:, 0], 1.3 * (pts[1] - pts[0]) / chords[0], atol=1e-12)
    np.testing.assert_allclose(dp[:, 1], 1.3 * (pts[-1] - pts[-2]) / chords[-1], atol=1e-12)
    np.testing.assert_allclose(ddp, 0.0, atol=1e-10)


def test_waypoints_are_c3_at_the_knots():
    w = PATHS["waypoints"]
    eps = 1e-9
    inner = w.knots[1:-1]
    for k in range(4):
        left = w.derivatives(inner - eps)[k]
        right = w.derivatives(inner + eps)[k]
        assert np.max(np.abs(left - right)) < 1e-6, k
    # ... and the jerk is really moving there (not trivially continuous).
    assert np.min(np.abs(w.derivatives(inner)[3]).max(axis=0)) > 1e-3


def test_waypoints_extension_is_the_tangent_line():
    w = PATHS["waypoints"]
    before = np.array([-5.0, -1.0, -1e-9])
    after = w.t_end + np.array([1e-9, 1.0, 5.0])
    for t, t_b in ((before, 0.0), (after, w.t_end)):
        p, dp, ddp, dddp = w.derivatives(t)
        p_b, dp_b, _, _ = w.derivatives(np.array([t_b]))
        np.testing.assert_allclose(p, p_b + dp_b * (t - t_b), atol=1e-12)
        np.testing.assert_allclose(dp, np.repeat(dp_b, t.size, axis=1), atol=1e-12)
        assert np.all(ddp == 0.0) and np.all(dddp == 0.0)
        np.testing.assert_allclose(np.hypot(*dp), 1.5, rtol=1e-12)
    # C² at the ends: position, velocity, acceleration continue (acceleration is 0).
    for t_b in (0.0, w.t_end):
        lo, hi = w.derivatives(np.array([t_b - 1e-9, t_b + 1e-9]))[2].T
        np.testing.assert_allclose(lo, hi, atol=1e-6)


def test_waypoints_two_points_is_a_straight_line_at_constant_speed():
    w = Waypoints([(1.0, 2.0), (4.0, 6.0)], speed=2.0)
    t = np.linspace(0.0, w.t_end, 50)
    ref = w.reference(t)
    assert w.t_end == pytest.approx(2.5)
    np.testing.assert_allclose(ref.u_m, 2.0, rtol=1e-12)
    np.testing.assert_allclose(ref.psi_m, math.atan2(4.0, 3.0), atol=1e-12)
    np.testing.assert_allclose(ref.r_m, 0.0, atol=1e-12)


def test_waypoints_heading_is_continuous_over_several_turns():
    """A spiral of waypoints turning three times: ψ_m grows through ±π without jumps."""
    a = np.linspace(0.0, 6.0 * math.pi, 40)
    pts = np.stack([(5.0 + a) * np.cos(a), (5.0 + a) * np.sin(a)], axis=1)
    w = Waypoints(pts, speed=2.0)
    t = np.linspace(-2.0, w.t_end + 2.0, 5000)
    psi = w.reference(t).psi_m
    assert np.max(np.abs(np.diff(psi))) < 0.05
    # Monotone between the first and last waypoint segments (the spline leaves along
    # the first chord, not the spiral's tangent, so it straightens briefly at the ends).
    inner = (t > w.knots[1]) & (t < w.knots[-2])
    assert np.all(np.diff(psi[inner]) > 0.0)
    # Three turns, ending along the last chord.
    first, last = np.diff(pts[:2], axis=0)[0], np.diff(pts[-2:], axis=0)[0]
    turn = math.atan2(last[1], last[0]) - math.atan2(first[1], first[0])
    assert psi[0] == pytest.approx(math.atan2(first[1], first[0]), abs=1e-12)
    assert psi[-1] - psi[0] == pytest.approx(turn + 6.0 * math.pi, abs=1e-9)
