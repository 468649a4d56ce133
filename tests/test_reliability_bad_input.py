"""Reliability, bad input (issue 7, item 1): a bad measurement, time or path raises a
ValueError that names the problem, or — with ``on_bad_measurement="hold"`` — holds the
last safe thrust and flags the step; nothing non-finite reaches the QP data or the thrust,
and the next good step is the one a controller that never saw the bad input computes."""

from __future__ import annotations

import numpy as np
import pytest

from sqp_tube import AUVParams, model, paths
from sqp_tube.config import TubeMPCConfig
from sqp_tube.controller import TubeMPC
from sqp_tube.disturbances import Omega1
from sqp_tube.plant import Plant

PARAMS = AUVParams()
X0_ERR = np.array([0.8, 0.8, 0.0, 0.0, 0.0, 0.0])
NAN, INF = float("nan"), float("inf")
#: No QP time limit: the twin comparisons must not depend on the machine's load.
BASE = TubeMPCConfig(qp_time_limit=None)
HOLD = BASE.replace(on_bad_measurement="hold")


def good_states(path, n, dt=0.1):
    """The vehicle states of a short closed loop (from a controller that sees only good input)."""
    ctrl = TubeMPC(path, PARAMS, BASE)
    plant = Plant(PARAMS, Omega1(), substeps=10)
    x = model.vehicle_state(X0_ERR, path.reference(0.0))
    xs, taus = [], []
    for k in range(n):
        xs.append(x)
        taus.append(ctrl.step(k * dt, x))
        x = plant.step(x, taus[-1], k * dt, dt)
    return xs, taus


def switchable_sinusoid():
    """The paper's sinusoid as a FromFunction, returning NaN for t in ``window`` (empty at first)."""
    window = [INF, INF]

    def fn(t):
        t = np.asarray(t, dtype=float)
        bad = (t >= window[0]) & (t < window[1])
        p = np.stack([t, np.sin(t)])
        dp = np.stack([np.where(bad, NAN, 1.0 + 0 * t), np.cos(t)])
        return p, dp, np.stack([0 * t, -np.sin(t)]), np.stack([0 * t, -np.cos(t)])

    return paths.FromFunction(fn, name="switchable"), window


def qp_data(ctrl):
    """Copies of the QP data arrays of both problems."""
    out = []
    for prob in (ctrl.p1, ctrl.p2):
        ws = prob.ws
        arrays = {"q": ws.q, "l": ws.l, "u": ws.u, "A_data": ws.A_data, "P_data": ws.P_data}
        if ws.G_data is not None:
            arrays.update(G_data=ws.G_data, g=ws.g)
        out.append({k: v.copy() for k, v in arrays.items()})
    return out


def assert_qp_data_sane(ctrl, reference):
    """No NaN anywhere; infinite bounds only where they were (the frozen pattern)."""
    for data, ref in zip(qp_data(ctrl), reference, strict=True):
        for name, arr in data.items():
            assert not np.any(np.isnan(arr)), f"NaN in {name}"
            if name in ("l", "u"):
                np.testing.assert_array_equal(np.isinf(arr), np.isinf(ref[name]), err_msg=name)
            else:
                assert np.all(np.isfinite(arr)), f"non-finite {name}"


BAD_STATES = [
    (np.zeros(5), "shape"),
    (np.zeros(7), "shape"),
    (np.zeros((2, 6)), "shape"),
    (np.zeros((6, 1)), "shape"),
    (np.zeros((1, 6)), "shape"),
    (3.0, "shape"),
    (None, "shape"),
    ("abcdef", "real numbers"),
    ({"x": 1.0}, "numeric"),
    (np.zeros(6, dtype=complex), "real numbers"),
    (np.zeros(6) + 1e-3j, "real numbers"),
    (np.array(["0.0"] * 6), "real numbers"),
    (np.zeros(6, dtype=bool), "real numbers"),
    ([0.0, 0.0, NAN, 0.0, 0.0, 0.0], "finite"),
    ([0.0, 0.0, 0.0, INF, 0.0, 0.0], "finite"),
    ([0.0, 0.0, 0.0, 0.0, 0.0, -INF], "finite"),
]


