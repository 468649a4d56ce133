"""Results as data frames: ``History.to_pandas``, ``SimResult.to_pandas``, ``campaign.load``."""

from __future__ import annotations

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")

from sqp_tube import TubeMPC, cli, simulate  # noqa: E402
from sqp_tube.baselines import LyapunovMPC  # noqa: E402
from sqp_tube.campaign import load, read_table  # noqa: E402
from sqp_tube.records import (  # noqa: E402
    ERROR_STATE_NAMES,
    NOMINAL_STATE_NAMES,
    PLAN_FIELDS,
    SCALAR_FIELDS,
    THRUST_NAMES,
    History,
    RingBuffer,
    StepRecord,
    history_columns,
)
from sqp_tube.scenarios import paper_w1  # noqa: E402
from sqp_tube.simulation import simresult_columns  # noqa: E402


@pytest.fixture(scope="module")
def three_steps():
    sc = paper_w1()
    ctrl = TubeMPC(sc.path)
    x = sc.initial_state()
    recs = []
    for k in range(3):
        ctrl.step(0.1 * k, x)
        recs.append(ctrl.last)
    return ctrl, recs


def test_history_to_pandas_three_steps_has_documented_columns_and_vectors(three_steps):
    ctrl, recs = three_steps
    df = ctrl.history.to_pandas()
    assert df.shape[0] == 3
    assert list(df.columns) == history_columns(plans=True)
    for k, rec in enumerate(recs):
        assert df["t"][k] == rec.t
        np.testing.assert_array_equal(df.loc[k, list(THRUST_NAMES)].to_numpy(float), rec.tau)
        np.testing.assert_array_equal(df.loc[k, list(ERROR_STATE_NAMES)].to_numpy(float), rec.error_state)
        np.testing.assert_array_equal(df.loc[k, list(NOMINAL_STATE_NAMES)].to_numpy(float), rec.nominal_state)
        for name in PLAN_FIELDS:
            np.testing.assert_array_equal(df[name][k], getattr(rec, name))
        assert df["p1_status"][k] == str(rec.p1_status) == "solved"
        assert df["total_s"][k] == rec.total_s > 0
    # plan shapes follow the horizons
    cfg = ctrl.config
    assert df["nominal_plan"][0].shape == (cfg.n1 + 1, 6)
    assert df["ancillary_inputs"][0].shape == (cfg.n2, 3)
    assert df["fallback"].dtype == bool and df["p1_iterations"].dtype == np.int64


def test_history_without_plans_and_without_vectors():
    h = History(4, plans=False)
    h.append(StepRecord(t=1.0, tau=np.array([1.0, 2.0, 3.0])))
    h.append(StepRecord(t=2.0))  # a record with no thrust reads as NaN
    df = h.to_pandas()
    assert list(df.columns) == history_columns(plans=False)
    np.testing.assert_array_equal(df["tau_u"].to_numpy(), [1.0, np.nan])
    assert np.all(np.isnan(df["x_e"].to_numpy()))
    assert h.column("error_state").shape == (2, 0)


def test_history_ring_keeps_the_last_records_and_appends_into_preallocated_rows():
    h = History(3)
    h.append(StepRecord(t=0.0, tau=np.zeros(3), tube_plan=np.zeros(4)))
    storage = h._buf._cols["tube_plan"]
    for k in range(1, 6):
        h.append(StepRecord(t=float(k), tau=np.full(3, k), tube_plan=np.full(4, k)))
    assert h._buf._cols["tube_plan"] is storage  # no reallocation
    assert h.column("t").tolist() == [3.0, 4.0, 5.0]
    np.testing.assert_array_equal(h.column("tube_plan")[:, 0], [3.0, 4.0, 5.0])
    with pytest.raises(ValueError, match="tube_plan"):
        h.append(StepRecord(tube_plan=np.zeros(5)))
    with pytest.raises(KeyError, match="nope"):
        h.column("nope")
    with pytest.raises(ValueError, match="capacity"):
        History(0)


def test_ring_buffer_is_the_one_behind_the_comparison_logs():
    from sqp_tube.baselines.base import RingLog

    assert RingLog is RingBuffer
    sc = paper_w1()
    ctrl = LyapunovMPC(sc.path)
    x = sc.initial_state()
    for k in range(3):
        ctrl.step(0.1 * k, x)
    np.testing.assert_allclose(ctrl.contraction_log.column("t"), [0.0, 0.1, 0.2])
    assert ctrl.history.to_pandas().shape[0] == 3


def test_simresult_to_pandas_matches_the_arrays_and_round_trips_parquet(tmp_path):
    sc = paper_w1()
    r = simulate(TubeMPC(sc.path), _short(sc))
    df = r.to_pandas()
    assert list(df.columns) == simresult_columns(list(r.columns))
    assert df.shape[0] == r.n_steps
    np.testing.assert_array_equal(df[list(ERROR_STATE_NAMES)].to_numpy(), r.error_states[:-1])
    np.testing.assert_array_equal(df[["x", "y", "psi", "u", "v", "r"]].to_numpy(), r.states[:-1])
    np.testing.assert_array_equal(df[list(THRUST_NAMES)].to_numpy(), r.thrust)
    np.testing.assert_array_equal(df["tube_size"].to_numpy(), r.tube_sizes)
    for name in SCALAR_FIELDS:
        np.testing.assert_array_equal(df[name].to_numpy(float), r.columns[name])
    path = tmp_path / "steps.parquet"
    df.to_parquet(path)
    back = pd.read_parquet(path)
    pd.testing.assert_frame_equal(back, df)


def _short(sc):
    from dataclasses import replace

    return replace(sc, duration=1.0)


def test_campaign_load_round_trips_the_results_table(tmp_path):
    out = tmp_path / "c"
    args = ["campaign", "--runs", "2", "--controllers", "tube,mpc1", "--duration", "0.5", "--workers", "0"]
    assert cli.main([*args, "--scenarios", "paper-w1", "--out", str(out), "--quiet", "--no-plots"]) == 0
    df = load(out)
    rows = read_table(out / "results.parquet")
    assert df.shape[0] == len(rows) == 4
    assert df["run_id"].tolist() == [0, 1, 2, 3]
    for k, row in enumerate(rows):
        for key, value in row.items():
            got = df[key][k]
            if value is None:
                assert got is None or (isinstance(got, float) and np.isnan(got))
            else:
                assert got == value, key
    # without the table, the rows of runs.jsonl
    (out / "results.parquet").unlink()
    pd.testing.assert_series_equal(load(out)["rms_x_e_after_2s"], df["rms_x_e_after_2s"], check_dtype=False)
    with pytest.raises(FileNotFoundError, match="no campaign results"):
        load(tmp_path / "empty")
