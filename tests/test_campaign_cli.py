"""``sqp-tube campaign`` end to end, its usage errors, and the summary statistics."""

from __future__ import annotations

import importlib.util
import json
import re

import numpy as np
import pytest
from helpers import HAS_MPL

from sqp_tube import cli
from sqp_tube.campaign.storage import read_table, write_table
from sqp_tube.campaign.summary import paired_comparison, summarize_runs, summary_table

HAS_ARROW = importlib.util.find_spec("pyarrow") is not None

ARGS = [
    "campaign",
    "--runs",
    "2",
    "--controllers",
    "tube,mpc1",
    "--duration",
    "1",
    "--mismatch",
    "20",
    "--workers",
    "0",
    "--scenarios",
    "paper-w1,circle-w1",
]


def test_campaign_command_writes_table_summary_figures_and_report(tmp_path, capsys):
    out = tmp_path / "c"
    assert cli.main([*ARGS, "--out", str(out)]) == 0
    printed = capsys.readouterr()
    assert "4/4 runs stored (computed 4, skipped 0)" in printed.out
    assert re.search(r"^campaign: 100%\|#+\| 4/4 ", printed.err, re.M)  # the progress bar's last line
    table = out / ("results.parquet" if HAS_ARROW else "results.csv")
    rows = read_table(table)
    assert sorted(int(r["run_id"]) for r in rows) == [0, 1, 2, 3]
    assert {r["controller"] for r in rows} == {"tube", "mpc1"}
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["per_controller"]) == {"tube/clarabel", "mpc1/clarabel"}
    assert summary["per_controller"]["tube/clarabel"]["thrust_within_limits_share"] == 1.0
    assert summary["per_controller"]["mpc1/clarabel"]["tube_containment_mean"] is None
    report = (out / "report.md").read_text()
    assert "| tube | clarabel | 2 | 0 |" in report and "## Throughput" in report
    if HAS_MPL:
        assert {p.name for p in (out / "figures").iterdir()} == {
            "rms_error_distribution.png",
            "tube_containment_distribution.png",
            "latency_distribution.png",
        }
    # the same command again: nothing recomputed
    assert cli.main([*ARGS, "--out", str(out), "--quiet", "--no-plots"]) == 0
    assert "(computed 0, skipped 4)" in capsys.readouterr().out


def test_campaign_stopped_by_max_runs_says_how_to_continue(tmp_path, capsys):
    assert cli.main([*ARGS, "--out", str(tmp_path), "--max-runs", "1", "--quiet", "--no-plots"]) == 0
    captured = capsys.readouterr()
    assert "1/4 runs stored" in captured.out and "rerun the same command" in captured.err
    assert "incomplete: 1 of 4 runs" in (tmp_path / "report.md").read_text()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--controllers", "nope"], "unknown controller 'nope'"),
        (["--backend", "nope"], "unknown or unavailable QP back-end"),
        (["--scenarios", "nowhere"], "unknown scenario"),
        (["--mismatch", "150"], "mismatch_percent"),
        (["--runs", "0"], "runs"),
        (["--workers", "-1"], "--workers"),
    ],
)
def test_campaign_usage_errors_exit_2(tmp_path, capsys, extra, message):
    assert cli.main([*ARGS, "--out", str(tmp_path), *extra]) == 2
    assert message in capsys.readouterr().err


def test_campaign_with_other_parameters_in_the_same_directory_exits_2(tmp_path, capsys):
    base = [*ARGS, "--runs", "1", "--controllers", "mpc1", "--out", str(tmp_path), "--quiet", "--no-plots"]
    assert cli.main(base) == 0
    assert cli.main([*base, "--seed", "5"]) == 2
    assert "another spec" in capsys.readouterr().err


def _row(run_id, draw, controller, rms, share=None, ok=True, within=True, p99=10.0, fallbacks=0):
    return {
        "run_id": run_id,
        "draw": draw,
        "controller": controller,
        "backend": "b",
        "status": "ok" if ok else "error",
        "rms_position_m": rms if ok else None,
        "rms_position_after_2s_m": rms / 2,
        "rms_psi_e": 0.1,
        "thrust_within_limits": within,
        "tube_containment_share": share,
        "fallbacks": fallbacks,
        "latency_total_ms_median": 5.0,
        "latency_total_ms_p99": p99,
        "latency_total_ms_max": 2 * p99,
        "deadline_misses": 0,
    }


def test_summary_statistics_values():
    rows = [_row(i, i, "tube", rms=0.1 * (i + 1), share=1.0 if i else 0.5, fallbacks=i % 2) for i in range(10)]
    rows += [_row(10 + i, i, "mpc1", rms=0.2 * (i + 1), p99=20.0) for i in range(10)]
    rows.append(_row(20, 10, "mpc1", rms=0.0, ok=False))
    s = summarize_runs(rows)
    t = s["tube/b"]
    assert t["runs"] == 10 and t["failed_runs"] == 0
    assert t["rms_position_m_mean"] == pytest.approx(0.55)
    assert t["rms_position_m_p95"] == pytest.approx(np.percentile(0.1 * np.arange(1, 11), 95))
    assert t["tube_containment_mean"] == pytest.approx(0.95)
    assert t["tube_fully_contained_runs_share"] == pytest.approx(0.9)
    assert t["fallback_steps"] == 5 and t["runs_with_fallback_share"] == 0.5
    m = s["mpc1/b"]
    assert m["runs"] == 11 and m["failed_runs"] == 1 and m["tube_containment_mean"] is None
    assert m["latency_p99_ms_p95"] == 20.0 and m["latency_max_ms"] == 40.0
    assert m["thrust_within_limits_share"] == 1.0
    p = paired_comparison(rows)["mpc1/b"]
    assert p["draws"] == 10 and p["reference_better_share"] == 1.0
    assert p["mean_difference"] == pytest.approx(0.55)
    assert "| tube | b | 10 | 0 | 0.5500 |" in summary_table(s)


def test_table_round_trip_with_missing_values(tmp_path):
    rows = [{"run_id": 1, "a": 1.5, "b": None}, {"run_id": 0, "a": None, "c": "x"}]
    path = write_table(rows, tmp_path, "csv")
    back = read_table(path)
    assert [r["run_id"] for r in back] == ["0", "1"] and back[0]["a"] == "" and back[1]["c"] == ""
    if HAS_ARROW:
        back = read_table(write_table(rows, tmp_path, "parquet"))
        assert back == [{"run_id": 0, "a": None, "b": None, "c": "x"}, {"run_id": 1, "a": 1.5, "b": None, "c": None}]
