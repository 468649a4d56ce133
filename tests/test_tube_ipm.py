"""The compiled stage-structured interior point on Problem 2's QPs (exact cones).

Checked on the QPs of the paper's closed loops against the problem's own matrices (the KKT
conditions of the QP, in the back-ends' sign convention), against Clarabel on the same QP
(objective, first input), inside the closed loop (every Problem 2 QP after the first step
its own, no fallback), and where it must give the QP to the back-end (iterations or time
used up).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.conic import assert_cones_kkt, workspace_A_G

from sqp_tube import TubeMPC
from sqp_tube.ancillary import AncillaryProblem
from sqp_tube.kernels import stage_ipm as _ksi
from sqp_tube.ocp.tube_ipm import TubeInteriorPoint
from sqp_tube.scenarios import get
from sqp_tube.simulation import simulate

SCENARIOS = ("paper-w1", "paper-w2")


def _controller(name: str, sc=None, **changes) -> TubeMPC:
    sc = get(name) if sc is None else sc
    cfg = sc.controller_config().replace(norm_mode="soc", qp_time_limit=None, **changes)
    return TubeMPC(sc.path, config=cfg, backend="clarabel")


def _after(name: str, seconds: float, **changes) -> tuple[TubeMPC, object]:
    """A controller after ``seconds`` of the scenario's closed loop, and its simulation."""
    sc = get(name).replace(duration=seconds)
    ctrl = _controller(name, sc, **changes)
    res = simulate(ctrl, sc)
    return ctrl, res


@pytest.fixture(scope="module", params=[(n, s) for n in SCENARIOS for s in (0.5, 3.0)], ids=lambda p: f"{p[0]}-{p[1]}s")
def last_qp(request):
    """The last step's Problem 2 QP (linearised, measurement inserted) after 0.5 s (the
    approach: the tube's cones active at the last stage) and 3 s of the closed loop."""
    name, seconds = request.param
    ctrl, _ = _after(name, seconds)
    return ctrl.p2


def test_the_solution_meets_the_qps_kkt_conditions(last_qp):
    """Stationarity ``P z + q + Aᵀy − Gᵀy_cone = 0`` with the problem's own A and G (the
    multipliers mapped to its rows with the back-ends' signs, the initial-state rows' and the
    terminal equality's included), the rows within their bounds, the cones' primal and dual
    parts in the cone and complementary (to the tolerance's μ)."""
    p2 = last_qp
    ipm = p2.interior_point
    ipm.reset()  # (from the rows' values and the identity)
    info = ipm.solve(p2.ws.q)
    assert info is not None and info.usable and info.ipm and not info.lq
    assert ipm.last_status == _ksi.STAGE_QP_SOLVED and 4 <= ipm.last_iterations <= ipm.max_iter
    ws = p2.ws
    A, G = workspace_A_G(ws)
    z, y, yc = info.z, info.y, info.y_cone
    stationarity = p2.cost_gradient(z) + A.T @ y - G.T @ yc
    assert np.max(np.abs(stationarity)) < 1e-6
    Az = A @ z
    assert np.max(ws.l - Az) < 1e-7 and np.max(Az - ws.u) < 1e-7
    assert np.all(y[np.isinf(ws.u)] <= 1e-9) and np.all(y[np.isinf(ws.l)] >= -1e-9)
    gap = np.where(y > 0, ws.u - Az, np.where(y < 0, Az - ws.l, 0.0))
    assert np.max(np.abs(y * np.nan_to_num(gap, posinf=0.0, neginf=0.0))) < 1e-5
    assert_cones_kkt(ws, G, z, yc, 1e-5)
    # the terminal equality X_N − Z̄_N = (p − n)/κ holds with p, n ≥ 0
    p, n = z[p2.s_term[0]], z[p2.s_term[1]]
    assert np.min(np.minimum(p, n)) >= -1e-9
    assert np.max(np.abs(z[p2.X[p2.N]] - p2.z_bar[p2.N] - (p - n) / p2.kappa)) < 1e-12


