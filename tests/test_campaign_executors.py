"""Executors: the same per-run results in this process, on a process pool and on Dask."""

from __future__ import annotations

import importlib.util

import pytest

from sqp_tube.campaign import (
    CampaignSpec,
    ProcessPoolExecutor,
    SerialExecutor,
    deterministic_part,
    make_executor,
    run_campaign,
)

HAS_DASK = importlib.util.find_spec("distributed") is not None

#: 3 draws × 2 controllers of 2 s, ±20 % mismatch: 6 runs.
SPEC = CampaignSpec(
    runs=3,
    scenarios=("paper-w1", "paper-w2", "circle-w1"),
    controllers=("tube", "mpc1"),
    duration=2.0,
    mismatch_percent=20.0,
    seed=11,
)


def _deterministic(rows):
    return {int(r["run_id"]): deterministic_part(r) for r in rows}


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = run_campaign(SPEC, tmp_path_factory.mktemp("serial"), SerialExecutor())
    assert out.complete and len(out.computed) == 6
    assert all(r["status"] == "ok" for r in out.rows), [r["error"] for r in out.rows]
    return _deterministic(out.rows)


def test_process_pool_gives_the_serial_results(serial, tmp_path):
    with ProcessPoolExecutor(workers=2) as ex:
        out = run_campaign(SPEC, tmp_path, ex)
    assert out.complete
    assert _deterministic(out.rows) == serial
    assert len({r["worker"] for r in out.rows}) >= 1


@pytest.mark.skipif(not HAS_DASK, reason="dask.distributed not installed (pip install sqp_tube[campaign])")
def test_dask_local_cluster_gives_the_serial_results(serial, tmp_path):
    from sqp_tube.campaign import DaskExecutor

    with DaskExecutor("local", workers=2) as ex:
        assert ex.describe().startswith("dask (LocalCluster)")
        out = run_campaign(SPEC, tmp_path, ex)
    assert out.complete
    assert _deterministic(out.rows) == serial


def test_imap_unordered_keeps_a_bounded_window():
    ex = ProcessPoolExecutor(workers=1, window=2)
    try:
        seen = dict(ex.imap_unordered(abs, [-3, -1, -2, -5]))
    finally:
        ex.close()
    assert seen == {-3: 3, -1: 1, -2: 2, -5: 5}


def test_make_executor_choices():
    assert isinstance(make_executor(0), SerialExecutor)
    ex = make_executor(2)
    assert isinstance(ex, ProcessPoolExecutor) and ex.workers == 2
    ex.close()
    with pytest.raises(ValueError, match="workers"):
        ProcessPoolExecutor(workers=-1)