@pytest.mark.parametrize("bad, what", BAD_STATES)
def test_bad_state_raises_a_named_error(bad, what):
    ctrl = TubeMPC(paths.Sinusoid(), PARAMS, BASE)
    with pytest.raises(ValueError, match=rf"\bx\b.*{what}|{what}.*\bx\b"):
        ctrl.step(0.0, bad)


@pytest.mark.parametrize(
    "t, what",
    [(NAN, "finite"), (INF, "finite"), (-INF, "finite"), (None, "real number"), ("0.2", "real number"),
     (True, "real number"), (np.array(0.2), "real number"), (np.array([0.2]), "real number"),
     (0.1, "increase"), (0.05, "increase")],
)  # fmt: skip
def test_bad_time_raises_a_named_error(t, what):
    """After a step at t = 0.1: not a number, not finite, repeating or going backwards."""
    path = paths.Sinusoid()
    xs, _ = good_states(path, 3)
    ctrl = TubeMPC(path, PARAMS, BASE)
    ctrl.step(0.0, xs[0])
    ctrl.step(0.1, xs[1])
    with pytest.raises(ValueError, match=rf"\bt\b.*{what}|{what}.*\bt\b"):
        ctrl.step(t, xs[2])


def test_numpy_scalar_times_and_array_likes_are_good_input():
    path = paths.Sinusoid()
    xs, taus = good_states(path, 3)
    ctrl = TubeMPC(path, PARAMS, BASE)
    np.testing.assert_allclose(ctrl.step(np.int64(0), list(xs[0])), taus[0], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ctrl.step(np.float64(0.1), tuple(xs[1])), taus[1], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ctrl.step(np.float32(0.2), xs[2].astype(np.float32)), taus[2], rtol=1e-3, atol=1e-3)


def test_path_returning_nan_in_the_horizon_raises_and_names_the_path():
    path, window = switchable_sinusoid()
    xs, _ = good_states(path, 3)
    ctrl = TubeMPC(path, PARAMS, BASE)
    ctrl.step(0.0, xs[0])
    window[:] = [0.45, 0.5]  # inside the horizon [0.1, 0.8] of the next step
    with pytest.raises(ValueError, match=r"path reference on \[0\.1, 0\.8\d*\] s: .*non-finite"):
        ctrl.step(0.1, xs[1])
    window[:] = [INF, INF]
    tau = ctrl.step(0.1, xs[1])  # the failed step left nothing behind
    assert np.all(np.isfinite(tau)) and not ctrl.last.fallback


def test_nan_in_the_heading_table_is_rejected_up_front():
    """A path with NaN derivatives at 100 < t < 101 would poison the unwrapped heading
    for every later t; the heading table rejects it with the time of the first bad
    value, so a controller whose run reaches that time cannot even be built on it (one
    whose run ends before it can: the table covers what is asked, see
    tests/test_path_span.py)."""

    def fn(t):
        t = np.asarray(t, dtype=float)
        bad = (t > 100.0) & (t < 101.0)
        p = np.stack([np.where(bad, NAN, t), np.sin(t)])
        dp = np.stack([np.where(bad, NAN, 1.0 + 0 * t), np.cos(t)])
        return p, dp, np.stack([0 * t, -np.sin(t)]), np.stack([0 * t, -np.cos(t)])

    path = paths.FromFunction(fn)
    with pytest.raises(ValueError, match=r"non-finite velocity at t = 100\.0"):
        path.reference(150.0)
    with pytest.raises(ValueError, match="non-finite velocity"):
        TubeMPC(paths.FromFunction(fn), PARAMS, HOLD, duration=150.0)


