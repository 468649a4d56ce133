"""``paths.FromFunction`` from the position alone: derivatives against closed forms, and
the paper-w1 closed loop on it against the closed-form path's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sqp_tube import TubeMPC, paths, simulate
from sqp_tube._differentiate import position_derivatives
from sqp_tube.scenarios import paper_w1

T = np.linspace(0.0, 20.0, 401)
#: Stated accuracy (relative to each derivative's largest magnitude): p, ṗ, p̈, p⃛.
TOLERANCE = {"complex": (1e-14, 1e-11, 1e-11, 1e-11), "finite-difference": (1e-14, 1e-10, 1e-8, 2e-6)}


def _circle(t):
    th = -np.pi / 2 + t / 10.0
    return np.array([10.0 * np.cos(th), 10.0 * np.sin(th)])


CASES = {
    "sinusoid": (paths.Sinusoid(), lambda t: np.array([t, np.sin(t)])),
    "sinusoid-fast": (
        paths.Sinusoid(amplitude=2.0, frequency=3.0, speed=1.5),
        lambda t: np.array([1.5 * t, 2.0 * np.sin(3.0 * t)]),
    ),
    "circle": (paths.Circle(), _circle),
}


@pytest.mark.parametrize("method", ["complex", "finite-difference"])
@pytest.mark.parametrize("case", list(CASES))
def test_derivatives_match_the_closed_forms(case, method):
    exact_path, position = CASES[case]
    path = paths.FromFunction(position, method=method)
    assert path.method == method
    got, exact = path.derivatives(T), exact_path.derivatives(T)
    for k, (g, e, tol) in enumerate(zip(got, exact, TOLERANCE[method], strict=True)):
        scale = np.max(np.abs(e))
        assert np.max(np.abs(g - e)) <= tol * scale, f"derivative {k}"
    ref, ref_exact = path.reference(T), exact_path.reference(T)
    for name in ("psi_m", "u_m", "r_m", "dr_m"):
        np.testing.assert_allclose(getattr(ref, name), getattr(ref_exact, name), atol=1e-5)


def test_auto_picks_complex_for_analytic_numpy_and_finite_differences_otherwise():
    assert paths.FromFunction(lambda t: np.array([t, np.sin(t)])).method == "complex"
    # math.sin rejects complex numbers (and arrays): per-time finite differences
    import math

    scalar_only = paths.FromFunction(lambda t: np.array([t, math.sin(t)]))
    assert scalar_only.method == "finite-difference"
    d = scalar_only.derivatives(np.array([0.3, 1.2]))
    np.testing.assert_allclose(d[3][1], -np.cos([0.3, 1.2]), rtol=1e-6)
    with pytest.raises(ValueError, match="finite-difference"):
        paths.FromFunction(lambda t: np.array([t, math.sin(t)]), method="complex")
    with pytest.raises(ValueError, match="method"):
        paths.FromFunction(lambda t: np.array([t, t]), method="spline")
    with pytest.raises(ValueError, match="shape"):
        paths.FromFunction(lambda t: np.array([t, t, t]))


def test_hand_given_derivatives_still_win():
    calls = []

    def fn(t):
        calls.append(t)
        t = np.asarray(t, dtype=float)
        return (np.stack([t, 0 * t]), np.stack([1 + 0 * t, 0 * t]), np.stack([0 * t, 7 + 0 * t]), np.stack([0 * t] * 2))

    path = paths.FromFunction(fn)
    assert path.method == "given"
    # the (deliberately inconsistent) given p̈ is used as given
    np.testing.assert_array_equal(path.derivatives(np.array([0.5, 1.0]))[2][1], [7.0, 7.0])


def test_finite_difference_stencil_is_exact_on_cubics():
    t = np.array([-1.0, 0.0, 2.5])
    p, d1, d2, d3 = position_derivatives(lambda s: np.array([s**3, 2 * s**2]), t, "finite-difference", step=0.1)
    np.testing.assert_allclose(d1, [3 * t**2, 4 * t], atol=1e-11)
    np.testing.assert_allclose(d2, [6 * t, 4 + 0 * t], atol=1e-9)
    np.testing.assert_allclose(d3, [6 + 0 * t, 0 * t], atol=1e-7)


@pytest.mark.parametrize("method", ["complex", "finite-difference"])
def test_paper_w1_closed_loop_on_the_position_alone_matches_the_closed_form_path(method):
    """The closed loop on the position alone is the closed-form path's. Its tolerances are the
    cold start's: its QPs end at μ ≤ 1e-6 (:class:`sqp_tube.ocp.cone_ipm.ConeInteriorPoint`),
    where the finite-difference reference (1e-10 from the closed form) moved the first thrust
    by 3.8e-3 N and the error states by 2.3e-6 (measured; on Clarabel's tighter tolerances
    before: under 1e-3 N and 1e-6)."""
    sc = paper_w1()
    closed = simulate(TubeMPC(sc.path, config=sc.controller_config()), sc)
    path = paths.FromFunction(lambda t: np.array([t, np.sin(t)]), method=method)
    sc2 = dataclasses.replace(sc, path=path)
    mine = simulate(TubeMPC(path, config=sc2.controller_config()), sc2)
    assert np.max(np.abs(mine.error_states - closed.error_states)) < 1e-5
    assert np.max(np.abs(mine.thrust - closed.thrust)) < 1e-2  # N, of limits ±2000
    m0, m1 = closed.metrics(), mine.metrics()
    for key in ("rms_x_e_after_2s", "rms_y_e_after_2s", "rms_psi_e_after_2s", "tube_containment_share"):
        assert m1[key] == pytest.approx(m0[key], rel=1e-5), key
