"""Disturbances (SPEC §6): the paper's ω1, ω2, and user-defined ones."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sqp_tube.disturbances import (
    BoundedRandom,
    Constant,
    Disturbance,
    FromCallable,
    Omega1,
    Omega2,
    Scaled,
    Sum,
)

_fin = dict(allow_nan=False, allow_infinity=False)
times = st.floats(-100.0, 1000.0, **_fin)
states = st.lists(st.floats(-3.0, 3.0, **_fin), min_size=6, max_size=6).map(np.array)


@settings(max_examples=200, deadline=None)
@given(times, states)
def test_omega1_and_omega2_are_the_spec_formulas(t, x):
    u, v, r = x[3], x[4], x[5]
    w1 = [
        90 * np.cos(0.15 * t) * np.sin(0.1 * t),
        250 * np.sin(0.15 * t) * np.cos(0.1 * t),
        10 * np.cos(0.1 * t),
    ]
    w2 = [
        -80 * v**2 + 180 * np.cos(0.15 * t) * np.sin(0.1 * t),
        -300 * u * r + 500 * np.sin(0.15 * t) * np.cos(0.1 * t),
        10 * u * r + 5 * v**3 + 20 * np.cos(0.1 * t),
    ]
    out1, out2 = Omega1()(t, x), Omega2()(t, x)
    assert out1.shape == out2.shape == (3,)
    np.testing.assert_allclose(out1, w1, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(out2, w2, rtol=1e-12, atol=1e-10)
    assert np.all(np.abs(out1) <= Omega1().bound)  # ω̄1 is ω1's exact supremum


def test_paper_values_at_a_point():
    x = np.array([0.0, 0.0, 0.0, 1.0, 0.5, -0.2])
    t = 10.0  # cos 1.5, sin 1.0, sin 1.5, cos 1.0
    np.testing.assert_allclose(
        Omega1()(t, x),
        [
            90 * math.cos(1.5) * math.sin(1.0),
            250 * math.sin(1.5) * math.cos(1.0),
            10 * math.cos(1.0),
        ],
        rtol=1e-15,
    )
    np.testing.assert_allclose(
        Omega2()(t, x),
        [
            -20.0 + 180 * math.cos(1.5) * math.sin(1.0),
            60.0 + 500 * math.sin(1.5) * math.cos(1.0),
            -2.0 + 0.625 + 20 * math.cos(1.0),
        ],
        rtol=1e-14,
    )


def test_default_and_overridden_bounds():
    np.testing.assert_array_equal(Omega1().bound, [90, 250, 10])
    np.testing.assert_array_equal(Omega2().bound, [180, 700, 40])
    np.testing.assert_array_equal(Omega2(bound=[200, 800, 50]).bound, [200, 800, 50])
    np.testing.assert_array_equal(Omega2().declared_bound, Omega2().bound)
    assert Omega1().name == "omega1" and Omega2().name == "omega2"
    with pytest.raises(ValueError):
        Omega1().bound[0] = 5.0  # read-only


# ------------------------------------------------------------------------ bounded random
def test_bounded_random_never_exceeds_its_bound():
    bound = np.array([150.0, 400.0, 25.0])
    d = BoundedRandom(bound, seed=3, bandwidth=0.8, n_modes=8)
    # By construction: Σ_j |a_ij| ≤ ω̄_i.
    assert np.all(np.abs(d.amplitudes).sum(axis=1) <= bound)
    assert np.all(d.frequencies > 0.0) and np.all(d.frequencies <= 0.8)
    # Dense sampling over 1000 s through the public call.
    t = np.arange(0.0, 1000.0, 0.01)
    x = np.zeros(6)
    w = np.array([d(ti, x) for ti in t])
    assert np.all(np.abs(w) <= bound)
    assert np.all(np.max(np.abs(w), axis=0) > 0.5 * bound)  # it uses its range
    # Smooth: |ω̇| ≤ bandwidth · bound.
    rate = np.abs(np.diff(w, axis=0)) / 0.01
    assert np.all(rate.max(axis=0) <= 0.8 * bound * (1 + 1e-6))


def test_bounded_random_is_reproducible_and_seed_dependent():
    bound = [100.0, 100.0, 10.0]
    x = np.zeros(6)
    t = np.linspace(0.0, 50.0, 101)
    a = np.array([BoundedRandom(bound, seed=7)(ti, x) for ti in t])
    b = np.array([BoundedRandom(bound, seed=7)(ti, x) for ti in t])
    c = np.array([BoundedRandom(bound, seed=8)(ti, x) for ti in t])
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 10.0


def test_bounded_random_zero_axis_and_state_independence():
    d = BoundedRandom([0.0, 50.0, 5.0], seed=1)
    assert d(12.3, np.zeros(6))[0] == 0.0
    np.testing.assert_array_equal(d(12.3, np.zeros(6)), d(12.3, np.ones(6)))


@pytest.mark.parametrize(
    "kwargs",
    [dict(bandwidth=0.0), dict(bandwidth=float("nan")), dict(n_modes=0), dict(n_modes=2.5)],
)
def test_bounded_random_rejects_bad_settings(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        BoundedRandom([1.0, 1.0, 1.0], **kwargs)


# -------------------------------------------------------------- constant, callable, scaled
def test_constant():
    d = Constant([30.0, -20.0, 2.0])
    out = d(5.0, np.zeros(6))
    np.testing.assert_array_equal(out, [30.0, -20.0, 2.0])
    np.testing.assert_array_equal(d.bound, [30.0, 20.0, 2.0])
    out[0] = 99.0  # the caller's copy
    assert d(5.0, np.zeros(6))[0] == 30.0
    assert Constant([1.0, 0.0, 0.0], bound=[5.0, 5.0, 5.0]).bound[0] == 5.0
    with pytest.raises(ValueError, match="below"):
        Constant([10.0, 0.0, 0.0], bound=[5.0, 5.0, 5.0])
    with pytest.raises(ValueError, match="w must"):
        Constant([1.0, float("nan"), 0.0])


def test_from_callable_passes_values_and_checks_them():
    d = FromCallable(lambda t, x: (t, x[3], 1.0), bound=[10.0, 10.0, 1.0], name="ramp")
    np.testing.assert_array_equal(d(2.0, np.arange(6.0)), [2.0, 3.0, 1.0])
    assert d.name == "ramp"
    bad_shape = FromCallable(lambda t, x: np.zeros(2), bound=[1.0, 1.0, 1.0], name="short")
    with pytest.raises(ValueError, match="short"):
        bad_shape(0.0, np.zeros(6))
    nan = FromCallable(lambda t, x: [0.0, math.nan, 0.0], bound=[1.0, 1.0, 1.0], name="holey")
    with pytest.raises(ValueError, match="holey"):
        nan(0.0, np.zeros(6))
    junk = FromCallable(lambda t, x: "abc", bound=[1.0, 1.0, 1.0], name="junk")
    with pytest.raises(ValueError, match="junk"):
        junk(0.0, np.zeros(6))
    with pytest.raises(TypeError, match="callable"):
        FromCallable(3.0, bound=[1.0, 1.0, 1.0])


def test_scaled_keeps_the_declared_bound():
    inner = Omega2()
    d = Scaled(inner, 2.0)
    x = np.array([0.0, 0.0, 0.0, 1.0, 0.3, 0.2])
    np.testing.assert_allclose(d(3.0, x), 2.0 * inner(3.0, x), rtol=1e-15)
    np.testing.assert_array_equal(d.bound, inner.bound)
    np.testing.assert_array_equal(d.declared_bound, inner.bound)
    np.testing.assert_array_equal(d.actual_bound, 2.0 * inner.bound)
    np.testing.assert_array_equal(Scaled(inner, -0.5).actual_bound, 0.5 * inner.bound)
    assert "omega2" in d.name
    with pytest.raises(ValueError, match="factor"):
        Scaled(inner, float("inf"))
    with pytest.raises(TypeError, match="inner"):
        Scaled(lambda t, x: np.zeros(3), 2.0)


def test_sum():
    a, b = Omega1(), Constant([5.0, -5.0, 1.0])
    s = a + b
    assert isinstance(s, Sum)
    x = np.zeros(6)
    np.testing.assert_allclose(s(4.0, x), a(4.0, x) + b(4.0, x), rtol=1e-15)
    np.testing.assert_array_equal(s.bound, a.bound + b.bound)


@pytest.mark.parametrize(
    "bound",
    [
        [1.0, 2.0],
        [[1.0, 2.0, 3.0]],
        [1.0, -2.0, 3.0],
        [1.0, float("nan"), 3.0],
        [1.0, float("inf"), 3.0],
        "abc",
    ],
)
def test_bad_bounds_name_the_disturbance(bound):
    with pytest.raises(ValueError, match="bound"):
        FromCallable(lambda t, x: np.zeros(3), bound=bound, name="mine")
    with pytest.raises(ValueError, match="omega2"):
        Omega2(bound=bound)
    with pytest.raises(ValueError, match="bounded_random"):
        BoundedRandom(bound)


def test_base_class_is_abstract():
    with pytest.raises(TypeError):
        Disturbance([1.0, 1.0, 1.0], "x")  # type: ignore[abstract]