def test_a_failed_first_step_does_not_start_the_run():
    """The nominal system starts at the first good step, not at a rejected one."""
    path, window = switchable_sinusoid()
    xs, _ = good_states(path, 2)
    ctrl = TubeMPC(path, PARAMS, BASE)
    window[:] = [0.2, 0.3]
    with pytest.raises(ValueError, match="path reference"):
        ctrl.step(0.0, xs[0])
    window[:] = [INF, INF]
    ctrl.step(0.1, xs[1])
    np.testing.assert_allclose(ctrl.last.nominal_state, model.error_state(xs[1], path.reference(0.1)), atol=1e-12)


@pytest.mark.parametrize("norm_mode", ["linearized", "soc"])
def test_hold_mode_holds_flags_keeps_the_qp_finite_and_recovers(norm_mode):
    """Every kind of bad input in a row, in hold mode: the last safe thrust each time,
    flagged with the reason; the QP data never sees a NaN; then the good step gives the
    thrust of a twin controller that only ever saw good input."""
    path, window = switchable_sinusoid()
    cfg = HOLD.replace(norm_mode=norm_mode)
    ctrl = TubeMPC(path, PARAMS, cfg)
    twin = TubeMPC(path, PARAMS, cfg.replace(on_bad_measurement="raise"))
    xs, _ = good_states(path, 4)
    for k in range(3):
        tau = ctrl.step(0.1 * k, xs[k])
        np.testing.assert_array_equal(tau, twin.step(0.1 * k, xs[k]))
    safe = tau.copy()
    before = qp_data(ctrl)
    bad_inputs = [(0.3, x) for x, _ in BAD_STATES] + [
        (NAN, xs[3]), (INF, xs[3]), (None, xs[3]), ("0.3", xs[3]),
        (0.2, xs[3]), (0.1, xs[3]),  # repeating, going backwards
    ]  # fmt: skip
    for t, x in bad_inputs:
        held = ctrl.step(t, x)
        np.testing.assert_array_equal(held, safe)
        rec = ctrl.last
        assert rec.bad_measurement and rec.fallback
        assert rec.fallback_reason.startswith("bad measurement: ")
        assert_qp_data_sane(ctrl, before)
    # the path goes bad inside the horizon: held too, also through a separate prepare()
    window[:] = [0.55, 0.6]
    ctrl.prepare(0.3)  # does not raise in hold mode
    np.testing.assert_array_equal(ctrl.step(0.3, xs[3]), safe)
    assert "path reference" in ctrl.last.fallback_reason
    assert_qp_data_sane(ctrl, before)
    window[:] = [INF, INF]
    tau = ctrl.step(0.3, xs[3])
    np.testing.assert_allclose(tau, twin.step(0.3, xs[3]), rtol=1e-9, atol=1e-9)
    assert not ctrl.last.bad_measurement and not ctrl.last.fallback
    assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= PARAMS.tau_max)


def test_hold_record_keeps_numpy_scalar_times():
    ctrl = TubeMPC(paths.Sinusoid(), PARAMS, HOLD)
    ctrl.step(np.float32(0.5), np.full(6, NAN))
    assert ctrl.last.t == 0.5 and ctrl.last.bad_measurement
    ctrl.step("soon", np.zeros(6))
    assert np.isnan(ctrl.last.t)


def test_raise_mode_leaves_no_trace():
    """After each rejected input, the next good step equals a twin's that never saw it."""
    path = paths.Sinusoid()
    ctrl, twin = TubeMPC(path, PARAMS, BASE), TubeMPC(path, PARAMS, BASE)
    xs, _ = good_states(path, 3)
    ctrl.step(0.0, xs[0]), twin.step(0.0, xs[0])
    for bad in ([NAN] * 6, np.zeros(5), np.zeros(6, dtype=complex)):
        with pytest.raises(ValueError):
            ctrl.step(0.1, bad)
    with pytest.raises(ValueError):
        ctrl.step(0.0, xs[1])
    np.testing.assert_allclose(ctrl.step(0.1, xs[1]), twin.step(0.1, xs[1]), rtol=1e-9, atol=1e-9)