def test_the_solution_is_clarabels_optimum(last_qp):
    """The same QP on Clarabel: the objectives agree to 1e-5 (the interior point's is not
    higher by more than that: its tolerance is the tighter), the first thrust to 1e-5 of the
    actuator range and the next tube size to 1e-4."""
    p2 = last_qp
    ipm = p2.interior_point
    ipm.reset()
    mine = ipm.solve(p2.ws.q)
    assert mine is not None
    p2._flush_push()  # (the data the back-end has not had)
    p2.ws.warm_start(None, None)
    theirs = p2.ws.solve()
    assert theirs.usable and theirs.status == "solved"
    f_mine, f_theirs = p2.cost(mine.z), p2.cost(theirs.z)
    assert abs(f_mine - f_theirs) < 1e-5 * (1.0 + abs(f_theirs)) and f_mine <= f_theirs + 1e-6
    md = p2.params.mass_matrix_diag
    span = p2.f_max - p2.f_min
    d_tau = md * np.abs(mine.z[p2.U[0]] - theirs.z[p2.U[0]]) / span
    assert np.max(d_tau) < 1e-5
    assert abs(mine.z[p2.S[1]] - theirs.z[p2.S[1]]) < 1e-4


def test_a_warm_start_ends_at_the_cold_starts_solution_in_fewer_iterations(last_qp):
    """From the last solve's multipliers (the controller's warm start) and from the identity:
    the same solution to the tolerance's precision, the warm one in fewer iterations."""
    p2 = last_qp
    ipm = p2.interior_point
    ipm.reset()
    cold = ipm.solve(p2.ws.q)
    its_cold = ipm.last_iterations
    warm = ipm.solve(p2.ws.q)  # (warm from the solve just made: the same QP)
    assert cold is not None and warm is not None
    assert ipm.last_iterations < its_cold
    # (to the tolerance: the exact penalty's slacks end within some 1e-7 of zero, scaled by κ)
    assert abs(p2.cost(warm.z) - p2.cost(cold.z)) < 1e-5 * (1.0 + abs(p2.cost(cold.z)))
    assert np.max(np.abs(warm.z[p2.U[0]] - cold.z[p2.U[0]])) < 1e-4


@pytest.mark.parametrize("name", SCENARIOS)
def test_the_closed_loop_solves_problem_2_without_the_back_end(name):
    """Over 4 s of the closed loop every Problem 2 QP after the first step's (the Riccati
    start's, :mod:`sqp_tube.ancillary_start`) is the interior point's, with its iterations and
    time recorded as a QP solver's, and none falls back."""
    ctrl, res = _after(name, 4.0)
    col = res.columns
    ipm = col["p2_ipm"].astype(bool)
    assert not ipm[0] and ipm[1:].all()
    assert not col["fallback"].any()
    its = col["p2_iterations"][1:]
    assert np.all(its >= 1) and np.all(its <= ctrl.p2.interior_point.max_iter)
    assert np.all(col["p2_qp_wall_s"][1:] > 0.0)
    assert res.metrics()["p2_ipm"] == len(ipm) - 1  # (the report's count)


def test_a_qp_it_does_not_solve_goes_to_clarabel():
    """With its iterations capped at 2 the interior point does not end at the optimum: the
    attempt returns None and the step's Problem 2 is Clarabel's (not flagged ``p2_ipm``, no
    fallback), the thrust the same as with the interior point to 1e-5 of the range."""
    ctrl, res = _after("paper-w1", 1.0)
    sc = get("paper-w1").replace(duration=1.0)
    capped = _controller("paper-w1", sc)
    capped.p2.interior_point.max_iter = 2
    res_capped = simulate(capped, sc)
    col = res_capped.columns
    assert not col["p2_ipm"].any() and not col["fallback"].any()
    assert capped.p2.interior_point.last_status == _ksi.STAGE_QP_ITERATIONS
    span = ctrl.params.tau_max - ctrl.params.tau_min
    assert np.max(np.abs(res_capped.thrust - res.thrust) / span) < 1e-5


def test_the_time_limit_caps_its_iterations(last_qp):
    """A time limit below one iteration's measured time: no iteration, the attempt declines
    (the back-end gets the time); a limit of a few iterations' time caps them."""
    p2 = last_qp
    ipm = p2.interior_point
    ipm.reset()
    assert not ipm.attempt(p2.ws.q, 1e-9)
    assert ipm.last_status == _ksi.STAGE_QP_ITERATIONS and ipm.last_iterations == 0
    per_iter = ipm._iteration_s.value()
    ipm.attempt(p2.ws.q, 2.5 * per_iter)
    assert ipm.last_iterations <= 2
    assert ipm.attempt(p2.ws.q, math.inf)


