"""Tube design: certified Lipschitz bounds against dense sampling, horizon validation,
config resolution, the contraction tightening, AUVParams files and the CLI verb."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest

from sqp_tube import TubeMPC, paths
from sqp_tube.cli import main
from sqp_tube.config import TubeMPCConfig
from sqp_tube.params import AUVParams
from sqp_tube.tube import (
    TubeConstantsWarning,
    design,
    lipschitz_disturbance,
    lipschitz_state,
    lipschitz_tightening,
    longest_horizon,
    reference_ranges,
    resolve_config,
    sample_region,
    sampled_state_gain,
)
from sqp_tube.tube.bounds import sphere_grid
from sqp_tube.tube.constants import disturbance_map

OMEGA_1 = np.array([90.0, 250.0, 10.0])
OMEGA_2 = np.array([180.0, 700.0, 40.0])


def _scaled(params: AUVParams, rng: np.random.Generator, spread: float) -> AUVParams:
    """Every inertia and damping coefficient scaled by a factor in [1 − spread, 1 + spread]."""
    names = ("m_x", "m_y", "m_psi", "x_u", "y_v", "n_r", "d_u", "d_v", "d_r")
    return dataclasses.replace(params, **{n: getattr(params, n) * rng.uniform(1 - spread, 1 + spread) for n in names})


VEHICLES = {"falcon": AUVParams(), "falcon±30%": _scaled(AUVParams(), np.random.default_rng(7), 0.30)}
QBARS = {"identity": np.eye(6), "weighted": np.diag([2.0, 2.0, 1.0, 0.5, 0.5, 3.0])}


def test_sphere_grid_covers_the_sphere() -> None:
    units, cover = sphere_grid(20)
    np.testing.assert_allclose(np.linalg.norm(units, axis=1), 1.0, atol=1e-12)
    probe = np.random.default_rng(0).standard_normal((20_000, 3))
    probe /= np.linalg.norm(probe, axis=1, keepdims=True)
    nearest = np.min(np.linalg.norm(probe[:, None, :] - units[None, ::1, :], axis=2), axis=1)
    assert nearest.max() <= cover


@pytest.mark.parametrize("vehicle", list(VEHICLES))
@pytest.mark.parametrize("qbar", list(QBARS))
@pytest.mark.parametrize("hold", ["error_input", "thrust"])
@pytest.mark.parametrize("radius", [0.5, 5.0])
def test_lipschitz_bound_never_exceeded(vehicle: str, qbar: str, hold: str, radius: float) -> None:
    """The certified L_x bounds ‖∂f/∂Z‖_Q̄ at 1e5 random points (ball and its surface, random t)."""
    params, Q = VEHICLES[vehicle], QBARS[qbar]
    path = paths.Sinusoid()
    region = reference_ranges(path, 0.0, 20.7, radius)
    bound = lipschitz_state(params, Q, region, hold)
    Z, ref = sample_region(path, Q, region, 100_000, np.random.default_rng(1))
    gains = sampled_state_gain(params, Z, ref, Q, hold)
    assert gains.max() <= bound
    if hold == "error_input":  # the bound is close to the worst case, not a loose triangle sum
        assert bound <= 1.1 * gains.max()


@pytest.mark.parametrize("vehicle", list(VEHICLES))
@pytest.mark.parametrize("omega_bar", [OMEGA_1, OMEGA_2])
def test_disturbance_constant_bounds_the_disturbance_map(vehicle: str, omega_bar: np.ndarray) -> None:
    params, Q = VEHICLES[vehicle], QBARS["weighted"]
    l_omega = lipschitz_disturbance(params, Q, omega_bar)
    omega = np.random.default_rng(2).uniform(-1, 1, (100_000, 3)) * omega_bar
    L = np.linalg.cholesky(Q).T
    effect = np.linalg.norm(omega @ (L @ disturbance_map(params)).T, axis=1)
    assert effect.max() <= l_omega * np.linalg.norm(omega_bar) * (1 + 1e-12)
    # attained at a vertex of the box: the constant is the worst case, not a loose bound
    vertices = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T * omega_bar
    worst = np.linalg.norm(vertices @ (L @ disturbance_map(params)).T, axis=1).max()
    assert worst == pytest.approx(l_omega * np.linalg.norm(omega_bar), rel=1e-12)


def test_falcon_disturbance_constant_is_m_inverse_of_the_bound() -> None:
    """Q̄ = I: L_ω ‖ω̄‖ = ‖M⁻¹ ω̄‖ (0.63 under ω̄1, 1.92 under ω̄2)."""
    p = AUVParams()
    for wb in (OMEGA_1, OMEGA_2):
        expected = np.linalg.norm(wb / p.mass_matrix_diag)
        assert lipschitz_disturbance(p, np.eye(6), wb) * np.linalg.norm(wb) == pytest.approx(expected, rel=1e-12)


def test_longest_horizon_matches_the_paper_constants() -> None:
    mu = lipschitz_tightening(1.8, 0.001, OMEGA_1, 0.1, 40)
    n = longest_horizon(mu, 2.0)
    assert mu[n] <= 2.0 < mu[n + 1]
    np.testing.assert_allclose(mu[:8], TubeMPCConfig().tightening(), rtol=1e-15)


def test_paper_horizon_20_raises_naming_the_longest_working_horizon() -> None:
    cfg = TubeMPCConfig(n1=20, n2=20)
    mu = cfg.tightening()
    n_ok = longest_horizon(mu, cfg.S_max)
    with pytest.raises(ValueError) as info:
        TubeMPC(paths.Sinusoid(), config=cfg)
    msg = str(info.value)
    assert "L_x" in msg and "L_omega" in msg and "S_max" in msg and "n2" in msg
    assert f"μ_{n_ok + 1} = {mu[n_ok + 1]:.4g}" in msg
    assert f"longest horizon that works is n2 = {n_ok}" in msg
    TubeMPC(paths.Sinusoid(), config=TubeMPCConfig(n1=n_ok, n2=n_ok))  # the named horizon is accepted


def test_default_construction_is_silent_and_unchanged() -> None:
    cfg = TubeMPCConfig()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ctrl = TubeMPC(paths.Sinusoid(), config=cfg)
    assert ctrl.config.L_x == 1.8 and ctrl.config.L_omega == 0.001
    assert ctrl.config.initial_tube() == cfg.initial_tube()


def test_explicit_constants_below_computed_warn_naming_both() -> None:
    path, cfg = paths.Sinusoid(), TubeMPCConfig(L_x=1.0, L_omega=0.002, n2=3)
    d = design(AUVParams(), path, cfg, with_contraction=False)
    with pytest.warns(TubeConstantsWarning) as rec:
        resolve_config(cfg, AUVParams(), path)
    text = " ".join(str(w.message) for w in rec)
    assert "L_x = 1 " in text and f"{d.L_x:.4g}" in text
    assert "L_omega = 0.002 " in text and f"{d.L_omega:.4g}" in text


def test_auto_constants_are_the_design_and_validated() -> None:
    path = paths.Sinusoid()
    base = TubeMPCConfig(L_x="auto", L_omega="auto", design_radius=1.0)
    d = design(AUVParams(), path, base, with_contraction=False)
    n_ok = d.longest_horizons()["lipschitz (computed)"]
    cfg = resolve_config(base.replace(n1=n_ok, n2=n_ok), AUVParams(), path)
    assert cfg.L_x == d.L_x and cfg.L_omega == d.L_omega
    with pytest.raises(ValueError, match=f"n2 = {n_ok}$"):
        resolve_config(base.replace(n1=n_ok + 1, n2=n_ok + 1), AUVParams(), path)
    with pytest.raises(ValueError, match="L_x"):
        TubeMPCConfig(L_x="auto").tightening()


def test_contraction_tightening_is_bounded_and_matches_its_formula() -> None:
    path = paths.Sinusoid()
    base = TubeMPCConfig(tightening_kind="contraction", design_radius=0.33, n1=10, n2=10)
    cfg = resolve_config(base, AUVParams(), path)
    rho, w = cfg.contraction_rate, cfg.contraction_step
    assert 0.0 < rho < 1.0
    k = np.arange(11)
    np.testing.assert_allclose(cfg.tightening(), w * (1 - rho**k) / (1 - rho), rtol=1e-14)
    assert np.all(np.diff(cfg.tightening()) > 0) and cfg.tightening()[-1] < w / (1 - rho)
    s0 = cfg.initial_tube()
    s = np.minimum(s0 + cfg.dt * cfg.gamma_max * k, cfg.S_max)
    assert np.all(s >= cfg.tightening() - 1e-12) and s0 <= cfg.S_max


def test_contraction_rate_bounds_sampled_discrete_jacobians() -> None:
    """ρ is the sampled maximum: a fresh, independent sample stays below it (or at most
    a hair above — it is not certified), and the certified continuous rate is positive."""
    from sqp_tube.discretization import rk4_error_input
    from sqp_tube.tube.contraction import contraction_design

    path, K = paths.Sinusoid(), TubeMPCConfig().local_gain
    region = reference_ranges(path, 0.0, 20.7, 0.33)
    c = contraction_design(AUVParams(), K, np.eye(6), OMEGA_1, path, region, 0.1, samples=20_000, seed=3)
    assert c.log_norm_rate > 0.0 and c.rate < 1.0
    rng = np.random.default_rng(11)
    Z, _ = sample_region(path, np.eye(6), region, 2000, rng)
    r_half = np.asarray(path.reference(5.0 + 0.05 * np.arange(2 * 2000 + 1)).r_m)
    _, Ad, Bd = rk4_error_input(Z, Z @ K.T, r_half, 0.1)
    T = c.metric
    gains = np.linalg.norm(T @ (Ad + Bd @ K) @ np.linalg.inv(T), ord=2, axis=(1, 2))
    assert gains.max() <= c.rate * (1 + 1e-3)


def test_auv_params_from_toml_and_json(tmp_path) -> None:
    (tmp_path / "v.toml").write_text("[auv]\nm_x = 300.0\nd_r = 80\n", encoding="utf-8")
    (tmp_path / "v.json").write_text(json.dumps({"m_y": 600.0, "f_r_max": 500.0}), encoding="utf-8")
    a, b = AUVParams.from_file(tmp_path / "v.toml"), AUVParams.from_file(tmp_path / "v.json")
    assert (a.m_x, a.d_r, a.m_y) == (300.0, 80.0, AUVParams().m_y)
    assert (b.m_y, b.f_r_max, b.f_r_min) == (600.0, 500.0, -500.0)
    (tmp_path / "bad.json").write_text(json.dumps({"mass": 1.0}), encoding="utf-8")
    with pytest.raises(ValueError, match="unknown field"):
        AUVParams.from_file(tmp_path / "bad.json")
    with pytest.raises(ValueError, match=".toml or .json"):
        AUVParams.from_file(tmp_path / "v.txt")


def test_tube_design_cli_writes_the_design(tmp_path, capsys) -> None:
    (tmp_path / "v.toml").write_text("m_x = 300.0\n", encoding="utf-8")
    out = tmp_path / "out"
    assert main(["tube-design", "--scenario", "paper-w2", "--params", str(tmp_path / "v.toml"),
                 "--region-radius", "1", "--out", str(out)]) == 0
    data = json.loads((out / "tube_design.json").read_text())
    assert data["params"]["m_x"] == 300.0 and data["omega_bar"] == [180.0, 700.0, 40.0]
    p = AUVParams(m_x=300.0)
    wb = np.array(data["omega_bar"])
    assert data["constants"]["L_omega"] == pytest.approx(lipschitz_disturbance(p, np.eye(6), wb), rel=1e-12)
    region = reference_ranges(paths.Sinusoid(), 0.0, 20.7, 1.0)
    assert data["constants"]["L_x"] == pytest.approx(lipschitz_state(p, np.eye(6), region), rel=1e-9)
    assert "lipschitz (declared)" in capsys.readouterr().out
    assert main(["tube-design", "--omega-bar", "1,2", "--out", str(out)]) == 2


@pytest.mark.slow
def test_report_section_shows_declared_and_computed_constants() -> None:
    from sqp_tube import scenarios
    from sqp_tube.report import tube_design_section

    sc = scenarios.get("paper-w1")
    d = design(AUVParams(), sc.path, sc.controller_config(), t_range=(0.0, sc.duration))
    text = tube_design_section([sc])
    assert "L_x = 1.8, L_ω = 0.001" in text
    assert f"| L_x (error-input hold) | 1.8 | {d.L_x:.4g} |" in text
    assert f"| lipschitz (declared) | {d.mu['lipschitz (declared)'][7]:.4g} | 10 |" in text


def _fake_search(calls: list):
    """A stand-in for the Nelder–Mead search that records its calls and ends at its start."""
    from types import SimpleNamespace

    def search(fun, x0, args=(), **_):
        calls.append(x0.copy())
        return SimpleNamespace(x=np.asarray(x0, float), fun=float(fun(x0, *args)))

    return search


def test_the_metric_search_is_kept_and_taken_up_by_the_next_process(tmp_path, monkeypatch) -> None:
    """What a search found is written beside numba's cache and read back on a miss of the
    in-process cache (another process): the same metric and certified rate, no search."""
    from sqp_tube.tube import contraction

    monkeypatch.setattr(contraction, "_cache_file", lambda key: tmp_path / f"contraction-metric-{key}.npy")
    calls: list = []
    monkeypatch.setattr(contraction, "minimize", _fake_search(calls))
    K, region = TubeMPCConfig().local_gain, reference_ranges(paths.Sinusoid(), 0.0, 20.7, 0.33)
    contraction._metric_cached.cache_clear()
    T1, lam1 = contraction.contraction_metric(K, np.eye(6), region)
    assert len(calls) == len(contraction._STARTS) and len(list(tmp_path.glob("contraction-metric-*.npy"))) == 1
    contraction._metric_cached.cache_clear()  # (as in a new process)
    T2, lam2 = contraction.contraction_metric(K, np.eye(6), region)
    assert len(calls) == len(contraction._STARTS)  # no search the second time
    np.testing.assert_array_equal(T1, T2)
    assert lam1 == lam2  # re-certified from the kept parameters: the same bound
    # other inputs, another key: searched again
    contraction._metric_cached.cache_clear()
    contraction.contraction_metric(K, 2.0 * np.eye(6), region)
    assert len(calls) == 2 * len(contraction._STARTS)
    contraction._metric_cached.cache_clear()


def test_a_damaged_or_unwritable_metric_cache_falls_back_to_the_search(tmp_path, monkeypatch) -> None:
    from sqp_tube.tube import contraction

    K, region = TubeMPCConfig().local_gain, reference_ranges(paths.Sinusoid(), 0.0, 20.7, 0.33)
    calls: list = []
    monkeypatch.setattr(contraction, "minimize", _fake_search(calls))
    monkeypatch.setattr(contraction, "_cache_file", lambda key: tmp_path / f"contraction-metric-{key}.npy")
    contraction._metric_cached.cache_clear()
    T_ok, lam_ok = contraction.contraction_metric(K, np.eye(6), region)
    (kept,) = tmp_path.glob("contraction-metric-*.npy")
    for damage in (b"not an array", np.array([1.0, np.nan, 0.0, 0.0]), np.zeros(3)):
        if isinstance(damage, bytes):
            kept.write_bytes(damage)
        else:
            np.save(kept, damage)
        contraction._metric_cached.cache_clear()
        n = len(calls)
        T, lam = contraction.contraction_metric(K, np.eye(6), region)
        assert len(calls) == n + len(contraction._STARTS)  # searched again
        np.testing.assert_array_equal(T, T_ok)
        assert lam == lam_ok
    blocked = tmp_path / "file"
    blocked.write_text("")  # a file where the folder should be: nothing can be written
    monkeypatch.setattr(contraction, "_cache_file", lambda key: blocked / "sub" / f"{key}.npy")
    contraction._metric_cached.cache_clear()
    T, lam = contraction.contraction_metric(K, np.eye(6), region)
    np.testing.assert_array_equal(T, T_ok)
    assert lam == lam_ok
    contraction._metric_cached.cache_clear()
