"""The sqp-tube command line: simulate, reproduce, usage errors, the controller registry."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest
from helpers import needs_mpl

from sqp_tube import cli, model, scenarios
from sqp_tube.controller import DEFAULT_BACKEND
from sqp_tube.records import StepRecord


class _LocalGain:
    """A fast stand-in controller (no QP) with the TubeMPC interface."""

    name = "local-gain"
    backend_name = "none"

    def __init__(self, path, params, config, backend):
        self.path, self.params, self.config = path, params, config
        self.last = StepRecord()

    def reset(self):
        self.last = StepRecord()

    def step(self, t, x):
        ref = self.path.reference(t)
        X = model.error_state(x, ref)
        tau = np.clip(
            model.thrust(X, self.config.local_gain @ X, ref, self.params),
            self.params.tau_min,
            self.params.tau_max,
        )
        self.last = StepRecord(t=t, tau=tau)
        return tau


@needs_mpl
def test_simulate_with_plot_writes_results_figures_and_report(tmp_path, capsys):
    out = tmp_path / "run"
    code = cli.main(
        [
            "simulate",
            "--scenario",
            "paper-w1",
            "--out",
            str(out),
            "--plot",
            "--duration",
            "1",
            "--quiet",
        ]
    )
    assert code == 0
    for name in (
        "result.npz",
        "metrics.json",
        "report.md",
        "fig03_paper-w1_tracking_errors.png",
        "fig04_paper-w1_tube.png",
        "fig05_paper-w1_terminal_approach.png",
        "fig06_paper-w1_thrust.png",
    ):
        assert (out / name).is_file(), name
    pngs = list(out.glob("*.png"))
    assert len(pngs) == 5 and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    m = json.loads((out / "metrics.json").read_text())
    assert m["steps"] == 10 and m["controller"] == "tube" and m["scenario"] == "paper-w1"
    report = (out / "report.md").read_text()
    assert "## Scenario `paper-w1`" in report and "tube containment" in report
    assert "![fig04 paper-w1 tube](fig04_paper-w1_tube.png)" in report
    assert "numpy" in report and "Provenance" in report
    stdout = capsys.readouterr().out
    assert "report:" in stdout and "tube containment" in stdout


def test_bad_scenario_returns_2_and_lists_the_names(tmp_path, capsys):
    assert cli.main(["simulate", "--scenario", "nope", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown scenario 'nope'" in err
    for name in scenarios.names():
        assert name in err
    assert not any(tmp_path.iterdir())


def test_bad_backend_and_controller_return_2(tmp_path, capsys):
    assert cli.main(["simulate", "--backend", "nosuchsolver", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "nosuchsolver" in err and "osqp" in err
    assert cli.main(["simulate", "--controller", "mpc9", "--out", str(tmp_path)]) == 2
    assert "available controllers: tube" in capsys.readouterr().err
    assert cli.main(["reproduce", "--backend", "qpsolvers:nosuch", "--out", str(tmp_path)]) == 2
    assert cli.main(["simulate", "--norm-mode", "exact", "--out", str(tmp_path)]) == 2  # argparse choices
    assert cli.main(["simulate", "--duration", "-1", "--out", str(tmp_path)]) == 2
    assert cli.main([]) == 2
    assert cli.main(["--help"]) == 0


def test_registered_controller_runs_through_simulate(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(cli.CONTROLLERS, "local-gain", _LocalGain)
    code = cli.main(
        [
            "simulate",
            "--controller",
            "local-gain",
            "--scenario",
            "circle-w1",
            "--duration",
            "3",
            "--out",
            str(tmp_path),
            "--quiet",
        ]
    )
    assert code == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert (m["controller"], m["scenario"], m["steps"]) == ("local-gain", "circle-w1", 30)
    assert m["tube_containment_share"] is None
    assert "tube containment n/a" in capsys.readouterr().out
    with pytest.raises(TypeError):
        cli.register_controller("x", "not callable")
    with pytest.raises(ValueError):
        cli.register_controller("a,b", _LocalGain)


@needs_mpl
def test_reproduce_quick_writes_both_scenarios(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cli, "QUICK_DURATION", 0.5)
    out = tmp_path / "repro"
    assert cli.main(["reproduce", "--out", str(out), "--quick", "--quiet"]) == 0
    figs = sorted(p.name for p in (out / "figures").glob("fig*.png"))
    assert [f[:5] for f in figs] == [f"fig{i:02d}" for i in range(3, 11)]
    for name in ("paper-w1", "paper-w2"):
        # norm_mode "auto": the default back-end takes cones, so the run is labelled +soc
        run = out / f"{name}_tube_{DEFAULT_BACKEND}-soc"
        assert (run / "result.npz").is_file()
        m = json.loads((run / "metrics.json").read_text())
        assert m["backend"] == DEFAULT_BACKEND + "+soc"
        assert m["steps"] == 5
    report = (out / "report.md").read_text()
    assert "## Scenario `paper-w1`" in report and "## Scenario `paper-w2`" in report
    assert "figures/fig08_paper-w2_tube.png" in report and "Quick run" in report
    assert f"report: {out / 'report.md'}" in capsys.readouterr().out


def test_bench_hook():
    parser = cli.build_parser()
    args = parser.parse_args(["bench"]) if importlib.util.find_spec("sqp_tube.bench_cli") is None else None
    if args is None:
        pytest.skip("sqp_tube.bench_cli is installed: its own tests cover bench")
    assert cli.main(["bench"]) == 2


def test_python_dash_m_runs_the_cli():
    proc = subprocess.run(
        [sys.executable, "-m", "sqp_tube", "simulate", "--scenario", "bad", "--out", "x"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "known scenarios: paper-w1" in proc.stderr


@needs_mpl
@pytest.mark.slow
def test_reproduce_compares_prediction_holds(tmp_path, monkeypatch):
    monkeypatch.setattr(cli, "QUICK_DURATION", 0.5)
    out = tmp_path / "repro"
    assert cli.main(["reproduce", "--out", str(out), "--quick", "--quiet", "--compare-prediction-hold"]) == 0
    report = (out / "report.md").read_text()
    section = report.split("## Prediction hold")[1].split("\n## ")[0]
    rows = [line for line in section.splitlines() if line.startswith("| paper-")]
    assert [r.split("|")[1:3] for r in rows] == [
        [" paper-w1 ", " error_input "], [" paper-w1 ", " thrust "],
        [" paper-w2 ", " error_input "], [" paper-w2 ", " thrust "],
    ]
    assert all(" 0 |" in r for r in rows)  # no fallbacks in either option


def test_reproduce_without_matplotlib_stops_before_simulating(tmp_path, monkeypatch, capsys):
    real_find_spec = cli.importlib.util.find_spec

    def find_spec(name, *args):
        return None if name == "matplotlib" else real_find_spec(name, *args)

    monkeypatch.setattr(cli.importlib.util, "find_spec", find_spec)
    out = tmp_path / "repro"
    for argv in (["reproduce", "--quick", "--quiet"], ["simulate", "--plot", "--quiet"]):
        assert cli.main([*argv, "--out", str(out)]) == 2
        assert "needs matplotlib: pip install 'sqp_tube[plot]'" in capsys.readouterr().err
    assert not out.exists()  # nothing was simulated or written
