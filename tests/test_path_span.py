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
