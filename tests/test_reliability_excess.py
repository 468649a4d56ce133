"""Reliability, disturbances beyond the declared bound (issue 7, item 3): ω2 × 2, a step
current switched on mid-run, the vehicle kicked 2 m off the path. No exception; the
thrust stays within limits; where the excess makes the plan infeasible the slacks take
it (``max_slack > 0``) and the step record reports the tube violation; once the excess
ends, the controller is back in its tube within a few seconds.

Figures for all cases (and ω2 × 3, ω2 × 4 for 4 s): ``bench/reliability.py --section excess``.
"""

from __future__ import annotations

import math

import numpy as np

from sqp_tube import scenarios
from sqp_tube.controller import TubeMPC
from sqp_tube.disturbances import Constant, FromCallable, Omega1, Omega2, Scaled, Sum
from sqp_tube.plant import Plant

OMEGA1_BAR = np.array([90.0, 250.0, 10.0])
TOL = 1e-9


def closed_loop(scenario, disturbance, duration, kick_at=None, kick_m=2.0):
    """The scenario's controller (told the declared ω̄) against ``disturbance``; optionally
    the vehicle is moved ``kick_m`` to the left of the path at ``kick_at``."""
    # no QP time limit: "no fallback" below must not depend on the machine's load
    ctrl = TubeMPC(scenario.path, config=scenario.controller_config().replace(qp_time_limit=None))
    plant = Plant(ctrl.params, disturbance, scenario.plant_substeps)
    dt, x = scenario.dt, scenario.initial_state()
    n = int(round(duration / dt))
    out = {k: np.empty(n) for k in ("t", "max_slack", "tube_violation", "fallback")}
    taus = np.empty((n, 3))
    for k in range(n):
        t = k * dt
        if kick_at is not None and abs(t - kick_at) < 1e-9:
            psi = scenario.path.reference(t).psi_m
            x = x + np.array([-kick_m * math.sin(psi), kick_m * math.cos(psi), 0, 0, 0, 0])
        taus[k] = ctrl.step(t, x)
        rec = ctrl.last
        out["t"][k], out["max_slack"][k] = t, rec.max_slack
        out["tube_violation"][k], out["fallback"][k] = rec.tube_violation, rec.fallback
        x = plant.step(x, taus[k], t, dt)
    assert np.all(np.isfinite(taus))
    assert np.all(taus <= ctrl.params.tau_max) and np.all(taus >= ctrl.params.tau_min)
    assert not out["fallback"].any()  # the QPs stay solvable: the slacks take the excess
    for key in ("max_slack", "tube_violation"):
        assert np.all(np.isfinite(out[key]))
    return out


def back_in_tube_after(run, t_end):
    """Seconds after ``t_end`` until the tube holds for the rest of the run."""
    t, viol = run["t"], run["tube_violation"]
    bad = np.nonzero((t >= t_end - 1e-9) & (viol > TOL))[0]
    return 0.0 if bad.size == 0 else float(t[bad[-1]] + 0.1 - t_end)


def report(name, run, on, off):
    during = (run["t"] >= on - 1e-9) & (run["t"] <= off + 1e-9)
    print(
        f"\n{name}: max slack during {run['max_slack'][during].max():.3g}, "
        f"max tube violation during {run['tube_violation'][during].max():.3g}, "
        f"back in tube {back_in_tube_after(run, off):.1f} s after {off:g} s"
    )
    return during


def test_omega2_twice_its_bound_is_absorbed():
    """ω2 × 2 against a controller told ω̄2: the tube (S ≈ 1.73) is far wider than what
    the doubled disturbance does (‖X̃ − Z_nom‖ ≤ 0.3 measured), so nothing is infeasible."""
    run = closed_loop(scenarios.paper_w2(), Scaled(Omega2(), 2.0), 20.0)
    after = run["t"] >= 2.0
    report("omega2 x 2", run, 2.0, 20.0)
    assert np.max(run["tube_violation"][after]) <= TOL
    assert np.max(run["max_slack"][after]) < 1e-6


def test_step_current_switched_on_mid_run():
    """A current of 8 ω̄1 (720 N, 2000 N, 80 N m) for 8 ≤ t < 12 s on top of ω1."""
    current = Constant(8.0 * OMEGA1_BAR)
    step = FromCallable(lambda t, x: current(t, x) if 8.0 <= t < 12.0 else np.zeros(3), bound=np.zeros(3))
    run = closed_loop(scenarios.paper_w1(), Sum(Omega1(), step), 18.0)
    during = report("current 8 x omega1_bar, 8-12 s", run, 8.0, 12.0)
    before = run["t"] < 8.0
    assert np.max(run["tube_violation"][before & (run["t"] >= 2.0)]) <= TOL
    assert np.max(run["max_slack"][during]) > 1e-3  # the slacks take what is infeasible
    assert np.max(run["tube_violation"][during]) > 0.1  # and the record says so
    assert back_in_tube_after(run, 12.0) <= 4.0  # measured 2.7 s
    assert np.max(run["max_slack"][run["t"] >= 16.0]) < 1e-6


def test_vehicle_kicked_two_metres_off_the_path():
    run = closed_loop(scenarios.paper_w1(), Omega1(), 10.0, kick_at=5.0)
    at = np.isclose(run["t"], 5.0)
    report("kicked 2 m at 5 s", run, 5.0, 5.0)
    assert run["tube_violation"][at][0] > 1.0  # 2 m off, tube ≈ 0.6
    assert run["max_slack"][at][0] > 0.1
    assert np.max(run["tube_violation"][run["t"] < 5.0][20:]) <= TOL
    assert back_in_tube_after(run, 5.0) <= 4.0  # measured 3.0 s (2.0 s for a kick at 10 s)
    assert np.max(run["max_slack"][run["t"] >= 8.0]) < 1e-6


def test_omega2_four_times_for_four_seconds():
    w2 = Omega2()
    burst = FromCallable(lambda t, x: (4.0 if 8.0 <= t < 12.0 else 1.0) * w2(t, x), bound=w2.bound)
    run = closed_loop(scenarios.paper_w2(), burst, 16.0)
    during = report("omega2 x 4, 8-12 s", run, 8.0, 12.0)
    assert np.max(run["max_slack"][during]) > 1e-3
    assert np.max(run["tube_violation"][during]) > 0.1
    assert back_in_tube_after(run, 12.0) <= 3.0  # measured: already back at 9.5 s
