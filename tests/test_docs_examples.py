"""The README's Python blocks and every script in ``examples/`` run, and give what they say."""

from __future__ import annotations

import re
import runpy
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))


def readme_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_readme_python_blocks_run(tmp_path, monkeypatch):
    blocks = readme_blocks()
    assert blocks, "the README has Python blocks"
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), ns)  # noqa: S102
    # the tour's values: a 200-step run, its metric and its saved files
    result, steps, frame = ns["result"], ns["steps"], ns["frame"]
    assert result.n_steps == 200 and frame.shape[0] == 200 and steps.shape[0] == 2
    assert ns["result"].metrics()["rms_x_e_after_2s"] == pytest.approx(
        float(np.sqrt(np.mean(result.error_states[result.all_times >= 2.0 - 1e-9, 0] ** 2))), rel=1e-12
    )
    assert (tmp_path / "out" / "result.npz").exists() and (tmp_path / "out" / "metrics.json").exists()
    np.testing.assert_array_equal(steps[["tau_u", "tau_v", "tau_r"]].to_numpy()[-1], ns["tau"])


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(script, tmp_path, monkeypatch, capsys):
    pytest.importorskip("pandas")
    monkeypatch.chdir(tmp_path)
    ns = runpy.run_path(str(script), run_name="__main__")
    printed = capsys.readouterr().out
    assert printed.strip()
    if script.name == "own_loop.py":
        df = ns["df"]
        assert len(df) == ns["STEPS"]
        assert (df.p2_status == "solved").all() and not df.fallback.any()
        # it tracks: the position error after 2 s is well inside the initial 1.13 m
        late = df[df.t >= 2.0]
        assert np.hypot(late.x_e, late.y_e).max() < 0.2
        np.testing.assert_array_equal(df.tau_u.to_numpy(), ns["ctrl"].history.column("tau")[:, 0])
    elif script.name == "own_path_and_vehicle.py":
        assert ns["figure_eight"].method == "complex"
        r = ns["result"]
        assert np.all(r.thrust <= ns["vehicle"].tau_max + 1e-9) and np.all(r.thrust >= ns["vehicle"].tau_min - 1e-9)
        assert np.hypot(*r.error_states[-1, :2]) < 0.2 < np.hypot(*r.error_states[0, :2])
    elif script.name == "compare_backends.py":
        rows = ns["rows"]
        assert len(rows) >= 2
        rms = np.array([v[0] for v in rows.values()])
        # the same QPs: the back-ends' tracking agrees within 10 %
        assert rms.max() <= 1.1 * rms.min()
        assert all(v[2] == 0 for v in rows.values())
    else:  # pragma: no cover - a new example must get its checks here
        pytest.fail(f"no checks for {script.name}")
