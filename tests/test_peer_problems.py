"""Problems 1 and 2 as CasADi NLPs: the same equations as ours, and the peers' first step."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

pytestmark = pytest.mark.skipif(importlib.util.find_spec("casadi") is None, reason="needs casadi (bench extra)")


def test_symbolic_thrust_offset_and_rk4_equal_the_model():
    import casadi as ca

    from sqp_tube.discretization import rk4_error_input
    from sqp_tube.model import thrust_offset
    from sqp_tube.params import AUVParams
    from sqp_tube.peers.expressions import rk4_step
    from sqp_tube.peers.expressions import thrust_offset as sx_thrust_offset
    from sqp_tube.scenarios import paper_w1
    from sqp_tube.steptime import HorizonReference

    rng = np.random.default_rng(3)
    sc, p = paper_w1(), AUVParams()
    Z, V, ref = ca.SX.sym("Z", 6), ca.SX.sym("V", 3), ca.SX.sym("ref", 6)
    r = ca.SX.sym("r", 3)
    f0 = ca.Function("f0", [Z, ref], [sx_thrust_offset(ca, Z, [ref[i] for i in range(6)], p)])
    phi = ca.Function("phi", [Z, V, r], [rk4_step(ca, Z, V, r[0], r[1], r[2], sc.dt)])
    h = HorizonReference.evaluate(sc.path, 1.3, sc.dt, 3)
    g0 = h.grid.at(0)
    ref0 = [getattr(g0, k) for k in ("u_m", "v_m", "r_m", "du_m", "dv_m", "dr_m")]
    for _ in range(5):
        z, v = rng.normal(size=6), rng.normal(size=3)
        np.testing.assert_allclose(np.asarray(f0(z, ref0)).ravel(), thrust_offset(z, g0, p), rtol=1e-12, atol=1e-9)
        expect = rk4_error_input(z[None], v[None], h.half.r_m[:3], sc.dt, False)[0][0]
        np.testing.assert_allclose(np.asarray(phi(z, v, h.half.r_m[:3])).ravel(), expect, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("peer", ["ipopt", "fatrop"])
def test_converged_first_step_satisfies_the_spec_problems(peer):
    from sqp_tube.discretization import rk4_error_input
    from sqp_tube.model import thrust_offset
    from sqp_tube.peers.controller import CasadiTubeMPC
    from sqp_tube.scenarios import paper_w1
    from sqp_tube.steptime import HorizonReference

    sc = paper_w1()
    ctrl = CasadiTubeMPC(sc.path, config=sc.controller_config(), peer=peer)
    cfg, p = ctrl.config, ctrl.params
    tau = ctrl.step(0.0, sc.initial_state())
    rec = ctrl.last
    assert not rec.fallback
    assert np.all(tau <= p.tau_max + 1e-9) and np.all(tau >= p.tau_min - 1e-9)
    ref = HorizonReference.evaluate(sc.path, 0.0, sc.dt, cfg.n1)
    Z, V = rec.nominal_plan, rec.nominal_inputs
    np.testing.assert_allclose(Z[0], rec.error_state, atol=1e-12)  # Z_0 = Z_nom(0) = X̃_e(0)
    np.testing.assert_allclose(Z[1:], rk4_error_input(Z[:-1], V, ref.half.r_m, sc.dt, False)[0], atol=1e-7)
    assert np.linalg.norm(Z[-1]) <= cfg.sigma + 1e-6  # terminal set, exact norm
    F = np.array([thrust_offset(Z[k], ref.grid.at(k), p) + p.mass_matrix_diag * V[k] for k in range(cfg.n1)])
    tol = 1e-7 * p.tau_max  # interior point: bounds relaxed by 1e-8 relative
    assert np.all(F <= cfg.alpha * p.tau_max + tol) and np.all(F >= cfg.alpha * p.tau_min - tol)
    X, U, S = rec.ancillary_plan, rec.ancillary_inputs, rec.tube_plan
    np.testing.assert_allclose(X[0], rec.error_state, atol=1e-12)
    np.testing.assert_allclose(
        X[1:], rk4_error_input(X[:-1], U, ref.half.r_m[: 2 * cfg.n2 + 1], sc.dt, False)[0], atol=1e-7
    )
    assert S[0] == pytest.approx(cfg.initial_tube()) and np.all(S >= -1e-9) and np.all(S <= cfg.S_max + 1e-9)
    # tightened tube holds where the slack is zero: ‖X_k − Z̄_k‖ ≤ S_k − μ_k + s_k
    mu = cfg.tightening()
    d = np.linalg.norm(X - Z[: cfg.n2 + 1], axis=1)
    assert np.all(d <= S - mu + rec.max_slack + 1e-6)
    np.testing.assert_allclose(
        tau,
        np.clip(thrust_offset(rec.error_state, ref.grid.at(0), p) + p.mass_matrix_diag * U[0], p.tau_min, p.tau_max),
        atol=1e-9,
    )


def test_fatrop_and_ipopt_first_plans_agree():
    from sqp_tube.peers.controller import CasadiTubeMPC
    from sqp_tube.scenarios import paper_w2

    sc = paper_w2()
    recs = {}
    for peer in ("ipopt", "fatrop"):
        ctrl = CasadiTubeMPC(sc.path, config=sc.controller_config(), peer=peer)
        ctrl.step(0.0, sc.initial_state())
        recs[peer] = ctrl.last
    a, b = recs["ipopt"], recs["fatrop"]
    np.testing.assert_allclose(a.nominal_plan, b.nominal_plan, atol=1e-5)
    np.testing.assert_allclose(a.ancillary_inputs, b.ancillary_inputs, atol=1e-4)


def test_rti_qp_solvers_take_the_same_step():
    """One sqpmethod iteration of Problem 2 from the same guess: HPIPM (given the stage
    dimensions), qpOASES and qrqp solve the same QP, so they return the same iterate."""
    import casadi as ca

    from sqp_tube.peers.controller import CasadiTubeMPC
    from sqp_tube.peers.nlp import ParametricNLP
    from sqp_tube.peers.registry import get
    from sqp_tube.scenarios import paper_w1
    from sqp_tube.steptime import HorizonReference

    sc = paper_w1()
    ctrl = CasadiTubeMPC(sc.path, config=sc.controller_config(), peer="ipopt")
    x = sc.initial_state()
    ctrl.step(0.0, x)
    ctrl.step(sc.dt, x)  # a warm point: nominal plan of t = δ, the vehicle held back
    rec, cfg = ctrl.last, ctrl.config
    ref = HorizonReference.evaluate(sc.path, sc.dt, sc.dt, cfg.n1)
    N2 = cfg.n2
    par = np.concatenate([rec.nominal_plan[: N2 + 1].ravel(), ref.half.r_m[: 2 * N2 + 1], ctrl._ref_params(ref, N2)])
    steps = {}
    for name in ("rti-hpipm", "rti-qpoases", "rti-qrqp"):
        peer = get(name)
        from sqp_tube.peers.problems import ancillary_problem

        prob = ancillary_problem(ca, cfg, ctrl.params, peer.form)
        nlp = ParametricNLP(ca, prob, peer.plugin, peer.options(prob.ocp))
        w0 = np.zeros(prob.ocp.nx_total)
        for k in range(N2 + 1):
            prob.ocp.put(w0, "X", k, rec.nominal_plan[k])
            prob.ocp.put(w0, "S", k, rec.tube_size)
        res = nlp.solve(w0, par, {"X": rec.error_state, "S": np.array([rec.tube_size])})
        assert res.iterations == 1 and res.finite
        steps[name] = res.w
    scale = np.maximum(1.0, np.abs(steps["rti-qpoases"]))
    for name in ("rti-hpipm", "rti-qrqp"):
        assert np.max(np.abs(steps[name] - steps["rti-qpoases"]) / scale) < 1e-4, name


def test_bad_arguments():
    from sqp_tube.config import TubeMPCConfig
    from sqp_tube.peers.controller import CasadiTubeMPC
    from sqp_tube.scenarios import paper_w1

    sc = paper_w1()
    with pytest.raises(ValueError, match="unknown peer 'snopt'"):
        CasadiTubeMPC(sc.path, peer="snopt")
    with pytest.raises(TypeError, match="peer"):
        CasadiTubeMPC(sc.path, peer=3)
    with pytest.raises(ValueError, match="prediction_hold"):
        CasadiTubeMPC(sc.path, config=TubeMPCConfig(prediction_hold="thrust"))
    with pytest.raises(TypeError, match="config"):
        CasadiTubeMPC(sc.path, config={"n1": 7})
