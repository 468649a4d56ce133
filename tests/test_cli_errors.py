"""No silent failure on the command line: every error is one line ``sqp-tube: error: …``
naming the option, exit code 2, no traceback; output folders and durations are checked
before any work starts."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import sqp_tube
from sqp_tube import cli
from sqp_tube.cli_checks import BYTES_PER_STEP, MEMORY_BOUND, check_duration, check_out_dir
from sqp_tube.registry import UsageError

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "sqp_tube", *args], capture_output=True, text=True, timeout=120, cwd=ROOT, env=env
    )


def assert_one_line_error(proc: subprocess.CompletedProcess, *fragments: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("sqp-tube: error: ")
    for f in fragments:
        assert f in lines[0]


@pytest.fixture
def a_file(tmp_path) -> Path:
    f = tmp_path / "a-file"
    f.write_text("not a folder")
    return f


@pytest.mark.parametrize("command", [["simulate"], ["reproduce", "--quick"], ["bench", "latency"],
                                     ["campaign", "--runs", "1", "--workers", "0"]])
def test_out_that_is_a_file_is_refused_before_any_work(command, a_file):
    proc = run_cli(*command, "--out", str(a_file), "--quiet")
    assert_one_line_error(proc, "--out", "exists and is not a directory")
    assert a_file.read_text() == "not a folder"


def test_out_under_a_file_and_on_a_read_only_place(a_file, tmp_path):
    assert_one_line_error(run_cli("simulate", "--out", str(a_file / "sub"), "--quiet"), "--out", "cannot be written")
    assert_one_line_error(run_cli("simulate", "--out", "/proc/sqp-tube-out", "--quiet"), "--out", "cannot be written")


@pytest.mark.parametrize(
    ("duration", "fragment"),
    [("0.05", "shorter than one sampling interval δ = 0.1 s"), ("inf", "must be a finite number"),
     ("1e9", "at most 346368 steps")],
)
def test_bad_durations(duration, fragment, tmp_path):
    proc = run_cli("simulate", "--duration", duration, "--out", str(tmp_path / "o"), "--quiet")
    assert_one_line_error(proc, "--duration", fragment)
    assert not (tmp_path / "o").exists()  # refused before the output folder was made


def test_campaign_duration_is_checked_too(tmp_path):
    proc = run_cli("campaign", "--runs", "1", "--duration", "1e9", "--out", str(tmp_path / "c"), "--quiet")
    assert_one_line_error(proc, "--duration", "steps of δ = 0.1 s")


def test_backend_that_fails_the_self_check_is_refused(tmp_path):
    import solvers

    if "qpsolvers:quadprog" not in solvers.available(include_failing=True):
        pytest.skip("quadprog not installed")
    proc = run_cli("simulate", "--backend", "qpsolvers:quadprog", "--out", str(tmp_path / "o"), "--quiet")
    assert_one_line_error(proc, "qpsolvers:quadprog", "fails the self-check", "available back-ends: osqp, clarabel")


def test_version():
    proc = run_cli("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"sqp-tube {sqp_tube.__version__}"


# --------------------------------------------------------------------- the helpers
def test_check_out_dir_creates_and_probes(tmp_path):
    out = check_out_dir(tmp_path / "a" / "b")
    assert out.is_dir() and list(out.iterdir()) == []  # the probe file is gone
    with pytest.raises(UsageError, match="--bench-out '/proc/x' cannot be written"):
        check_out_dir("/proc/x", option="--bench-out")


def test_check_duration_bounds():
    assert check_duration(0.1, 0.1) == 0.1
    max_steps = MEMORY_BOUND // BYTES_PER_STEP
    assert check_duration(max_steps * 0.1, 0.1) == pytest.approx(max_steps * 0.1)
    with pytest.raises(UsageError, match=f"at most {max_steps} steps"):
        check_duration((max_steps + 1) * 0.1, 0.1)


def test_oserror_while_writing_is_one_line(monkeypatch, capsys, tmp_path):
    def full(*_a, **_k):
        raise OSError(28, "No space left on device", str(tmp_path / "result.npz"))

    monkeypatch.setattr(cli.SimResult, "save", full)
    assert cli.main(["simulate", "--duration", "0.2", "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"sqp-tube: error: cannot write the output ({tmp_path / 'result.npz'}: No space left on device)"]


def test_argparse_errors_are_one_line_naming_the_option():
    assert_one_line_error(run_cli("simulate", "--duration", "abc", "--out", "x"), "simulate: argument --duration")
    assert_one_line_error(run_cli("bench", "latency", "--steps", "0"), "bench latency: argument --steps")


def test_in_process_errors_are_one_line(capsys, tmp_path):
    assert cli.main(["simulate", "--out", str(tmp_path), "--backend", "nosuch"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sqp-tube: error: unknown or unavailable QP back-end 'nosuch'")
    assert cli.main(["bench", "latency", "--backend", "nosuch", "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sqp-tube: error: bench latency: unknown or unavailable QP back-end")
