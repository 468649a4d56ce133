"""Golden closed-loop runs: the controller's behaviour, step by step, is pinned.

Recorded from the implementation before the compiled hot path (``python
tests/test_golden.py --record [CASE-SUBSTRING]`` re-records them, or those whose
name contains the substring; a deliberate change of behaviour does so in its own
commit that says why: the OSQP cases were re-recorded when OSQP's equilibration
went from 10 to 3 passes, the Clarabel cases when Clarabel's went from 10 to 1 —
``MPC_DEFAULTS`` in ``solvers/osqp_.py`` and ``solvers/clarabel_.py``; the OSQP cases
again when Problem 2's QP began to start from OSQP's own last iterate
(``TubeMPCConfig.p2_qp_start="solver"``; the earlier ones kept as the
``osqp-lin-shifted`` cases), and all of them when Problem 2's OSQP went to one
equilibration pass, ``sqp_tube.ancillary.P2_OSQP_OPTIONS``, and again when both problems'
OSQP went to less over-relaxation, α = 1.4 instead of 1.6
(``sqp_tube.nominal.P1_OSQP_OPTIONS``, ``P2_OSQP_OPTIONS``: fewer ADMM iterations,
``bench/admm_settings.py``), and when Problem 2's ρ went to 0.06, adaptive within a solve
and restored before the next linearisation (``OSQPBackend.rho_restore``); the OSQP and
Clarabel cases again when Problem 1's QPs without an active inequality began to be solved as
their LQ subproblem, exactly and without the back-end (``TubeMPCConfig.p1_lq_solve``: the
back-ends' plans are within their tolerances of the exact ones, 1e-5, and the thrusts move
by up to 1.1e-5 of the range), the former runs kept as the ``-p1-backend`` cases; the Clarabel
cases (both) again when Problem 2's Clarabel began to stop its KKT refinement at 1e-7
(``sqp_tube.ancillary.P2_CLARABEL_OPTIONS``, ``bench/clarabel_settings.py``: thrusts
within 5.3e-6 of the range, tube sizes within 4.1e-6); the ``osqp-lin`` cases when Problem
2's QPs began to be solved by the Riccati recursion with its active set guessed from the last
solution's and the least-norm multipliers of its last stage (``TubeMPCConfig.p2_lq_solve``,
2026-12-24), the former runs kept as the ``-p2-backend`` cases, and again when that solve began
to exchange a joining row that makes its active rows dependent for the active row whose
multiplier reaches zero first (the QPs right after the cold start, OSQP's before: thrusts
within 5.4e-4 of the range, tube sizes within 1.2e-4, error states within 1.3e-3); all of them when
the cold start's QPs began to be solved by the compiled interior point
(:class:`sqp_tube.ocp.cone_ipm.ConeInteriorPoint`, 2026-12-25: its QPs end at μ ≤ 1e-6, Clarabel's
at its own tolerances, and the cold start stops where its plan is usable: thrusts within 1.4e-4
of the range in the first steps and 2.3e-8 after 10 s, tube sizes within 1.3e-5, error states
within 3.2e-4, no fallback added); the ``clarabel-soc`` cases when Problem 2's QPs with exact
cones began to be solved by the compiled interior point
(:class:`sqp_tube.ocp.tube_ipm.TubeInteriorPoint`, 2026-12-25: its QPs end at 1e-8, Clarabel's
at its own tolerances: thrusts within 1.0e-6 of the range in the first steps and 1.0e-9 after
10 s, tube sizes within 1.2e-5, error states within 2.0e-6, no fallback added), the former
runs kept as the ``clarabel-soc-p2-backend`` cases. Each case is a 20 s paper scenario
(ω1 or ω2) with one back-end and norm treatment and one prediction hold, without
a QP time limit (so that the run does not depend on how busy the machine is).

A faster implementation must reproduce every step: thrusts within 1e-6 of each
axis' actuator range, tube sizes within 1e-8. Where a back-end's termination test
ends one QP at another iteration (floating-point order changes a residual by
1e-15 and an ADMM check falls on the other side), the step may differ more; the
test then requires that step to show a different QP iteration count and the run
to rejoin the golden one within a few steps.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from sqp_tube import TubeMPC
from sqp_tube.scenarios import paper_w1, paper_w2
from sqp_tube.simulation import simulate

GOLDEN_DIR = Path(__file__).parent / "golden"
SCENARIOS = {"paper-w1": paper_w1, "paper-w2": paper_w2}
#: name -> (back-end, norm treatment, where Problem 2's QP starts: ``p2_qp_start``, whether
#: Problem 1's and Problem 2's QPs are first solved by the Riccati recursion with a small active
#: set: ``p1_lq_solve``, ``p2_lq_solve``, and whether Problem 2 keeps its compiled interior point
#: with exact cones: ``AncillaryProblem.use_interior_point``). The ``osqp-lin-shifted`` cases pin the shifted
#: start, the default before ``"solver"``; they and the ``-p1-backend`` cases (the runs
#: recorded before the LQ solve, which their files are) pin the back-end solving every QP of
#: Problem 1; the ``-p2-backend`` cases (the ``osqp-lin`` runs before Problem 2's Riccati
#: solve, their files renamed) OSQP solving every QP of Problem 2. With exact cones Problem 2
#: has no Riccati solve (the first step's, :mod:`sqp_tube.ancillary_start`, excepted); its QPs go
#: to the compiled interior point first (:class:`sqp_tube.ocp.tube_ipm.TubeInteriorPoint`), and
#: the ``clarabel-soc-p2-backend`` and ``clarabel-soc-p1-backend`` cases, without it, pin
#: Clarabel solving them (the former are the ``clarabel-soc`` runs recorded before it, their
#: files copied).
BACKENDS = {
    "osqp-lin": ("osqp", "linearized", "solver", True, True, True),
    "osqp-lin-p2-backend": ("osqp", "linearized", "solver", True, False, True),
    "osqp-lin-p1-backend": ("osqp", "linearized", "solver", False, False, True),
    "osqp-lin-shifted": ("osqp", "linearized", "shifted", False, False, True),
    "clarabel-soc": ("clarabel", "soc", "solver", True, True, True),
    "clarabel-soc-p2-backend": ("clarabel", "soc", "solver", True, True, False),
    "clarabel-soc-p1-backend": ("clarabel", "soc", "solver", False, True, False),
}
HOLDS = ("error_input", "thrust")
CASES = [(s, b, h) for s in SCENARIOS for b in BACKENDS for h in HOLDS]

THRUST_TOL = 1e-6  # of each axis' actuator range
TUBE_TOL = 1e-8
REJOIN_STEPS = 5


def case_name(scenario: str, backend: str, hold: str) -> str:
    return f"{scenario}_{backend}_{hold}"


def run_case(scenario: str, backend: str, hold: str) -> dict[str, np.ndarray]:
    """One closed-loop run of a golden case; the per-step values the test compares."""
    sc = SCENARIOS[scenario]()
    name, mode, start, lq1, lq2, ipm2 = BACKENDS[backend]
    # no wall-clock limit: a QP cut short by a busy machine must not change the run
    cfg = sc.controller_config().replace(
        norm_mode=mode, prediction_hold=hold, qp_time_limit=None, p2_qp_start=start, p1_lq_solve=lq1, p2_lq_solve=lq2
    )
    ctrl = TubeMPC(sc.path, config=cfg, backend=name)
    if not ipm2:
        ctrl.p2.use_interior_point(False)
    res = simulate(ctrl, sc)
    col = res.columns
    return {
        "thrust": res.thrust,
        "tube_size": res.tube_sizes,
        "tube_size_next": col["tube_size_next"],
        "p1_iterations": col["p1_iterations"],
        "p2_iterations": col["p2_iterations"],
        "p1_sqp_iterations": col["p1_sqp_iterations"],
        "p2_sqp_iterations": col["p2_sqp_iterations"],
        "fallback": col["fallback"].astype(bool),
        "error_states": res.error_states,
    }


def _differing_steps(got: dict, ref: dict, span: np.ndarray) -> np.ndarray:
    d_tau = np.max(np.abs(got["thrust"] - ref["thrust"]) / span, axis=1)
    d_s = np.maximum(
        np.abs(got["tube_size"] - ref["tube_size"]), np.abs(got["tube_size_next"] - ref["tube_size_next"])
    )
    return np.flatnonzero((d_tau > THRUST_TOL) | (d_s > TUBE_TOL))


@pytest.mark.parametrize("scenario,backend,hold", CASES, ids=[case_name(*c) for c in CASES])
def test_golden_run(scenario: str, backend: str, hold: str) -> None:
    path = GOLDEN_DIR / f"{case_name(scenario, backend, hold)}.npz"
    ref = dict(np.load(path))
    got = run_case(scenario, backend, hold)
    sc = SCENARIOS[scenario]()
    ctrl_params = TubeMPC(sc.path, config=sc.controller_config()).params
    span = ctrl_params.tau_max - ctrl_params.tau_min
    assert got["thrust"].shape == ref["thrust"].shape
    bad = _differing_steps(got, ref, span)
    if bad.size == 0:
        return
    # every differing run of steps must start at a step whose QP iteration count differs
    # (the termination test fell the other way) and end within REJOIN_STEPS steps
    iters_differ = (got["p1_iterations"] != ref["p1_iterations"]) | (got["p2_iterations"] != ref["p2_iterations"])
    starts = bad[np.concatenate([[True], np.diff(bad) > 1])]
    ends = bad[np.concatenate([np.diff(bad) > 1, [True]])]
    for k0, k1 in zip(starts, ends, strict=True):
        d_tau = float(np.max(np.abs(got["thrust"][k0] - ref["thrust"][k0]) / span))
        assert iters_differ[k0], (
            f"step {k0}: thrust differs by {d_tau:.3g} of the range with the same QP iteration counts"
        )
        assert k1 - k0 < REJOIN_STEPS, f"steps {k0}–{k1}: the run does not rejoin the golden one"
    assert np.array_equal(got["fallback"], ref["fallback"]), "fallback steps differ"


def record(only: str = "") -> None:
    """Re-record the golden runs whose case name contains ``only`` (all by default)."""
    GOLDEN_DIR.mkdir(exist_ok=True)
    for case in CASES:
        if only not in case_name(*case):
            continue
        out = run_case(*case)
        np.savez_compressed(GOLDEN_DIR / f"{case_name(*case)}.npz", **out)
        print(case_name(*case), "fallbacks", int(out["fallback"].sum()))


if __name__ == "__main__":
    if "--record" in sys.argv:
        rest = sys.argv[sys.argv.index("--record") + 1 :]
        record(rest[0] if rest else "")
    else:
        print("usage: python tests/test_golden.py --record [CASE-SUBSTRING]")
