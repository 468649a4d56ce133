"""Each metric of sqp_tube.metrics on synthetic data with a known answer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sqp_tube import metrics, model
from sqp_tube.params import AUVParams
from sqp_tube.paths import Sinusoid


def test_rms_of_a_sinusoid_over_whole_periods_is_amplitude_over_sqrt2():
    t = np.arange(400) * (2 * np.pi / 100)  # exactly 4 periods, 100 samples each
    s = np.column_stack([3.0 * np.sin(t), -2.0 * np.cos(t)])
    np.testing.assert_allclose(metrics.rms(s), [3.0 / math.sqrt(2), 2.0 / math.sqrt(2)], rtol=1e-12)
    np.testing.assert_allclose(metrics.max_abs(s), [3.0, 2.0], rtol=1e-6)


def test_tracking_errors_overall_and_after_the_approach_stage():
    times = np.arange(41) * 0.1  # 0 … 4 s
    X = np.zeros((41, 6))
    X[:, 0] = np.where(times < 2.0 - 1e-9, 2.0, 0.5)  # x_e: 2 during 20 samples, then 0.5 for 21
    X[:, 1] = -1.0
    X[:, 2] = np.where(times < 2.0 - 1e-9, 0.0, 0.3)
    X[:, 3:] = 99.0  # velocity errors are not tracking errors
    out = metrics.tracking_errors(times, X, after=2.0)
    assert out["rms_x_e"] == pytest.approx(math.sqrt((20 * 4.0 + 21 * 0.25) / 41))
    assert out["rms_x_e_after_2s"] == pytest.approx(0.5)
    assert out["max_abs_x_e"] == pytest.approx(2.0)
    assert out["max_abs_x_e_after_2s"] == pytest.approx(0.5)
    assert out["rms_y_e"] == pytest.approx(1.0)
    assert out["max_abs_psi_e_after_2s"] == pytest.approx(0.3)
    assert out["rms_psi_e_after_2s"] == pytest.approx(0.3)
    assert set(out) == {
        f"{kind}_{a}{w}" for kind in ("rms", "max_abs") for a in metrics.TRACKED_AXES for w in ("", "_after_2s")
    }


def test_tracking_errors_rejects_mismatched_lengths():
    with pytest.raises(ValueError, match="differ in length"):
        metrics.tracking_errors(np.arange(3), np.zeros((4, 6)))


def test_thrust_peaks_and_limits():
    lo, hi = np.array([-2000.0, -2000.0, -1000.0]), np.array([2000.0, 2000.0, 1000.0])
    F = np.array([[100.0, -2000.0, 10.0], [-1500.0, 30.0, 1000.0]])
    out = metrics.thrust_peaks(F, lo, hi)
    assert (out["max_abs_F_u"], out["max_abs_F_v"], out["max_abs_F_r"]) == (1500.0, 2000.0, 1000.0)
    assert out["thrust_within_limits"] is True  # on the limit is inside
    F[1, 2] = 1000.5
    assert metrics.thrust_peaks(F, lo, hi)["thrust_within_limits"] is False
    F[1, 2] = np.nan
    assert metrics.thrust_peaks(F, lo, hi)["thrust_within_limits"] is False


def test_weighted_norm():
    d = np.array([[3.0, 4.0], [1.0, 0.0]])
    np.testing.assert_allclose(metrics.weighted_norm(d), [5.0, 1.0])
    np.testing.assert_allclose(metrics.weighted_norm(d, np.diag([4.0, 1.0])), [math.sqrt(52.0), 2.0])


def test_tube_containment_with_known_violations():
    d = np.array([0.1, 0.5, 0.7, 0.2, 0.5 + 1e-10, 0.9])
    S = np.array([0.5, 0.5, 0.5, 0.5, 0.5, 0.6])
    out = metrics.tube_containment(d, S)
    # inside: 0.1, 0.5 (on the boundary), 0.2, 0.5+1e-10 (within 1e-9) -> 4 of 6
    assert out["tube_containment_share"] == pytest.approx(4 / 6)
    assert out["tube_violations"] == 2
    assert out["tube_largest_violation"] == pytest.approx(0.3)
    assert out["tube_size_max"] == pytest.approx(0.6)
    assert out["tube_size_final"] == pytest.approx(0.6)
    full = metrics.tube_containment(np.zeros(3), np.ones(3))
    assert full["tube_containment_share"] == 1.0 and full["tube_largest_violation"] == 0.0


def test_tube_containment_without_a_tube_is_none():
    out = metrics.tube_containment(np.ones(4), np.full(4, np.nan))
    assert all(v is None for v in out.values())


def test_terminal_entry_first_time_and_stays_after():
    sigma = 0.33
    times = np.arange(6) * 0.5
    norms = np.array([1.0, 0.5, 0.2, 0.4, 0.1, 0.1])
    Z = np.zeros((6, 6))
    Z[:, 0] = norms * 0.6
    Z[:, 4] = -norms * 0.8  # ‖Z‖ = norms
    out = metrics.terminal_entry(times, Z, sigma)
    assert out == {"terminal_first_entry_s": 1.0, "terminal_stays_after_s": 2.0}


def test_terminal_entry_never_inside_or_leaving_at_the_end():
    times = np.arange(4) * 0.1
    Z = np.zeros((4, 6))
    Z[:, 1] = [1.0, 0.9, 0.8, 0.7]
    assert metrics.terminal_entry(times, Z, 0.33) == {
        "terminal_first_entry_s": None,
        "terminal_stays_after_s": None,
    }
    Z[:, 1] = [1.0, 0.1, 0.2, 0.5]
    out = metrics.terminal_entry(times, Z, 0.33)
    assert out["terminal_first_entry_s"] == pytest.approx(0.1)
    assert out["terminal_stays_after_s"] is None
    Z[:, 1] = 0.0  # inside from the start
    assert metrics.terminal_entry(times, Z, 0.33)["terminal_stays_after_s"] == 0.0


def test_closed_loop_cost_by_hand():
    X = np.zeros((2, 6))
    X[0, :2] = [1.0, 2.0]  # XᵀQX = 1 + 4 = 5 (Q = I)
    X[1, 2] = 3.0  # 9
    U = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 1.0]])  # UᵀRU = 0.1, 0.5 (R = 0.1 I)
    J = metrics.closed_loop_cost(X, U, np.eye(6), 0.1 * np.eye(3), dt=0.1)
    assert J == pytest.approx(0.1 * (5.0 + 0.1 + 9.0 + 0.5))
    Q = np.diag([2.0, 1, 1, 1, 1, 1])  # weights enter as given
    assert metrics.closed_loop_cost(X[:1], U[:1], Q, np.zeros((3, 3)), dt=0.5) == pytest.approx(0.5 * 6.0)


def test_applied_error_input_inverts_the_thrust_map():
    params = AUVParams()
    path = Sinusoid()
    times = np.array([0.0, 0.7, 3.1])
    ref = path.reference(times)
    rng = np.random.default_rng(1)
    X = 0.3 * rng.standard_normal((3, 6))
    U = rng.standard_normal((3, 3))
    tau = model.thrust(X, U, ref, params)
    np.testing.assert_allclose(metrics.applied_error_input(X, tau, ref, params), U, atol=1e-12)


def test_latency_percentiles_exclude_the_first_step_and_report_ms():
    s = np.concatenate([[1.0], np.arange(1, 11) * 1e-3])  # cold start 1 s, then 1 … 10 ms
    out = metrics.latency_percentiles(s)
    assert out["max"] == pytest.approx(10.0)
    assert out["median"] == pytest.approx(5.5)
    assert out["p90"] == pytest.approx(np.percentile(np.arange(1, 11), 90))
    assert out["n"] == 10 and out["excluded_first"] == 1
    assert set(out) == {"median", "p90", "p99", "p99.9", "max", "n", "excluded_first"}
    assert metrics.latency_percentiles(s, skip_first=0)["max"] == pytest.approx(1000.0)
    assert metrics.latency_percentiles([0.5])["median"] is None


def test_deadline_misses_exclude_the_first_step():
    s = [0.5, 0.05, 0.1, 0.1000001, 0.2]
    assert metrics.deadline_misses(s, 0.1) == 2  # 0.1 itself meets the deadline
    assert metrics.deadline_misses(s, 0.1, skip_first=0) == 3


def test_largest_slack_and_status_counts():
    out = metrics.largest_slack([0.0, 0.2, 0.1], [0.0, 0.05, 0.0])
    assert out == {"max_slack": 0.2, "max_slack_excl0": 0.05}
    assert metrics.status_counts(["solved", "solved", "max_iter", ""]) == {
        "solved": 2,
        "max_iter": 1,
    }


def test_summarize_collects_every_metric():
    n, dt = 30, 0.1
    times = np.arange(n + 1) * dt
    X = np.zeros((n + 1, 6))
    X[:, 0] = 0.1
    columns = {
        "fallback": np.array([1.0] + [0.0] * (n - 1)),
        "saturated": np.zeros(n),
        "max_slack": np.full(n, 0.01),
        "max_slack_excl0": np.zeros(n),
        "p1_status": np.array(["solved"] * n),
        "p2_status": np.array(["solved"] * (n - 1) + ["max_iter"]),
        "total_s": np.full(n, 2e-3),
    }
    out = metrics.summarize(
        times=times,
        error_states=X,
        thrust=np.zeros((n, 3)),
        error_inputs=np.zeros((n, 3)),
        nominal_states=np.zeros((n, 6)),
        tube_sizes=np.full(n, 0.2),
        tube_distances=np.full(n, 0.1),
        columns=columns,
        tau_min=-np.ones(3),
        tau_max=np.ones(3),
        Q=np.eye(6),
        R=0.1 * np.eye(3),
        sigma=0.33,
        dt=dt,
    )
    assert out["steps"] == n
    assert out["closed_loop_cost"] == pytest.approx(n * dt * 0.01)
    assert out["fallbacks"] == 1
    assert out["tube_containment_share"] == 1.0
    assert out["terminal_first_entry_s"] == 0.0
    assert out["p2_status_counts"] == {"solved": n - 1, "max_iter": 1}
    assert out["latency_total_ms"]["median"] == pytest.approx(2.0)
    assert out["deadline_misses"] == 0
    assert "latency_feedback_ms" not in out  # only the timings given
