"""No silent failure, at run time: a controller that has stopped controlling says so.

Degraded runs warn (:class:`sqp_tube.ControllerDegraded`) at the onset of fallbacks and
again at ``degraded_after`` consecutive fallbacks, count them in ``ctrl.health`` and are
flagged *degraded* in the metrics, the CLI summary, the report and campaign summaries; a
fault-free default run warns about nothing.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import solvers
from solvers.faults import FaultInjectingBackend
from sqp_tube import AUVParams, ControllerDegraded, TubeMPC, TubeMPCConfig, model, paths, scenarios
from sqp_tube.baselines import ErrorModelMPC
from sqp_tube.baselines.config import ErrorModelMPCConfig
from sqp_tube.health import DEGRADED_SHARE, Health, PlanOutsideSets, is_degraded
from sqp_tube.plant import Plant
from sqp_tube.simulation import simulate

PARAMS = AUVParams()


def degraded_messages(record) -> list[str]:
    return [str(w.message) for w in record if issubclass(w.category, ControllerDegraded)]


# ----------------------------------------------------------------------- the tracker
def test_health_warns_at_onset_and_at_the_threshold_once_each():
    h = Health("tube", degraded_after=3)
    pattern = [False, True, True, True, True, True, False, True, False]
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        for k, fb in enumerate(pattern):
            h.record(0.1 * k, fb, "P2 max_iter" if fb else "")
    msgs = degraded_messages(rec)
    # onset at k = 1, threshold at k = 3 (third in a row), onset again at k = 7
    assert len(msgs) == 3
    assert "fell back at t = 0.1 s (P2 max_iter)" in msgs[0]
    assert "3 consecutive steps" in msgs[1] and "t = 0.3 s" in msgs[1]
    assert "fell back at t = 0.7 s" in msgs[2]
    assert (h.steps, h.fallbacks, h.consecutive, h.longest) == (9, 6, 0, 5)
    assert h.fallback_share == pytest.approx(6 / 9)
    assert h.degraded
    h.reset()
    assert (h.steps, h.fallbacks, h.last_reason) == (0, 0, "")


def test_degraded_threshold():
    assert not is_degraded(DEGRADED_SHARE)
    assert is_degraded(DEGRADED_SHARE + 1e-9)
    assert issubclass(ControllerDegraded, RuntimeWarning)


# ------------------------------------------------------------------ degraded runs
def test_figure_eight_with_light_masses_on_osqp_warns_and_is_flagged_degraded():
    """The controller's masses −30 % on the figure-eight, OSQP, N = 5, without the rescue of
    Problem 2 (``p2_rescue=False``): every step fell back (measured 100 of 100 in 10 s) —
    formerly reported as a working run. With the rescue (the default) OSQP's Problem 2
    still fails on 14 steps, rescued with exact cones: no fallback, and the run says so."""
    sc = scenarios.get("lemniscate-w1").replace(duration=10.0)
    light = dataclasses.replace(PARAMS, m_x=0.7 * PARAMS.m_x, m_y=0.7 * PARAMS.m_y, m_psi=0.7 * PARAMS.m_psi)
    rescued = TubeMPC(sc.path, light, sc.controller_config().replace(n1=5, n2=5), backend="osqp")
    with pytest.warns(ControllerDegraded) as rec:
        result = simulate(rescued, sc, plant=Plant(PARAMS, sc.disturbance, sc.plant_substeps), progress=False)
    assert result.metrics()["p2_rescues"] >= 5 and not result.metrics()["degraded"]
    assert any("p2_rescue" in s for s in degraded_messages(rec))
    ctrl = TubeMPC(sc.path, light, sc.controller_config().replace(n1=5, n2=5, p2_rescue=False), backend="osqp")
    with pytest.warns(ControllerDegraded) as rec:
        result = simulate(ctrl, sc, plant=Plant(PARAMS, sc.disturbance, sc.plant_substeps), progress=False)
    m = result.metrics()
    n_fb = int(np.sum(result.columns["fallback"]))
    assert m["fallbacks"] == n_fb == ctrl.health.fallbacks
    assert m["fallback_share"] == pytest.approx(n_fb / m["steps"])
    assert m["fallback_share"] > 0.5 and m["degraded"] is True
    msgs = degraded_messages(rec)
    # one onset, one at the threshold per run of fallbacks
    runs = int(np.sum(np.diff(np.concatenate([[0], result.columns["fallback"]])) > 0))
    assert 1 <= len(msgs) <= 2 * runs
    # the onset names the first fallback (Problem 1 of t = 0 is rescued by the cold start's
    # solver, p1_rescue; Problem 2 fails from the next step)
    t_first = float(result.columns["t"][np.flatnonzero(result.columns["fallback"])[0]])
    assert f"fell back at t = {t_first:.6g} s" in msgs[0] and "the thrust is not the control law's" in msgs[0]
    assert any("5 consecutive steps have fallen back" in s for s in msgs)
    assert ctrl.health.last_reason == ctrl.last.fallback_reason != ""


def test_quadprog_instance_warns_instead_of_exiting_quietly():
    """qpsolvers:quadprog fails every Problem 2 QP (it needs a positive definite P): built
    explicitly it still runs, and now says so."""
    if "qpsolvers:quadprog" not in solvers.available(include_failing=True):
        pytest.skip("quadprog not installed")
    sc = scenarios.paper_w1().replace(duration=1.0)
    ctrl = TubeMPC(sc.path, PARAMS, sc.controller_config(), backend="qpsolvers:quadprog")
    with pytest.warns(ControllerDegraded, match="numerical_error"):
        result = simulate(ctrl, sc, progress=False)
    assert result.metrics()["fallbacks"] == 10 and result.metrics()["degraded"]


@pytest.mark.filterwarnings("error")
def test_default_run_without_faults_emits_no_warning():
    """The paper's ω1 and ω2 runs with the defaults (20 s each): no warning of any kind
    but, under ω2, the one that its first plan keeps the terminal slack (N1 = 7 cannot
    reach the terminal set from the first state: a property of the scenario, not a
    fault), no fallback, not degraded — so a warning means something."""
    for sc in (scenarios.paper_w1(), scenarios.paper_w2()):
        ctrl = TubeMPC(sc.path, PARAMS, sc.controller_config(), duration=sc.duration)
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            m = simulate(ctrl, sc, progress=False).metrics()
        expected = [PlanOutsideSets] if sc.name == "paper-w2" else []
        assert [w.category for w in seen] == expected
        assert m["fallbacks"] == 0 and m["degraded"] is False
        assert ctrl.health.fallbacks == 0 and ctrl.health.steps == sc.n_steps


@pytest.mark.filterwarnings("error")
def test_default_comparison_controller_run_emits_no_warning():
    sc = scenarios.paper_w1().replace(duration=3.0)
    ctrl = ErrorModelMPC(sc.path, PARAMS, ErrorModelMPCConfig.from_tube_config(sc.controller_config()))
    m = simulate(ctrl, sc, progress=False).metrics()
    assert m["fallbacks"] == 0 and not m["degraded"]


def test_fault_bursts_warn_once_at_each_onset_and_once_at_the_threshold():
    """Two 100-step bursts of QP faults in Problem 2 (steps 20–119 and 160–259): exactly two
    warnings per burst — at its first step and at its degraded_after-th."""
    made = []

    def factory():
        b = FaultInjectingBackend(solvers.get("clarabel"), rate=1.0, seed=len(made), modes=("max_iter",))
        b.enabled = False
        made.append(b)
        return b

    cfg = TubeMPCConfig(degraded_after=7)
    ctrl = TubeMPC(paths.Sinusoid(), PARAMS, cfg, backend=factory)
    ctrl.p2.use_interior_point(False)  # (so that Problem 2's QPs reach the faulty back-end)
    plant = Plant(PARAMS, scenarios.paper_w1().disturbance, substeps=10)
    x = model.vehicle_state(np.array([0.8, 0.8, 0, 0, 0, 0]), ctrl.path.reference(0.0))
    bursts = [(20, 120), (160, 260)]
    fallback = []
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        for k in range(300):
            made[1].enabled = any(a <= k < b for a, b in bursts)
            tau = ctrl.step(0.1 * k, x)
            fallback.append(ctrl.last.fallback)
            x = plant.step(x, tau, 0.1 * k, 0.1)
    msgs = degraded_messages(rec)
    expected_fb = [any(a <= k < b for a, b in bursts) for k in range(300)]
    assert fallback == expected_fb  # the faults are the only fallbacks
    assert len(msgs) == 4
    assert "fell back at t = 2 s" in msgs[0] and "7 consecutive" in msgs[1] and "t = 2.6 s" in msgs[1]
    assert "fell back at t = 16 s" in msgs[2] and "7 consecutive" in msgs[3] and "t = 16.6 s" in msgs[3]
    assert ctrl.health.fallbacks == 200 and ctrl.health.longest == 100 and ctrl.health.consecutive == 0


# ------------------------------------------------------------- flagged downstream
def _degraded_result():
    sc = scenarios.paper_w1().replace(duration=1.0)
    ctrl = TubeMPC(sc.path, PARAMS, sc.controller_config().replace(on_bad_measurement="hold"))
    result = simulate(ctrl, sc, progress=False)
    result.columns["fallback"][3:] = 1.0  # 7 of 10 steps fell back
    return result


def test_cli_summary_report_and_campaign_flag_degraded_runs():
    from sqp_tube.campaign.run import flatten_metrics
    from sqp_tube.campaign.summary import summarize_runs, summary_table
    from sqp_tube.cli import _summary
    from sqp_tube.report import comparison_table, metrics_table

    sc = scenarios.paper_w1().replace(duration=1.0)
    good = simulate(TubeMPC(sc.path, PARAMS, sc.controller_config()), sc, progress=False)
    bad = _degraded_result()
    assert bad.metrics()["fallback_share"] == pytest.approx(0.7) and bad.metrics()["degraded"]
    assert bad.degraded and not good.degraded
    assert "DEGRADED: fell back on 70.0 % of steps" in _summary(bad)
    assert "DEGRADED" not in _summary(good)
    table = comparison_table([good, bad])
    assert table.count("**degraded**") == 1
    (row,) = [ln for ln in metrics_table([good, bad]).splitlines() if ln.startswith("| degraded")]
    assert row.endswith("| no | **yes** |")
    rows = []
    for i, r in enumerate((good, bad)):
        row = flatten_metrics(r.metrics())
        row.update(run_id=i, draw=i, status="ok", controller=r.controller, backend=r.backend)
        rows.append(row)
    (s,) = summarize_runs(rows).values()
    assert s["degraded_runs"] == 1
    assert "| degraded runs |" in summary_table(summarize_runs(rows)) and "| **1** |" in summary_table(
        summarize_runs(rows)
    )


def test_cli_simulate_of_a_degraded_run_warns_in_one_line_and_says_degraded(monkeypatch, capsys, tmp_path):
    """``sqp-tube simulate`` with a controller whose back-end always fails (every QP a
    max_iter fault; Problem 1 without its own solves, ``p1_lq_solve=False``, and Problem 2
    without its interior point, so that their QPs reach it): exit 0, one
    ``sqp-tube: warning:`` line per warning, and the summary says DEGRADED. The first step's
    Problem 2 converges without the back-end (the Riccati solve of
    :mod:`sqp_tube.ancillary_start`), so the fallbacks start at t = 0.1 s: 9 of the 10
    steps."""
    from sqp_tube import cli, registry

    def faulty(path, params, config, backend):
        def factory():
            return FaultInjectingBackend(solvers.get(backend), rate=1.0, seed=0, modes=("max_iter",))

        ctrl = TubeMPC(path, params, config.replace(p1_lq_solve=False), backend=factory)
        ctrl.p2.use_interior_point(False)
        return ctrl

    monkeypatch.setitem(registry.CONTROLLERS, "faulty", faulty)
    code = cli.main(["simulate", "--controller", "faulty", "--duration", "1", "--out", str(tmp_path), "--quiet"])
    captured = capsys.readouterr()
    assert code == 0
    warn_lines = [ln for ln in captured.err.splitlines() if ln.startswith("sqp-tube: warning: ")]
    # Problem 1's QPs fail too: the cold start's solver rescues each (p1_rescue), which is
    # said once, after degraded_after steps in a row; Problem 2's failures are fallbacks
    rescue = [ln for ln in warn_lines if "p1_rescue" in ln]
    fallback = [ln for ln in warn_lines if "p1_rescue" not in ln]
    assert len(rescue) == 1 and "failed 5 steps in a row" in rescue[0]
    assert len(fallback) == 2 and "fell back at t = 0.1 s" in fallback[0] and "5 consecutive" in fallback[1]
    assert "DEGRADED: fell back on 90.0 % of steps" in captured.out


def test_comparison_controllers_share_the_health_tracker():
    sc = scenarios.paper_w1()
    cfg = ErrorModelMPCConfig.from_tube_config(sc.controller_config().replace(on_bad_measurement="hold"))
    assert cfg.degraded_after == 5 and cfg.hold_limit_s == 3.0 and cfg.on_time_gap == "raise"
    ctrl = ErrorModelMPC(sc.path, PARAMS, cfg)
    tau0 = ctrl.step(0.0, sc.initial_state())
    with pytest.warns(ControllerDegraded, match=r"mpc1: fell back at t = 0\.1 s \(bad measurement"):
        held = ctrl.step(0.1, np.full(6, np.nan))
    np.testing.assert_array_equal(held, tau0)
    assert (ctrl.health.fallbacks, ctrl.health.consecutive) == (1, 1)
    ctrl.reset()
    assert ctrl.health.steps == 0


def test_a_fallback_of_the_step_budget_advises_initialize_and_the_split():
    """The fallbacks of a budgeted cold start (one SQP iteration a step: independent of the
    machine's speed) warn with the budget's remedies, not a back-end's."""
    from sqp_tube.simulation import simulate

    sc = scenarios.paper_w1().replace(duration=1.0)
    ctrl = TubeMPC(sc.path, config=sc.controller_config().replace(step_budget=0.02), backend="clarabel")
    ctrl._cold_solver.per_step = 1
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = simulate(ctrl, sc)
    assert res.columns["fallback"][0]
    texts = [str(w.message) for w in caught if issubclass(w.category, ControllerDegraded)]
    budget = [t for t in texts if "P1 budget" in t or "(budget:" in t]
    assert budget, texts
    assert all("initialize()" in t and "prepare() and feedback()" in t for t in budget)
    assert not any("try the default back-end" in t for t in budget)
