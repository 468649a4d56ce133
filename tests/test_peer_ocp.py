"""The stage-wise OCP builder: ordering, structure flags, dimensions, shift, bad input."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

pytestmark = pytest.mark.skipif(importlib.util.find_spec("casadi") is None, reason="needs casadi (bench extra)")


@pytest.fixture
def ca():
    import casadi

    return casadi


def _two_stage(ca):
    from sqp_tube.peers.ocp import StagewiseOCP

    ocp = StagewiseOCP(ca, 2)
    x = [ocp.state(k, "x", 2) for k in range(3)]
    u = [ocp.control(k, "u", 1, lb=-1.0, ub=1.0) for k in range(2)]
    for k in range(2):
        ocp.constrain(k, "path", x[k][0] + u[k], -5.0, 5.0)  # declared before the dynamics on purpose
        ocp.dynamics(k, x=ca.vertcat(x[k][0] + u[k], 2 * x[k][1]))
    ocp.constrain(2, "end", x[2][0], 0.5, 0.5)
    ocp.add_cost(ca.sumsqr(ca.vertcat(*x)) + ca.sumsqr(ca.vertcat(*u)))
    ocp.finalize()
    return ocp


def test_variables_stage_by_stage_and_gap_rows_first(ca):
    ocp = _two_stage(ca)
    # x0 (2), u0 (1), x1 (2), u1 (1), x2 (2)
    assert [ocp.x_index[(n, k)] for n, k in [("x", 0), ("u", 0), ("x", 1), ("u", 1), ("x", 2)]] == [
        slice(0, 2),
        slice(2, 3),
        slice(3, 5),
        slice(5, 6),
        slice(6, 8),
    ]
    # stage 0: gap (2 rows) then path; stage 1: gap then path; stage 2: path
    assert ocp.g_index[("dyn:x", 0)] == slice(0, 2) and ocp.g_index[("path", 0)] == slice(2, 3)
    assert ocp.g_index[("dyn:x", 1)] == slice(3, 5) and ocp.g_index[("path", 1)] == slice(5, 6)
    assert ocp.g_index[("end", 2)] == slice(6, 7)
    assert ocp.equality == [True, True, False, True, True, False, True]  # the end row has lb == ub
    assert (ocp.dims.nx, ocp.dims.nu, ocp.dims.ng) == ((2, 2, 2), (1, 1, 0), (1, 1, 1))
    assert ocp.dims.hpipm() == {"N": 2, "nx": [2, 2, 2], "nu": [1, 1, 0], "ng": [1, 1, 1]}
    np.testing.assert_array_equal(ocp.lbx, [-np.inf, -np.inf, -1, -np.inf, -np.inf, -1, -np.inf, -np.inf])
    # the gap rows are x_{k+1} − φ_k: zero on a roll-out
    w = np.array([1.0, 2.0, 0.5, 1.5, 4.0, -0.25, 1.25, 8.0])
    g = np.asarray(ca.Function("g", [ocp.x], [ocp.g])(w)).ravel()
    np.testing.assert_allclose(g[[0, 1, 3, 4]], 0.0, atol=1e-15)
    np.testing.assert_allclose(g[[2, 5, 6]], [1.5, 1.25, 1.25])


def test_structure_detectors_read_the_same_dimensions(ca):
    """fatrop's and HPIPM's automatic structure detection accept the ordering and a solve
    of the tiny OCP agrees with IPOPT."""
    ocp = _two_stage(ca)
    nlp = {"x": ocp.x, "f": ocp.cost, "g": ocp.g}
    args = {"x0": np.zeros(8), "lbx": ocp.lbx, "ubx": ocp.ubx, "lbg": ocp.lbg, "ubg": ocp.ubg}
    lbx, ubx = ocp.lbx.copy(), ocp.ubx.copy()
    lbx[:2] = ubx[:2] = [1.0, 0.1]
    args.update(lbx=lbx, ubx=ubx)
    ref = ca.nlpsol(
        "i", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10}
    )(**args)
    fat = ca.nlpsol(
        "f",
        "fatrop",
        nlp,
        {
            "structure_detection": "auto",
            "equality": ocp.equality,
            "fatrop": {"tol": 1e-10, "print_level": 0},
            "print_time": False,
        },
    )(**args)
    np.testing.assert_allclose(np.asarray(fat["x"]).ravel(), np.asarray(ref["x"]).ravel(), atol=1e-6)
    qp = ca.nlpsol(
        "h",
        "sqpmethod",
        nlp,
        {
            "qpsol": "hpipm",
            "qpsol_options": ocp.dims.hpipm(),
            "print_time": False,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
        },
    )
    np.testing.assert_allclose(np.asarray(qp(**args)["x"]).ravel(), np.asarray(ref["x"]).ravel(), atol=1e-5)


def test_shift_moves_blocks_one_stage(ca):
    ocp = _two_stage(ca)
    w = np.arange(8.0)
    s = ocp.shift(w, ocp.x_index)
    # x0 ← x1, x1 ← x2, x2 kept; u0 ← u1, u1 kept
    np.testing.assert_array_equal(s, [3, 4, 5, 6, 7, 5, 6, 7])
    g = ocp.shift(np.arange(7.0), ocp.g_index)
    np.testing.assert_array_equal(g, [3, 4, 5, 3, 4, 5, 6])  # "end" exists at stage 2 only


def test_bad_declarations_raise(ca):
    from sqp_tube.peers.ocp import StagewiseOCP

    with pytest.raises(ValueError, match="N must be"):
        StagewiseOCP(ca, 0)
    ocp = StagewiseOCP(ca, 1)
    x0 = ocp.state(0, "x", 1)
    ocp.state(1, "x", 1)
    with pytest.raises(ValueError, match="last stage has no controls"):
        ocp.control(1, "u", 1)
    with pytest.raises(ValueError, match="declared twice"):
        ocp.state(0, "x", 1)
    with pytest.raises(ValueError, match="exactly the states"):
        ocp.dynamics(0, y=x0)
    with pytest.raises(ValueError, match="no dynamics"):
        ocp.finalize()
