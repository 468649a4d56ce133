"""Figures from a controller's History (your own loop and plant) and the x–y plot."""

from __future__ import annotations

import numpy as np
import pytest

from sqp_tube import TubeMPC
from sqp_tube.model import wrap_angle
from sqp_tube.plant import Plant
from sqp_tube.records import History, StepRecord
from sqp_tube.scenarios import paper_w1
from sqp_tube.simulation import SimResult


@pytest.fixture(scope="module")
def own_loop():
    sc = paper_w1()
    ctrl = TubeMPC(sc.path, config=sc.controller_config())
    plant = Plant(ctrl.params, sc.disturbance)
    x = sc.initial_state()
    states, thrusts = [], []
    for k in range(40):
        t = 0.1 * k
        ctrl.prepare(t) if k else None
        tau = ctrl.feedback(t, x)
        states.append(x)
        thrusts.append(tau)
        x = plant.step(x, tau, t, 0.1)
    return sc, ctrl, np.array(states), np.array(thrusts)


def test_from_history_recovers_the_plant_states_and_thrust(own_loop):
    sc, ctrl, states, thrusts = own_loop
    r = SimResult.from_history(ctrl.history, sc.path, params=ctrl.params, config=ctrl.config)
    assert r.n_steps == 39 and r.dt == pytest.approx(0.1)
    np.testing.assert_allclose(r.states[:, [0, 1, 3, 4, 5]], states[:, [0, 1, 3, 4, 5]], atol=1e-12)
    np.testing.assert_allclose(wrap_angle(r.states[:, 2] - states[:, 2]), 0.0, atol=1e-12)
    np.testing.assert_array_equal(r.thrust, thrusts[:-1])
    np.testing.assert_array_equal(r.tube_sizes, ctrl.history.column("tube_size")[:-1])
    m = r.metrics()
    assert m["thrust_within_limits"] is True or m["thrust_within_limits"] == 1
    no_path = SimResult.from_history(ctrl.history)
    assert np.all(np.isnan(no_path.states)) and np.array_equal(no_path.error_states, r.error_states)


def test_from_history_rejects_short_or_irregular_histories():
    h = History(4)
    h.append(StepRecord(t=0.0))
    with pytest.raises(ValueError, match="at least two"):
        SimResult.from_history(h)
    with pytest.raises(TypeError, match="history"):
        SimResult.from_history([1, 2])


def test_tube_band_contains_the_vehicle_where_the_tube_does(own_loop):
    pytest.importorskip("matplotlib")
    from sqp_tube.plotting import _band_scale, tube_band_xy

    sc, ctrl, states, _ = own_loop
    r = SimResult.from_history(ctrl.history, sc.path, config=ctrl.config)
    nominal, left, right = tube_band_xy(r, sc.path)
    radius = r.tube_sizes * _band_scale(r.Qbar)
    np.testing.assert_allclose(np.hypot(*(left - nominal).T), radius, rtol=1e-12)
    np.testing.assert_allclose(np.hypot(*(right - nominal).T), radius, rtol=1e-12)
    inside = r.tube_distances <= r.tube_sizes
    offset = np.hypot(*(states[:-1, :2] - nominal).T)
    assert inside.sum() >= 35
    assert np.all(offset[inside] <= radius[inside] + 1e-9)


def test_figures_from_a_history(own_loop, tmp_path):
    pytest.importorskip("matplotlib")
    from matplotlib.image import imread

    from sqp_tube import plotting

    sc, ctrl, _, _ = own_loop
    files = [
        plotting.plot_path(ctrl.history, tmp_path / "xy.png", reference=sc.path),
        plotting.plot_tube(ctrl.history, tmp_path / "tube.png"),
        plotting.plot_tracking_errors([ctrl.history], tmp_path / "errors.png"),
        plotting.plot_thrust(ctrl.history, None, tmp_path / "thrust.png"),
    ]
    for f in files:
        img = imread(f)
        assert img.shape[0] > 300 and img.shape[1] > 300
        assert np.std(img[..., :3]) > 0.05  # not a blank canvas
    with pytest.raises(ValueError, match="reference"):
        plotting.plot_path(ctrl.history, tmp_path / "no.png")


def test_history_checks_vector_shapes_after_its_fast_path():
    """Once every vector and plan column exists, ``append`` copies through its cached
    columns: a record of another shape is still refused, naming the field, a record
    without a vector field still reads NaN there, and a list is still taken."""
    import numpy as np
    import pytest

    plan = dict(nominal_plan=np.ones((3, 6)), nominal_inputs=np.ones((2, 3)), ancillary_plan=np.ones((3, 6)),
                ancillary_inputs=np.ones((2, 3)), tube_plan=np.ones(3))  # fmt: skip
    h = History(4)
    for k in range(2):  # the second append takes the fast path
        h.append(StepRecord(t=float(k), tau=np.full(3, k), error_state=np.zeros(6), nominal_state=np.zeros(6), **plan))
    assert h._known is not None
    with pytest.raises(ValueError, match="StepRecord.tau has shape"):
        h.append(StepRecord(t=2.0, tau=np.zeros(4), error_state=np.zeros(6), nominal_state=np.zeros(6), **plan))
    h.append(StepRecord(t=2.0, tau=None, error_state=np.zeros(6), nominal_state=np.zeros(6), **plan))
    h.append(StepRecord(t=3.0, tau=[7.0, 8.0, 9.0], error_state=np.zeros(6), nominal_state=np.zeros(6), **plan))
    tau = h.column("tau")
    assert h.column("t").tolist() == [0.0, 1.0, 2.0, 3.0]
    assert tau[1].tolist() == [1.0, 1.0, 1.0] and np.isnan(tau[2]).all() and tau[3].tolist() == [7.0, 8.0, 9.0]
