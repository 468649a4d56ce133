"""One campaign run: what it builds, what it returns, that it is reproducible from its row."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sqp_tube.campaign.run import build, deterministic_part, execute, flatten_metrics
from sqp_tube.campaign.spec import PERTURBED_PARAMETERS, CampaignSpec, RunSpec, plan
from sqp_tube.disturbances import BoundedRandom
from sqp_tube.params import AUVParams


@pytest.fixture(scope="module")
def runs() -> list[RunSpec]:
    spec = CampaignSpec(
        runs=2, scenarios=("paper-w1", "circle-w1"), controllers=("tube",), duration=1.0, mismatch_percent=20.0
    )
    return plan(spec)


@pytest.fixture(scope="module")
def row(runs) -> dict:
    return execute(runs[0])


def test_build_perturbs_the_plant_not_the_controller(runs):
    run = runs[0]
    controller, sc, plant = build(run)
    nominal = AUVParams()
    assert controller.params == nominal
    for name, factor in zip(PERTURBED_PARAMETERS, run.mismatch, strict=True):
        assert getattr(plant.params, name) == pytest.approx(getattr(nominal, name) * factor, rel=1e-15)
    np.testing.assert_array_equal(plant.params.tau_max, nominal.tau_max)
    assert isinstance(sc.disturbance, BoundedRandom)
    np.testing.assert_array_equal(sc.disturbance.bound, run.disturbance_bound)
    np.testing.assert_array_equal(sc.initial_error, run.initial_error)
    assert sc.duration == run.duration and sc.name == run.scenario
    np.testing.assert_array_equal(controller.config.omega_bar, sc.omega_bar)  # the declared bound
    assert controller.config.qp_time_limit is None  # deterministic


def test_execute_returns_parameters_and_metrics(row, runs):
    assert row["status"] == "ok", row["error"]
    assert RunSpec.from_row(row) == runs[0]
    assert row["steps"] == 10
    assert row["thrust_within_limits"] is True
    assert 0.0 <= row["tube_containment_share"] <= 1.0
    assert row["rms_position_m"] == pytest.approx(math.hypot(row["rms_x_e"], row["rms_y_e"]))
    assert row["latency_total_ms_median"] > 0.0
    assert isinstance(row["p2_status_counts"], str)


def test_a_run_is_reproduced_from_its_stored_row(row):
    again = execute(RunSpec.from_row(row))
    assert deterministic_part(again) == deterministic_part(row)
    assert again["run_wall_s"] != row["run_wall_s"] or again["worker"] == row["worker"]


def test_a_failing_run_is_recorded_not_raised(runs):
    bad = RunSpec.from_row({**runs[0].to_row(), "controller": "no-such-controller"})
    out = execute(bad)
    assert out["status"] == "error"
    assert "no-such-controller" in out["error"]
    assert "rms_position_m" not in out


def test_flatten_metrics_makes_scalars():
    m = {
        "scenario": "s",
        "controller": "tube",
        "backend": "clarabel",
        "dt": 0.1,
        "duration_s": 1.0,
        "rms_x_e": 3.0,
        "rms_y_e": 4.0,
        "rms_x_e_after_2s": None,
        "rms_y_e_after_2s": 1.0,
        "latency_total_ms": {"median": 1.0, "p90": 2.0, "p99": 3.0, "p99.9": 4.0, "max": 5.0, "n": 9},
        "p1_status_counts": {"solved": 3},
        "max_slack": float("nan"),
    }
    out = flatten_metrics(m)
    assert out["rms_position_m"] == 5.0 and out["rms_position_after_2s_m"] is None
    assert out["latency_total_ms_p99"] == 3.0 and "latency_total_ms_n" not in out
    assert out["p1_status_counts"] == '{"solved": 3}'
    assert out["max_slack"] is None
    assert "scenario" not in out and out["controller_name"] == "tube"
