"""Accepted horizons of the tube design, run in closed loop; ``bench horizon`` skipping refused
horizons; the campaign's ``config`` changes; the report's visited-ball design.

The full table (every tightening × radius × ω̄ × back-end, both N1 layouts):
``python bench/tube_horizons.py`` → ``docs/results/tube-horizons.md``.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from sqp_tube import scenarios
from sqp_tube.campaign.run import build, execute
from sqp_tube.campaign.spec import CampaignSpec, RunSpec, plan
from sqp_tube.cli import main
from sqp_tube.config import TubeMPCConfig
from sqp_tube.params import AUVParams
from sqp_tube.tube import design, lipschitz_state, longest_horizon, resolve_config
from sqp_tube.tube.horizons import Tightening, accepted_horizon, run_at_horizon, tightenings
from sqp_tube.tube.reach import nominal_reach


# ------------------------------------------------------------------ accepted horizons
def test_tightenings_cover_paper_lipschitz_and_contraction() -> None:
    t = tightenings([5.0, 1.0])
    assert [x.changes for x in t] == [
        {},
        {"L_x": "auto", "L_omega": "auto", "design_radius": 5.0},
        {"L_x": "auto", "L_omega": "auto", "design_radius": 1.0},
        {"tightening_kind": "contraction", "design_radius": 5.0},
        {"tightening_kind": "contraction", "design_radius": 1.0},
    ]
    with pytest.raises(ValueError, match="radii"):
        tightenings([0.0])


def test_accepted_horizon_is_the_boundary_of_resolve_config() -> None:
    sc = scenarios.get("paper-w1")
    base = sc.controller_config()
    v = accepted_horizon(base, AUVParams(), sc.path, cap=40)
    mu = base.replace(n1=40, n2=40).tightening()
    assert v.horizon == longest_horizon(mu, base.S_max) == 10
    assert (v.config.n1, v.config.n2) == (10, 10)
    assert "longest horizon that works is n2 = 10" in v.reason
    with pytest.raises(ValueError):
        resolve_config(base.replace(n1=11, n2=11), AUVParams(), sc.path)
    # N1 kept at the paper's 7 while N2 shrinks to what computed constants allow on ς
    auto = Tightening("auto", {"L_x": "auto", "L_omega": "auto"}).config(base)
    v2 = accepted_horizon(auto, AUVParams(), sc.path, cap=40, min_n1=7)
    d = design(AUVParams(), sc.path, auto.replace(n1=7), with_contraction=False)
    assert v2.horizon == d.longest_horizons()["lipschitz (computed)"] == 3
    assert (v2.config.n1, v2.config.n2) == (7, 3) and v2.config.L_x == d.L_x


def test_no_horizon_when_the_error_dynamics_do_not_contract() -> None:
    sc = scenarios.get("paper-w2")
    cfg = Tightening("c", {"tightening_kind": "contraction"}).config(sc.controller_config())  # ball ς = 5
    v = accepted_horizon(cfg, AUVParams(), sc.path)
    assert v.horizon == 0 and v.config is None and "do not contract" in v.reason


@pytest.mark.parametrize(
    ("scenario", "changes", "layout", "n2_n1", "backends"),
    [
        # the paper's constants at their longest horizon, N1 = N2 = 10 ≥ N1_reach = 7
        ("paper-w1", {}, "equal", (10, 10), ("clarabel",)),
        # under ω̄2 the paper's N1 = 7 is one short of N1_reach = 8: N1 = 8, N2 = 7
        ("paper-w2", {}, "split", (7, 8), ("clarabel",)),
        # computed on ς: N2 = 2, N1 = N1_reach = 8 — on OSQP too, whose Problem 1 fell back on
        # 31 steps at N1 = N2 = 2 (the terminal set out of reach, docs/results/tube-horizons.md)
        ("paper-w2", {"L_x": "auto", "L_omega": "auto"}, "split", (2, 8), ("clarabel", "osqp")),
        ("paper-w2", {"tightening_kind": "contraction", "design_radius": 1.0}, "split", (5, 8),
         ("clarabel", "osqp")),
    ],
)
def test_accepted_configurations_run_without_a_fallback(scenario, changes, layout, n2_n1, backends) -> None:
    """Every configuration the design accepts — the tightening bounding N2, Problem 1's reach
    from the scenario's initial error bounding N1 — runs the scenario (20 s) at its longest
    horizon without a fallback, the tube containing the state."""
    sc = scenarios.get(scenario)
    reach = nominal_reach(AUVParams(), sc.path, sc.controller_config(), sc.initial_error)
    min_n1 = 1 if layout == "equal" else reach.horizon
    v = accepted_horizon(Tightening("t", changes).config(sc.controller_config()), AUVParams(), sc.path,
                         min_n1=min_n1, reach=reach)
    assert (v.horizon, v.config.n1) == n2_n1
    # no wall-clock QP limit: the design's acceptance is judged, not the machine's speed (in a
    # parallel test run one first-step Clarabel solve of 10 iterations took 33 ms, against 50 ms)
    cfg = v.config.replace(qp_time_limit=None)
    for backend in backends:
        r = run_at_horizon(sc, cfg, backend)
        assert r["steps"] == 200
        assert r["fallbacks"] == r["p1_fallbacks"] == r["p2_fallbacks"] == 0, backend
        assert r["p1_unsolved"] == r["p2_unsolved"] == 0, backend
        assert r["tube_containment_share"] == 1.0, backend


# -------------------------------------------------------------- bench horizon skips
def test_bench_horizon_skips_refused_horizons_with_the_reason(tmp_path) -> None:
    out = tmp_path / "hz"
    args = ["bench", "horizon", "--backends", "osqp", "--horizons", "5,11,20", "--steps", "4",
            "--prime-steps", "0", "--quiet", "--no-plot", "--out", str(out)]
    assert main(args) == 0
    data = json.loads((out / "horizon.json").read_text(encoding="utf-8"))
    assert data["horizons"] == [5] and [r["n1"] for r in data["runs"]] == [5]
    skipped = {s["n"]: s["reason"] for s in data["skipped"]}
    assert set(skipped) == {11, 20}
    mu = TubeMPCConfig(n1=20, n2=20).tightening()
    assert f"μ_11 = {mu[11]:.4g} exceeds S_max = 2" in skipped[11]
    assert all("longest horizon that works is n2 = 10" in why for why in skipped.values())
    md = (out / "horizon.md").read_text(encoding="utf-8")
    assert "* N = 11:" in md and "* N = 20:" in md
    assert main([*args[:5], "11,20", *args[6:]]) == 2  # every horizon refused: an error, no crash


# ------------------------------------------------------------------ campaign config
def test_campaign_config_reaches_the_controller_and_is_stored() -> None:
    changes = {"tightening_kind": "contraction", "design_radius": 1.0, "n2": 5}
    spec = CampaignSpec(runs=2, scenarios=("paper-w2",), duration=0.3, config=changes)
    assert spec.to_dict()["config"] == changes and CampaignSpec.from_dict(spec.to_dict()) == spec
    assert "config" not in CampaignSpec(runs=2).to_dict()  # campaigns stored before the field resume
    run = plan(spec)[0]
    assert json.loads(run.config) == changes
    assert RunSpec.from_row(run.to_row()) == run
    ctrl, sc, _ = build(run)
    assert ctrl.config.tightening_kind == "contraction" and (ctrl.config.n1, ctrl.config.n2) == (7, 5)
    expected = resolve_config(sc.controller_config(TubeMPCConfig(**changes)), AUVParams(), sc.path)
    assert ctrl.config.contraction_rate == expected.contraction_rate
    np.testing.assert_allclose(ctrl.config.tightening(), expected.tightening(), rtol=0, atol=0)
    # the same draw without the changes: the paper's tightening
    plain, _, _ = build(plan(spec.replace(config=None))[0])
    assert plain.config.tightening_kind == "lipschitz" and plain.config.L_x == 1.8
    row = execute(run)
    assert row["status"] == "ok" and row["config"] == run.config


@pytest.mark.parametrize(
    ("config", "match"),
    [
        ({"n_2": 3}, "not a TubeMPCConfig field"),
        ({"dt": 0.05}, "set by the scenario"),
        ({"norm_mode": "soc"}, "CampaignSpec.norm_mode"),
        ({"n2": 9}, "N2"),
        ({"sigma": float("nan")}, "JSON"),
        (["n2"], "mapping"),
    ],
)
def test_campaign_config_bad_input_names_the_problem(config, match) -> None:
    with pytest.raises((TypeError, ValueError), match=match):
        CampaignSpec(runs=1, config=config)


def test_campaign_cli_takes_config_json(tmp_path) -> None:
    out = tmp_path / "c"
    assert main(["campaign", "--runs", "1", "--scenarios", "paper-w1", "--duration", "0.3", "--workers", "0",
                 "--quiet", "--no-plots", "--format", "csv", "--config", '{"n2": 4}', "--out", str(out)]) == 0
    stored = json.loads((out / "campaign.json").read_text(encoding="utf-8"))
    assert stored["config"] == {"n2": 4}
    assert main(["campaign", "--runs", "1", "--config", "{n2: 4}", "--out", str(tmp_path / "d")]) == 2


# ----------------------------------------------------------- report: visited ball
@pytest.mark.slow
def test_report_section_designs_over_the_visited_ball() -> None:
    from sqp_tube.controller import TubeMPC
    from sqp_tube.report import tube_design_section, visited_radius
    from sqp_tube.simulation import simulate

    sc = scenarios.get("paper-w1").replace(duration=2.0)
    result = simulate(TubeMPC(sc.path, config=sc.controller_config()), sc)
    radius = visited_radius(result)
    L = np.linalg.cholesky(np.asarray(result.Qbar)).T
    norms = np.linalg.norm(np.vstack([result.error_states, result.nominal_states]) @ L.T, axis=1)
    assert radius == pytest.approx(float(np.max(norms)), rel=1e-15)
    assert radius >= np.linalg.norm(sc.initial_error)  # the run starts at X_e(0)
    text = tube_design_section([sc], [result])
    assert f"### `paper-w1` over the ball the closed loop visited (ρ = {radius:.3g})" in text
    d = design(AUVParams(), sc.path, sc.controller_config(), region_radius=radius, t_range=(0.0, sc.duration))
    assert d.L_x == pytest.approx(lipschitz_state(AUVParams(), np.eye(6), d.region), rel=1e-12)
    visited_part = text.split("over the ball the closed loop visited", 1)[1]
    assert f"| L_x (error-input hold) | 1.8 | {d.L_x:.4g} |" in visited_part
    n_ok = d.longest_horizons()["lipschitz (computed)"]
    assert f"| lipschitz (computed) | {d.mu['lipschitz (computed)'][7]:.4g} | {n_ok} |" in visited_part
    # a result of another controller adds no visited-ball design
    other = dataclasses.replace(result, controller="mpc1")
    assert "closed loop visited" not in tube_design_section([sc], [other])
