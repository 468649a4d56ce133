"""A path defined only over the mission's span can be used: the heading table and the
feed-forward check look only as far as they are asked."""

from __future__ import annotations

import numpy as np
import pytest

from sqp_tube import TubeMPC, paths
from sqp_tube.plant import Plant
from sqp_tube.scenarios import paper_w1

END = 20.0


def _mission_path():
    """The paper's sinusoid as a user path that refuses times past ``END`` (s)."""

    def fn(t):
        t = np.asarray(t, dtype=float)
        if np.any(t > END + 5.0):
            raise ValueError(f"the mission path ends at {END + 5.0} s")
        return np.stack([t, np.sin(t)])

    return paths.FromFunction(fn, name="mission")


def test_a_path_defined_for_the_mission_only_runs_it():
    path = _mission_path()
    with pytest.raises(ValueError, match="t = 25"):  # the default check covers 60 s and names the time
        TubeMPC(path, config=paper_w1().controller_config(), backend="clarabel")
    sc = paper_w1()
    ctrl = TubeMPC(path, config=sc.controller_config(), backend="clarabel", duration=END)
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    for k in range(30):
        tau = ctrl.step(k * sc.dt, x)
        assert np.all(np.isfinite(tau)) and not ctrl.last.fallback
        x = plant.step(x, tau, k * sc.dt, sc.dt)
    # the heading of the table agrees with the closed-form path's
    ref, want = path.reference(np.linspace(0, END, 41)), paths.Sinusoid().reference(np.linspace(0, END, 41))
    np.testing.assert_allclose(ref.psi_m, want.psi_m, atol=1e-9)


def test_an_error_a_vectorised_fn_raises_is_passed_on_not_retried_per_time():
    """A path function that takes arrays and refuses some times fails in one call per
    evaluation of the stencil, not once per time (a path check of the mission path over
    60 s called it 2.5 million times); a function of scalars only is still called per time."""
    calls: list[int] = []

    def vectorised(t):
        calls.append(np.size(t))
        t = np.asarray(t, dtype=float)
        if np.any(t > END + 5.0):
            raise ValueError("past the mission's end")
        return np.stack([t, np.sin(t)])

    path = paths.FromFunction(vectorised, name="mission")
    calls.clear()
    with pytest.raises(ValueError, match="past the mission's end"):
        path.reference(np.linspace(0.0, 30.0, 301))
    assert 1 <= len(calls) <= 10 and min(calls) > 1  # array calls only
    calls.clear()
    ref = path.reference(np.linspace(0.0, 20.0, 201))
    assert len(calls) <= 10 and np.all(np.isfinite(ref.psi_m))

    def given(t):  # the derivatives too, for arrays of times
        calls.append(np.size(t))
        t = np.asarray(t, dtype=float)
        if np.any(t > END + 5.0):
            raise ValueError("past the mission's end")
        z = np.zeros_like(t)
        return (np.stack([t, np.sin(t)]), np.stack([z + 1.0, np.cos(t)]), np.stack([z, -np.sin(t)]),
                np.stack([z, -np.cos(t)]))  # fmt: skip

    path = paths.FromFunction(given, name="mission, given")
    calls.clear()
    with pytest.raises(ValueError, match="past the mission's end"):
        path.reference(np.linspace(0.0, 30.0, 301))
    assert 1 <= len(calls) <= 3 and min(calls) > 1
    np.testing.assert_allclose(path.reference(np.linspace(0.0, 20.0, 201)).psi_m,
                               paths.Sinusoid().reference(np.linspace(0.0, 20.0, 201)).psi_m, atol=1e-12)  # fmt: skip

    def scalar_only(t):
        calls.append(np.size(t))
        return np.array([float(t), np.sin(float(t))])  # float(t) refuses arrays: TypeError

    path = paths.FromFunction(scalar_only, name="scalar")
    calls.clear()
    ref = path.reference(np.linspace(0.0, 2.0, 21))
    assert set(calls) == {1} and len(calls) > 21  # per time, the stencil's times included
    want = paths.Sinusoid().reference(np.linspace(0.0, 2.0, 21))
    np.testing.assert_allclose(ref.psi_m, want.psi_m, atol=1e-8)
