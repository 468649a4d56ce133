"""Bad input is rejected at the boundary with a ValueError that names the argument."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sqp_tube import model
from sqp_tube.params import AUVParams
from sqp_tube.paths import Circle, FromFunction, Lemniscate, Line, Sinusoid, Waypoints
from sqp_tube.plant import Plant

NAN, INF = float("nan"), float("inf")
GOOD_X = np.array([0.0, 0.0, 0.1, 1.0, 0.0, 0.0])
GOOD_TAU = np.array([100.0, 0.0, 0.0])


# ------------------------------------------------------------------------ model inputs
@pytest.mark.parametrize(
    "bad",
    [
        np.zeros(5),
        np.zeros(7),
        np.zeros((6, 2)),
        3.0,
        [0, 0, NAN, 0, 0, 0],
        [0, INF, 0, 0, 0, 0],
        ["a"] * 6,
        None,
    ],
)
def test_check_state_rejects_bad_states(bad):
    with pytest.raises(ValueError, match="Z_meas"):
        model.check_state(bad, "Z_meas")


def test_check_state_accepts_batches_and_other_sizes():
    assert model.check_state(np.zeros((4, 6))).shape == (4, 6)
    assert model.check_state([1, 2, 3], "tau", size=3).dtype == np.float64
    with pytest.raises(ValueError, match="tau"):
        model.check_state([1.0, NAN, 0.0], "tau", size=3)


# ------------------------------------------------------------------------------ plant
@pytest.mark.parametrize("x", [np.zeros(5), np.zeros((2, 6)), [0, 0, 0, NAN, 0, 0], [INF] * 6])
def test_plant_step_rejects_bad_state(x):
    with pytest.raises(ValueError, match=r"\bx\b"):
        Plant().step(x, GOOD_TAU, 0.0, 0.1)


@pytest.mark.parametrize("tau", [np.zeros(2), np.zeros((1, 3)), [0.0, NAN, 0.0], [INF, 0.0, 0.0]])
def test_plant_step_rejects_bad_thrust(tau):
    with pytest.raises(ValueError, match="tau"):
        Plant().step(GOOD_X, tau, 0.0, 0.1)


@pytest.mark.parametrize(
    "t, dt, name",
    [
        (NAN, 0.1, "t"),
        (INF, 0.1, "t"),
        (0.0, 0.0, "dt"),
        (0.0, -0.1, "dt"),
        (0.0, NAN, "dt"),
        (0.0, INF, "dt"),
    ],
)
def test_plant_step_rejects_bad_times(t, dt, name):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        Plant().step(GOOD_X, GOOD_TAU, t, dt)


# ------------------------------------------------------------------------------ paths
@pytest.mark.parametrize(
    "path", [Sinusoid(), Circle(), Lemniscate(), Line(), Waypoints([(0, 0), (1, 1), (2, 0)])]
)
def test_reference_rejects_nan_time(path):
    for bad in (NAN, [0.0, NAN], INF):
        with pytest.raises(ValueError, match=r"\bt\b"):
            path.reference(bad)
    with pytest.raises(ValueError, match=r"\bt\b"):
        path.reference(np.zeros((2, 2)))


def test_path_with_vanishing_speed_is_rejected():
    # ṗ = (3(t − 2)², 0): stops at t = 2 without turning.
    stop = FromFunction(
        lambda t: (
            np.stack([(t - 2.0) ** 3, 0 * t]),
            np.stack([3 * (t - 2.0) ** 2, 0 * t]),
            np.stack([6 * (t - 2.0), 0 * t]),
            np.stack([6 + 0 * t, 0 * t]),
        )
    )
    assert stop.reference(1.0).u_m == pytest.approx(3.0)
    with pytest.raises(ValueError, match="speed vanishes"):
        stop.reference(2.0)
    with pytest.raises(ValueError, match="speed vanishes"):
        stop.reference(np.array([0.0, 1.0, 2.0]))


def test_path_that_reverses_is_rejected_not_hung():
    """x_m = cos t reverses at t = kπ: the heading jumps by π there on every grid.
    (The heading-branch table used to refine forever on such a path.)"""
    back_and_forth = FromFunction(
        lambda t: (
            np.stack([np.cos(t), 0 * t]),
            np.stack([-np.sin(t), 0 * t]),
            np.stack([-np.cos(t), 0 * t]),
            np.stack([np.sin(t), 0 * t]),
        )
    )
    with pytest.raises(ValueError, match="speed vanishes"):
        back_and_forth.reference(1.0)


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: Circle(speed=0.0), "speed"),
        (lambda: Circle(speed=NAN), "speed"),
        (lambda: Circle(radius=0.0), "radius"),
        (lambda: Sinusoid(speed=0.0), "speed"),
        (lambda: Sinusoid(frequency=-1.0), "frequency"),
        (lambda: Sinusoid(amplitude=INF), "amplitude"),
        (lambda: Line(speed=-1.0), "speed"),
        (lambda: Line(start=(0.0, NAN)), "start"),
        (lambda: Lemniscate(size=0.0), "size"),
        (lambda: Lemniscate(center=(1.0, 2.0, 3.0)), "center"),
    ],
)
def test_bad_path_parameters(make, name):
    with pytest.raises(ValueError, match=name):
        make()


def test_from_function_with_wrong_output_shapes():
    bad = FromFunction(lambda t: (np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)))
    with pytest.raises(ValueError, match="shape"):
        bad.reference(1.0)
    with pytest.raises(TypeError, match="callable"):
        FromFunction("not a function")  # type: ignore[arg-type]


# -------------------------------------------------------------------------- waypoints
@pytest.mark.parametrize(
    "points, match",
    [
        ([(0.0, 0.0)], "shape"),
        ([0.0, 1.0, 2.0], "shape"),
        ([(0, 0, 0), (1, 1, 1)], "shape"),
        ([(0.0, 0.0), (1.0, NAN)], "finite"),
        ([(0.0, 0.0), (INF, 1.0)], "finite"),
        ([(0.0, 0.0), (1.0, 1.0), (1.0, 1.0), (2.0, 0.0)], "distinct"),
        ([("a", "b"), ("c", "d")], "numeric"),
        ([(0.0, 0.0), (1.0, 0.0), (0.0, 0.0)], "stops"),  # a reversal: speed vanishes
    ],
)
def test_waypoints_bad_points(points, match):
    with pytest.raises(ValueError, match=rf"points.*{match}|{match}.*points"):
        Waypoints(points)


@pytest.mark.parametrize("speed", [0.0, -1.0, NAN, INF])
def test_waypoints_bad_speed(speed):
    with pytest.raises(ValueError, match="speed"):
        Waypoints([(0, 0), (1, 0)], speed=speed)


def test_waypoints_does_not_alias_its_input():
    pts = np.array([(0.0, 0.0), (1.0, 0.0), (2.0, 1.0)])
    w = Waypoints(pts)
    pts[1] = (5.0, 5.0)
    np.testing.assert_allclose(w.position(w.knots[1]), [1.0, 0.0], atol=1e-12)


# ------------------------------------------------------------------------- parameters
@pytest.mark.parametrize(
    "field, value",
    [
        ("m_x", 0.0),
        ("m_y", -1.0),
        ("m_psi", 0.0),
        ("f_u_max", 0.0),
        ("f_v_max", -5.0),
        ("f_r_max", 0.0),
        ("f_u_min", 5.0),
        ("f_r_min", 0.0),
        ("d_u", -1.0),
        ("x_u", -0.1),
        ("m_x", NAN),
        ("d_v", INF),
    ],
)
def test_auv_params_reject_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        AUVParams(**{field: value})


def test_auv_params_reject_non_numbers():
    with pytest.raises(TypeError, match="m_x"):
        AUVParams(m_x="283.6")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="f_u_max"):
        AUVParams(f_u_max=True)


def test_auv_params_defaults_and_derived_arrays():
    p = AUVParams()
    np.testing.assert_array_equal(p.mass_matrix_diag, [283.6, 593.2, 29.0])
    np.testing.assert_array_equal(p.tau_max, [2000.0, 2000.0, 1000.0])
    np.testing.assert_array_equal(p.tau_min, [-2000.0, -2000.0, -1000.0])
    assert AUVParams(f_u_min=-500.0).tau_min[0] == -500.0
    assert math.isclose(p.d_v, 503.8)
