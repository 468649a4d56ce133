"""``bench/profile_step.py --phases``: the wall-clock breakdown of a step adds up, and the
solver's part is the Riccati and back-end solves the step ran."""

from __future__ import annotations

import re
import runpy
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "profile_step.py"


def test_the_phase_breakdown_adds_up(capsys, tmp_path):
    main = runpy.run_path(str(SCRIPT))["main"]
    # (after the 20 instants the first step solved ahead: every part of the step runs)
    assert main(["--phases", "--steps", "12", "--warmup", "25", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert text == (tmp_path / "phases.md").read_text(encoding="utf-8")
    shares = dict(re.findall(r"(solver|linearisation|ours) (\d+) %", text.splitlines()[-1].split(";")[0]))
    assert set(shares) == {"solver", "linearisation", "ours"}
    assert abs(sum(int(v) for v in shares.values()) - 100) <= 2  # (each rounded)
    assert int(shares["solver"]) > 0 and int(shares["linearisation"]) > 0
    outside = int(re.search(r"outside the solver (\d+) %", text).group(1))
    assert abs(outside - (100 - int(shares["solver"]))) <= 1
    # the Riccati solves ran (the linearised norms' default) and are the solver's rows
    assert re.search(r"\| p2\.lq\.attempt \| solver \| [\d.]+ \|", text)
    assert re.search(r"\| p1\._linearize \| linearisation \| [\d.]+ \|", text)
