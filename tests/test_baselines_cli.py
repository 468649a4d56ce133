"""The comparison controllers on the command line and in the report: registry,
``simulate --controller``, ``reproduce --controllers``, comparison table and note."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import needs_mpl

from sqp_tube import cli, report, scenarios
from sqp_tube.simulation import SimResult


def test_registry_lists_the_comparison_controllers():
    assert list(cli.CONTROLLERS)[:5] == ["tube", "mpc1", "mpc2", "mpc3", "lmpc"]
    sc = scenarios.get("paper-w2")
    cfg = sc.controller_config()
    for name in cli.BASELINE_CONTROLLERS:
        ctrl = cli.CONTROLLERS[name](sc.path, cli.AUVParams(), cfg, "clarabel")
        assert ctrl.name == name and ctrl.config.dt == cfg.dt
    assert cli.CONTROLLERS["mpc2"](sc.path, cli.AUVParams(), cfg, "clarabel").config.alpha == 0.8


@pytest.mark.parametrize("name", ["mpc1", "lmpc"])
def test_simulate_with_a_comparison_controller(tmp_path, capsys, name):
    out = tmp_path / name
    code = cli.main(
        ["simulate", "--controller", name, "--scenario", "paper-w2", "--duration", "1", "--out", str(out), "--quiet"]
    )
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert (m["controller"], m["scenario"], m["steps"], m["fallbacks"]) == (name, "paper-w2", 10, 0)
    assert m["thrust_within_limits"] and m["tube_containment_share"] is None
    # norm_mode "auto": exact cones on Clarabel for a controller with norm constraints
    label = "clarabel+soc" if name == "mpc1" else "clarabel"
    assert f"{name} ({label})" in capsys.readouterr().out


@needs_mpl
def test_reproduce_with_several_controllers_writes_comparison_figures_and_table(tmp_path, monkeypatch, capsys):
    from sqp_tube import plotting

    monkeypatch.setattr(cli, "QUICK_DURATION", 2.5)  # past the 2 s approach stage

    def stub(result, path, *args, **kwargs):  # per-run figures: covered by test_cli.py
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"")
        return path

    for name in ("plot_tube", "plot_terminal_approach", "plot_latency"):
        monkeypatch.setattr(plotting, name, stub)
    out = tmp_path / "cmp"
    code = cli.main(["reproduce", "--controller", "tube,lmpc", "--out", str(out), "--quick", "--quiet"])
    assert code == 0
    figs = {p.name for p in (out / "figures").glob("*.png")}
    for name in (
        "fig03_paper-w1_tracking_errors.png",
        "fig03_paper-w1_tracking_errors_comparison.png",
        "fig06_paper-w1_thrust.png",
        "fig07_paper-w2_tracking_errors_comparison.png",
        "fig10_paper-w2_thrust.png",
    ):
        assert name in figs, name
    for scen in ("paper-w1", "paper-w2"):
        for ctrl in ("tube", "lmpc"):
            folder = "clarabel-soc" if ctrl == "tube" else "clarabel"  # "auto": cones for the tube MPC
            assert (out / f"{scen}_{ctrl}_{folder}" / "metrics.json").is_file()
    text = (out / "report.md").read_text()
    assert "## Controller comparison" in text
    assert "### `paper-w2`, back-end `clarabel`" in text
    assert "| lmpc (clarabel) |" in text and "| tube (clarabel+soc) |" in text
    assert "RMS x_e (m): tube" in text and "Smallest:" in text
    assert "figures/fig07_paper-w2_tracking_errors_comparison.png" in text


def _result(controller: str, scale: float, n: int = 40) -> SimResult:
    """A synthetic run whose errors are ``scale · sin`` (x_e, y_e, ψ_e)."""
    t = np.arange(n + 1) * 0.1
    err = np.zeros((n + 1, 6))
    err[:, :3] = scale * np.sin(t)[:, None]
    cols = {
        "fallback": np.zeros(n),
        "total_s": np.full(n, 1e-3),
        "max_slack": np.zeros(n),
        "max_slack_excl0": np.zeros(n),
        "p1_status": np.array(["solved"] * n),
        "p2_status": np.array([""] * n),
    }
    return SimResult(
        scenario="paper-w1",
        controller=controller,
        backend="clarabel",
        dt=0.1,
        times=t[:n],
        states=np.zeros((n + 1, 6)),
        error_states=err,
        thrust=np.full((n, 3), 100.0),
        disturbance=np.zeros((n, 3)),
        error_inputs=np.zeros((n, 3)),
        nominal_states=np.full((n, 6), np.nan),
        tube_sizes=np.full(n, np.nan),
        tube_distances=np.full(n, np.nan),
        columns=cols,
        tau_min=-np.full(3, 2000.0),
        tau_max=np.full(3, 2000.0),
        cost_Q=np.eye(6),
        cost_R=0.1 * np.eye(3),
        Qbar=np.eye(6),
        sigma=0.33,
    )


def test_comparison_note_states_who_is_smallest_and_by_how_much():
    runs = [_result("tube", 0.02), _result("mpc1", 0.04), _result("mpc2", 0.021), _result("mpc3", 0.005)]
    note = report.comparison_note(runs)
    assert "holds here on 0 of 6 error measures" in note
    assert "mpc1 " in note and "(tube 50 % below)" in note
    assert "mpc3 " in note and "(tube 4.0× larger)" in note
    assert "Smallest: mpc3." in note
    better = report.comparison_note([_result("tube", 0.01), _result("mpc1", 0.04), _result("lmpc", 0.005)])
    assert "holds here on 6 of 6" in better  # lmpc is not one of the paper's rivals ...
    assert "Smallest: lmpc." in better  # ... but the note says it is smaller
    assert report.comparison_note([_result("mpc1", 0.04)]) == ""
    table = report.comparison_table(runs)
    rms = runs[3].metrics()["rms_x_e_after_2s"]
    assert table.count("\n") == len(runs) + 1 and f"| mpc3 (clarabel) | {rms:.3g} |" in table
