"""Resuming: an interrupted campaign completes without recomputing finished runs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from sqp_tube.campaign import CampaignSpec, SerialExecutor, SpecMismatchError, deterministic_part, run_campaign
from sqp_tube.campaign.storage import ROWS_FILE, CampaignStore, read_sessions

SPEC = CampaignSpec(
    runs=6, scenarios=("paper-w1", "line-w1"), controllers=("tube",), duration=1.0, mismatch_percent=20.0, seed=3
)


class CountingExecutor(SerialExecutor):
    """Serial, and remembers every run it was given."""

    def __init__(self) -> None:
        self.seen: list[int] = []

    def imap_unordered(self, fn, items):
        for item in items:
            self.seen.append(item.run_id)
            yield item, fn(item)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = run_campaign(SPEC, tmp_path_factory.mktemp("reference"))
    return {r["run_id"]: deterministic_part(r) for r in out.rows}


def test_stopped_after_k_runs_then_resumed_computes_only_the_rest(tmp_path, reference):
    first = CountingExecutor()
    out1 = run_campaign(SPEC, tmp_path, first, max_new_runs=2)
    assert out1.computed == [0, 1] and not out1.complete and len(out1.rows) == 2
    assert first.seen == [0, 1]

    second = CountingExecutor()
    out2 = run_campaign(SPEC, tmp_path, second, should_stop=lambda n: n >= 2)
    assert second.seen == [2, 3] and out2.skipped == 2 and not out2.complete

    third = CountingExecutor()
    out3 = run_campaign(SPEC, tmp_path, third)
    assert third.seen == [4, 5] and out3.skipped == 4 and out3.complete
    assert {r["run_id"]: deterministic_part(r) for r in out3.rows} == reference
    # nothing was stored twice
    lines = (tmp_path / ROWS_FILE).read_text().splitlines()
    assert sorted(json.loads(line)["run_id"] for line in lines) == list(range(6))
    # a complete campaign run again computes nothing
    fourth = CountingExecutor()
    assert run_campaign(SPEC, tmp_path, fourth).computed == [] and fourth.seen == []
    sessions = read_sessions(tmp_path)
    assert [s["computed"] for s in sessions] == [2, 2, 2, 0]
    assert [s["complete"] for s in sessions] == [False, False, True, True]


def test_killed_midway_then_resumed(tmp_path, reference):
    """Kill a real ``sqp-tube campaign`` process (SIGKILL) after it stored some runs."""
    cmd = [
        sys.executable,
        "-m",
        "sqp_tube",
        "campaign",
        "--runs",
        "6",
        "--scenarios",
        "paper-w1,line-w1",
        "--controllers",
        "tube",
        "--duration",
        "1",
        "--mismatch",
        "20",
        "--seed",
        "3",
        "--workers",
        "0",
        "--quiet",
        "--no-plots",
        "--out",
        str(tmp_path),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    rows_file = tmp_path / ROWS_FILE
    deadline = time.monotonic() + 60.0
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if rows_file.exists() and len(rows_file.read_bytes().splitlines()) >= 2:
                break
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    if proc.returncode == 0:
        pytest.skip("the campaign finished before it could be killed")
    stored = {json.loads(line)["run_id"] for line in rows_file.read_text().splitlines() if line.endswith("}")}
    assert 2 <= len(stored) < 6
    ex = CountingExecutor()
    out = run_campaign(SPEC, tmp_path, ex)
    assert out.complete
    assert set(ex.seen) == set(range(6)) - stored
    assert {r["run_id"]: deterministic_part(r) for r in out.rows} == reference


def test_a_line_cut_short_by_a_crash_is_dropped_and_its_run_redone(tmp_path):
    spec = SPEC.replace(runs=2)
    run_campaign(spec, tmp_path, max_new_runs=1)
    with open(tmp_path / ROWS_FILE, "a") as fh:
        fh.write('{"run_id": 1, "status": "o')  # no newline: the write was interrupted
    ex = CountingExecutor()
    out = run_campaign(spec, tmp_path, ex)
    assert ex.seen == [1] and out.complete
    assert all(line.endswith("}") for line in (tmp_path / ROWS_FILE).read_text().splitlines())


def test_resuming_with_other_parameters_is_refused(tmp_path):
    spec = SPEC.replace(runs=1)
    run_campaign(spec, tmp_path)
    with pytest.raises(SpecMismatchError, match="mismatch_percent"):
        run_campaign(spec.replace(mismatch_percent=10.0), tmp_path)
    with pytest.raises(SpecMismatchError, match="seed"):
        CampaignStore(tmp_path, spec.replace(seed=4))
    # more draws extend the campaign: the stored run is kept
    ex = CountingExecutor()
    out = run_campaign(spec.replace(runs=2), tmp_path, ex)
    assert ex.seen == [1] and out.skipped == 1 and out.complete
