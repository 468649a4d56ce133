"""Closed-loop simulation: a short run of paper-w1 with the real TubeMPC, and a fake
controller for the paths a controller without a tube takes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sqp_tube import model, scenarios
from sqp_tube.config import TubeMPCConfig
from sqp_tube.controller import DEFAULT_BACKEND, TubeMPC
from sqp_tube.metrics import weighted_norm
from sqp_tube.params import AUVParams
from sqp_tube.plant import Plant
from sqp_tube.records import StepRecord
from sqp_tube.simulation import SimResult, json_ready, simulate

DURATION = 2.0


class LocalGainController:
    """Feedback-linearising ``τ = sat(F0(X̃) + M K X̃)``: the TubeMPC interface, no tube."""

    name = "local-gain"
    backend_name = "none"

    def __init__(self, path, params=None, config=None):
        self.path, self.params = path, params or AUVParams()
        self.config = config or TubeMPCConfig()
        self.last = StepRecord()
        self.resets = 0

    def reset(self):
        self.resets += 1
        self.last = StepRecord()

    def step(self, t, x):
        ref = self.path.reference(t)
        X = model.error_state(x, ref)
        U = self.config.local_gain @ X
        tau = np.clip(model.thrust(X, U, ref, self.params), self.params.tau_min, self.params.tau_max)
        self.last = StepRecord(t=t, tau=tau.copy(), error_state=X)
        return tau


@pytest.fixture(scope="module")
def scenario():
    return scenarios.paper_w1().replace(duration=DURATION)


@pytest.fixture(scope="module", params=sorted({DEFAULT_BACKEND, "osqp"}))
def result(request, scenario):
    ctrl = TubeMPC(scenario.path, config=scenario.controller_config(), backend=request.param)
    return simulate(ctrl, scenario)


def test_shapes_and_names(result):
    n = round(DURATION / 0.1)
    assert (result.scenario, result.controller) == ("paper-w1", "tube")
    assert result.backend in (DEFAULT_BACKEND + "+soc", "osqp")  # norm_mode "auto": cones on Clarabel
    assert result.n_steps == n and result.duration == pytest.approx(DURATION)
    assert result.times.shape == (n,)
    assert result.states.shape == result.error_states.shape == (n + 1, 6)
    assert result.thrust.shape == result.disturbance.shape == result.error_inputs.shape == (n, 3)
    assert result.nominal_states.shape == (n, 6)
    assert result.tube_sizes.shape == result.tube_distances.shape == (n,)
    assert len(result.records) == n
    for name, col in result.columns.items():
        assert col.shape == (n,), name
    np.testing.assert_allclose(result.times, np.arange(n) * 0.1)


def test_arrays_are_consistent(result, scenario):
    np.testing.assert_allclose(result.states[0], scenario.initial_state())
    expected = model.error_state(result.states, scenario.path.reference(result.all_times))
    np.testing.assert_allclose(result.error_states, expected, atol=1e-14)
    np.testing.assert_allclose(result.error_states[0], scenario.initial_error, atol=1e-12)
    # the plant was stepped with the recorded thrust
    plant = Plant(AUVParams(), scenario.disturbance, scenario.plant_substeps)
    for k in (0, 7, result.n_steps - 1):
        nxt = plant.step(result.states[k], result.thrust[k], result.times[k], 0.1)
        np.testing.assert_allclose(result.states[k + 1], nxt, atol=1e-12)
    for k in (0, 5, result.n_steps - 1):
        np.testing.assert_allclose(result.disturbance[k], scenario.disturbance(result.times[k], result.states[k]))
        np.testing.assert_array_equal(result.records[k].tau, result.thrust[k])
        assert result.records[k].t == pytest.approx(result.times[k])


def test_fallbacks_and_slacks_match_the_records(result):
    m = result.metrics()
    assert m["fallbacks"] == result.fallbacks == sum(rec.fallback for rec in result.records)
    assert m["max_slack"] == max(rec.max_slack for rec in result.records)
    assert m["max_slack_excl0"] == max(rec.max_slack_excl0 for rec in result.records)
    total = np.array([rec.total_s for rec in result.records])
    assert m["latency_total_ms"]["max"] == pytest.approx(1e3 * total[1:].max())


def test_thrust_within_limits(result):
    p = AUVParams()
    assert np.all(np.isfinite(result.thrust))
    assert np.all(result.thrust >= p.tau_min) and np.all(result.thrust <= p.tau_max)
    assert result.metrics()["thrust_within_limits"] is True


def test_nominal_and_tube(result, scenario):
    # Z_nom(0) = X̃_e(0); S(0) is the "auto" initial tube; distances are ‖X̃_e − Z_nom‖_Q̄
    np.testing.assert_allclose(result.nominal_states[0], scenario.initial_error, atol=1e-12)
    assert result.tube_sizes[0] == pytest.approx(scenario.controller_config().initial_tube())
    d = weighted_norm(result.error_states[:-1] - result.nominal_states, result.Qbar)
    np.testing.assert_allclose(result.tube_distances, d, atol=1e-9)
    assert result.has_tube
    share = result.metrics()["tube_containment_share"]
    assert share == pytest.approx(np.mean(d <= result.tube_sizes + 1e-9))


def test_error_inputs_reproduce_the_thrust(result, scenario):
    ref = scenario.path.reference(result.times)
    tau = model.thrust(result.error_states[:-1], result.error_inputs, ref, AUVParams())
    np.testing.assert_allclose(tau, result.thrust, atol=1e-8)


def test_save_writes_npz_and_json_that_load_back(result, tmp_path):
    result.save(tmp_path)
    with np.load(tmp_path / "result.npz") as z:
        for name in (
            "times",
            "states",
            "error_states",
            "thrust",
            "disturbance",
            "nominal_states",
            "tube_sizes",
            "tube_distances",
            "error_inputs",
        ):
            np.testing.assert_array_equal(z[name], getattr(result, name))
        np.testing.assert_array_equal(z["col_total_s"], result.columns["total_s"])
        np.testing.assert_array_equal(z["col_p2_status"], result.columns["p2_status"])
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved == json_ready(result.metrics())
    back = SimResult.load(tmp_path)
    assert back.records == []
    assert json_ready(back.metrics()) == saved
    np.testing.assert_array_equal(back.states, result.states)


def test_controller_without_tube(scenario, tmp_path):
    ctrl = LocalGainController(scenario.path)
    r = simulate(ctrl, scenario)
    assert ctrl.resets == 1
    assert r.controller == "local-gain" and not r.has_tube
    assert np.all(np.isnan(r.nominal_states)) and np.all(np.isnan(r.tube_sizes))
    m = r.metrics()
    assert m["tube_containment_share"] is None and m["terminal_first_entry_s"] is None
    assert m["closed_loop_cost"] > 0.0
    r.save(tmp_path)
    assert json.loads((tmp_path / "metrics.json").read_text())["tube_containment_share"] is None
    # the local gain drives a nominal-free, undisturbed error down
    calm = simulate(LocalGainController(scenario.path), scenario.replace(disturbance=None, duration=6.0))
    assert np.linalg.norm(calm.error_states[-1, :2]) < 0.5 * np.linalg.norm(calm.error_states[0, :2])


def test_progress_callback_and_checks(scenario):
    calls = []
    simulate(LocalGainController(scenario.path), scenario, progress=lambda k, n: calls.append((k, n)))
    assert calls[0] == (1, 20) and calls[-1] == (20, 20)
    other = scenarios.paper_w1()
    with pytest.raises(ValueError, match="path"):
        simulate(LocalGainController(other.path), scenario)
    with pytest.raises(ValueError, match="dt"):
        simulate(LocalGainController(scenario.path, config=TubeMPCConfig(dt=0.05)), scenario)


def test_a_paced_loop_calls_each_step_at_its_sampling_instant(scenario):
    """``paced=True``: step k is called no earlier than k δ after step 0 (and not a period
    late), and the closed loop is the back-to-back one."""
    import time

    short = scenario.replace(duration=4 * scenario.dt)
    calls = []

    class Timed(LocalGainController):
        def step(self, t, x):
            calls.append(time.perf_counter())
            return super().step(t, x)

    paced = simulate(Timed(short.path), short, paced=True)
    starts = np.array(calls) - calls[0]
    k = np.arange(4)
    assert np.all(starts >= k * short.dt - 1e-4) and np.all(starts < k * short.dt + 0.05)
    assert np.array_equal(paced.thrust, simulate(LocalGainController(short.path), short).thrust)
