"""Progress through tqdm: a bar on a terminal (tested under a pseudo-terminal), plain
lines elsewhere, nothing with ``--quiet``."""

from __future__ import annotations

import fcntl
import io
import os
import pty
import re
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest

from sqp_tube.progress import progress_bar

ROOT = Path(__file__).resolve().parents[1]
BAR = re.compile(r"\d+%\|[^|]*\| *(\d+)/(\d+) \[")


def _under_pty(args: list[str], cwd: Path) -> str:
    """Run ``python -m sqp_tube ARGS`` with stdout and stderr on a pseudo-terminal."""
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # 24 rows, 100 columns
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "sqp_tube", *args], stdout=follower, stderr=follower, cwd=cwd, env=env
    )
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 65536)
        except OSError:  # the follower side closed (Linux: EIO)
            break
        if not data:
            break
        chunks.append(data)
    os.close(leader)
    assert proc.wait(timeout=600) == 0
    return b"".join(chunks).decode("utf-8", "replace")


def _final_counts(text: str) -> set[tuple[int, int]]:
    return {(int(a), int(b)) for a, b in BAR.findall(text) if a == b}


@pytest.mark.parametrize(
    "args",
    [
        ["simulate", "--scenario", "paper-w1", "--duration", "1", "--out", "sim"],
        ["campaign", "--runs", "2", "--controllers", "mpc1", "--duration", "0.5", "--workers", "0",
         "--scenarios", "paper-w1", "--no-plots", "--out", "camp"],
    ],
    ids=["simulate", "campaign"],
)
def test_progress_shows_under_a_terminal_and_not_with_quiet(args, tmp_path):
    shown = _under_pty(args, tmp_path)
    assert "\r" in shown  # redrawn in place
    done = _final_counts(shown)
    if args[0] == "simulate":
        assert (10, 10) in done  # a 1 s run: 10 steps of 0.1 s, bar at 10/10
    else:
        assert (2, 2) in done  # the campaign's two runs
    quiet = _under_pty([*args[:-1], args[-1] + "_quiet", "--quiet"], tmp_path)
    assert not BAR.search(quiet) and "\r" not in quiet.replace("\r\n", "\n")


def test_plain_lines_off_a_terminal():
    log = io.StringIO()
    with progress_bar(10, "run", stream=log, log_interval=0.0) as bar:
        for _ in range(10):
            bar.update()
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert lines[0].startswith("run:   0%") and lines[-1].startswith("run: 100%|")
    assert lines[-1].split("|")[2].strip().startswith("10/10")


def test_disabled_writes_nothing():
    log = io.StringIO()
    with progress_bar(3, "run", stream=log, enabled=False) as bar:
        bar.update(3)
    assert log.getvalue() == ""
