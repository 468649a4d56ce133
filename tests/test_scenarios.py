"""Scenarios: the paper's numbers (SPEC §11), the registry, the initial state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sqp_tube import model, scenarios
from sqp_tube.config import TubeMPCConfig
from sqp_tube.disturbances import Omega1, Omega2
from sqp_tube.paths import Sinusoid


def _check_sinusoid(path):
    assert isinstance(path, Sinusoid)
    t = np.array([0.0, 0.4, 1.3, 7.0, 19.9])
    np.testing.assert_allclose(path.position(t), np.vstack([t, np.sin(t)]), atol=1e-14)


def test_paper_w1_is_spec_section_11():
    sc = scenarios.paper_w1()
    assert sc.name == "paper-w1"
    _check_sinusoid(sc.path)
    assert isinstance(sc.disturbance, Omega1)
    np.testing.assert_array_equal(sc.initial_error, [0.8, 0.8, 0, 0, 0, 0])
    assert (sc.duration, sc.dt, sc.alpha, sc.plant_substeps) == (20.0, 0.1, 0.95, 10)
    np.testing.assert_array_equal(sc.omega_bar, [90.0, 250.0, 10.0])
    assert sc.n_steps == 200
    t = 3.7
    np.testing.assert_allclose(
        sc.disturbance(t, np.zeros(6)),
        [
            90 * math.cos(0.15 * t) * math.sin(0.1 * t),
            250 * math.sin(0.15 * t) * math.cos(0.1 * t),
            10 * math.cos(0.1 * t),
        ],
    )


def test_paper_w2_is_spec_section_11():
    sc = scenarios.paper_w2()
    assert sc.name == "paper-w2"
    _check_sinusoid(sc.path)
    assert isinstance(sc.disturbance, Omega2)
    np.testing.assert_array_equal(sc.initial_error, [0.8, 0.8, 0, 0, 0, 0])
    assert (sc.duration, sc.dt, sc.alpha) == (20.0, 0.1, 0.8)
    np.testing.assert_array_equal(sc.omega_bar, [180.0, 700.0, 40.0])
    x = np.array([0, 0, 0, 1.2, 0.3, -0.2])
    t = 5.0
    u, v, r = 1.2, 0.3, -0.2
    np.testing.assert_allclose(
        sc.disturbance(t, x),
        [
            -80 * v**2 + 180 * math.cos(0.15 * t) * math.sin(0.1 * t),
            -300 * u * r + 500 * math.sin(0.15 * t) * math.cos(0.1 * t),
            10 * u * r + 5 * v**3 + 20 * math.cos(0.1 * t),
        ],
    )


@pytest.mark.parametrize(("name", "alpha", "s0"), [("paper-w1", 0.95, 0.59), ("paper-w2", 0.8, 1.72)])
def test_controller_config_carries_dt_alpha_and_bound(name, alpha, s0):
    sc = scenarios.get(name)
    base = TubeMPCConfig(n1=9, sigma=0.4, dt=0.05, alpha=1.0)
    cfg = sc.controller_config(base)
    assert (cfg.dt, cfg.alpha, cfg.n1, cfg.sigma) == (0.1, alpha, 9, 0.4)
    np.testing.assert_array_equal(cfg.omega_bar, sc.omega_bar)
    # SPEC §9: the "auto" initial tube is 0.59 under ω̄1 and 1.72 under ω̄2
    assert sc.controller_config().initial_tube() == pytest.approx(s0, abs=5e-3)
    with pytest.raises(TypeError, match="base"):
        sc.controller_config({"dt": 0.1})


def test_names_and_get():
    names = scenarios.names()
    assert names[:2] == ["paper-w1", "paper-w2"]
    assert {"circle-w1", "lemniscate-w1", "line-w1", "waypoints-w1"} <= set(names)
    for name in names:
        sc = scenarios.get(name)
        assert sc.name == name
        assert sc.description
        assert sc.n_steps == round(sc.duration / sc.dt)
    assert scenarios.get("paper-w1").path is not scenarios.get("paper-w1").path  # fresh each time


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown scenario 'nope'") as info:
        scenarios.get("nope")
    for name in scenarios.names():
        assert name in str(info.value)


@pytest.mark.parametrize("name", scenarios.names())
def test_initial_state_round_trips_to_the_initial_error(name):
    sc = scenarios.get(name)
    x0 = sc.initial_state()
    assert x0.shape == (6,)
    np.testing.assert_allclose(model.error_state(x0, sc.path.reference(0.0)), sc.initial_error, atol=1e-12)


def test_paper_initial_state_by_hand():
    # ψ_m(0) = atan2(cos 0, 1) = π/4, u_m(0) = √2;
    # x = x_m − (cψ x_e − sψ y_e), y = y_m − (sψ x_e + cψ y_e)
    x0 = scenarios.paper_w1().initial_state()
    c = s = math.sqrt(0.5)
    np.testing.assert_allclose(
        x0,
        [-(c * 0.8 - s * 0.8), -(s * 0.8 + c * 0.8), math.pi / 4, math.sqrt(2), 0.0, 0.0],
        atol=1e-12,
    )


def test_replace_and_validation():
    sc = scenarios.paper_w1()
    short = sc.replace(duration=2.5)
    assert short.n_steps == 25 and short.alpha == sc.alpha and sc.duration == 20.0
    with pytest.raises(ValueError, match="alpha"):
        sc.replace(alpha=1.5)
    with pytest.raises(ValueError, match="initial_error"):
        sc.replace(initial_error=np.zeros(5))
    with pytest.raises(ValueError, match="duration"):
        sc.replace(duration=-1.0)
    with pytest.raises(ValueError, match="omega_bar"):
        sc.replace(omega_bar=[1.0, -2.0, 3.0])
    with pytest.raises(TypeError, match="path"):
        sc.replace(path="sinusoid")
    undisturbed = sc.replace(disturbance=None, omega_bar=None)
    np.testing.assert_array_equal(undisturbed.omega_bar, np.zeros(3))
    default_bound = sc.replace(omega_bar=None)
    np.testing.assert_array_equal(default_bound.omega_bar, Omega1().bound)
    with pytest.raises(ValueError):
        sc.initial_error[0] = 1.0  # read-only