def test_only_exact_cones_with_the_identity_shape_get_it():
    """The linearised norms and ``p2_lq_solve=False`` have no interior point; a shape ``Q̄``
    other than the identity has none either (the kernel's cones are ``X − Z̄`` unscaled),
    and building one there is refused with the reason."""
    assert _controller("paper-w1").p2.interior_point is not None
    assert _controller("paper-w1", p2_lq_solve=False).p2.interior_point is None
    sc = get("paper-w1")
    lin = TubeMPC(sc.path, config=sc.controller_config().replace(norm_mode="linearized"), backend="osqp")
    assert lin.p2.interior_point is None
    with pytest.raises(ValueError, match="norm_mode='soc'"):
        TubeInteriorPoint(lin.p2)
    cfg = sc.controller_config().replace(norm_mode="soc", Qbar=np.diag([1.0, 1.0, 1.0, 2.0, 2.0, 2.0]))
    shaped = AncillaryProblem(lin.params, cfg, "clarabel")
    assert shaped.interior_point is None
    with pytest.raises(ValueError, match="identity"):
        TubeInteriorPoint(shaped)


def test_a_non_finite_iterate_is_never_a_solution(last_qp):
    """Data that make the iterates NaN (a NaN in the dynamics' offset): the kernel does not
    report it solved (``max()`` drops a NaN residual: each is checked), and the attempt hands
    the QP to the back-end."""
    p2 = last_qp
    ipm = p2.interior_point
    ipm.reset()
    assert ipm.attempt(p2.ws.q)
    d = ipm._d.copy()
    d[3, 0] = np.nan
    args = (ipm._A, ipm._B, d, ipm._H0, ipm._g0, ipm._nr, ipm._R, ipm._c0r, ipm._nc, ipm._C, ipm._c0c, ipm._ns)
    for warm in (False, True):
        status = _ksi.stage_qp_solve(
            *args, ipm.max_iter, ipm.tol, ipm._v, ipm._lam.copy(), ipm._u.copy(), ipm._z.copy(), ipm._info, warm, 1e-2,
            ipm._fw, ipm._iw,
        )  # fmt: skip
        assert status != _ksi.STAGE_QP_SOLVED
    # through the problem: a NaN in its linearisation, the attempt declines
    saved = p2.lin.Xn[3, 0]
    p2.lin.Xn[3, 0] = np.nan
    try:
        assert not ipm.attempt(p2.ws.q)
        assert ipm.last_status != _ksi.STAGE_QP_SOLVED
    finally:  # (the fixture's problem is shared by the module's tests)
        p2.lin.Xn[3, 0] = saved
        ipm.reset()


_ALLOCATIONS = """
import numpy as np
from numba.core.runtime import rtsys
from sqp_tube import TubeMPC
from sqp_tube.kernels import stage_ipm as S
from sqp_tube.scenarios import get
from sqp_tube.simulation import simulate
sc = get("paper-w1").replace(duration=0.5)
ctrl = TubeMPC(sc.path, config=sc.controller_config().replace(norm_mode="soc", qp_time_limit=None), backend="clarabel")
simulate(ctrl, sc)
ip = ctrl.p2.interior_point
counts = []
for max_iter in (0, 1, 8):
    args = (ip._A, ip._B, ip._d, ip._H0, ip._g0, ip._nr, ip._R, ip._c0r, ip._nc, ip._C, ip._c0c, ip._ns, max_iter,
            ip.tol, ip._v, ip._lam, ip._u, ip._z, ip._info, False, 1e-2, ip._fw, ip._iw)
    S.stage_qp_solve(*args)
    before = rtsys.get_allocation_stats().alloc
    S.stage_qp_solve(*args)
    counts.append(rtsys.get_allocation_stats().alloc - before)
print(*counts, sum(isinstance(a, np.ndarray) for a in args), int(ip._info[1]))
"""


def test_a_solve_allocates_nothing_but_its_arguments_boxing():
    """numba's allocation counter (``NUMBA_NRT_STATS``, in a subprocess: it is read at start)
    over one kernel call: the same count for 0, 1 and 8 interior-point iterations, equal to the
    number of array arguments (the call's boxing of each): the work arrays are views of the
    buffers passed in, and an iteration allocates nothing."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_NRT_STATS="1")
    out = subprocess.run([sys.executable, "-c", _ALLOCATIONS], capture_output=True, text=True, env=env, check=True)
    c0, c1, c8, n_arrays, its = map(int, out.stdout.split())
    assert its >= 4  # (the 8-iteration call iterated)
    assert c0 == c1 == c8 == n_arrays
