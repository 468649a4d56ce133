"""Reliability, property test (issue 7, item 4): over random initial errors, paths and
bounded disturbances, the thrust is finite and within the actuator limits at every step.

Paths the thrust limits cannot follow are rejected by ``TubeMPC`` at construction (the
feed-forward check), and those draws are discarded. The share of runs with full tube
containment is printed (run with ``-s``), not asserted: it is a tuning outcome.
Longer runs: ``bench/reliability.py --section random``.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from sqp_tube import paths
from sqp_tube.config import TubeMPCConfig
from sqp_tube.controller import TubeMPC
from sqp_tube.disturbances import BoundedRandom
from sqp_tube.model import vehicle_state
from sqp_tube.plant import Plant

OMEGA1_BAR = np.array([90.0, 250.0, 10.0])
STEPS = 30  # 3 s at δ = 0.1 s

sinusoids = st.builds(
    paths.Sinusoid,
    amplitude=st.floats(0.0, 2.0),
    frequency=st.floats(0.2, 1.5),
    speed=st.floats(0.5, 1.5),
)
circles = st.builds(
    paths.Circle,
    radius=st.floats(2.0, 30.0),
    speed=st.floats(0.5, 1.5) | st.floats(-1.5, -0.5),
)
initial_errors = st.tuples(
    st.floats(-1.0, 1.0),  # x_e (m)
    st.floats(-1.0, 1.0),  # y_e (m)
    st.floats(-0.5, 0.5),  # ψ_e (rad)
    st.floats(-0.5, 0.5),  # u_e (m/s)
    st.floats(-0.5, 0.5),  # v_e (m/s)
    st.floats(-0.5, 0.5),  # r_e (rad/s)
).map(np.array)
disturbances = st.builds(
    lambda scale, seed: BoundedRandom(scale * OMEGA1_BAR, seed=seed),
    scale=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**31 - 1),
)


def test_thrust_within_limits_for_random_paths_errors_and_disturbances():
    outcomes: list[bool] = []
    rejected: list[str] = []
    cfg = TubeMPCConfig(omega_bar=OMEGA1_BAR)

    @settings(
        max_examples=25,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    )
    @given(path=sinusoids | circles, err0=initial_errors, disturbance=disturbances)
    def run(path, err0, disturbance):
        try:
            ctrl = TubeMPC(path, config=cfg)
        except ValueError as exc:  # limits that cannot hold the path's feed-forward thrust
            assert "feed-forward" in str(exc)
            rejected.append(type(path).__name__)
            assume(False)
        plant = Plant(ctrl.params, disturbance, substeps=10)
        x = vehicle_state(err0, path.reference(0.0))
        inside = True
        for k in range(STEPS):
            t = 0.1 * k
            tau = ctrl.step(t, x)
            assert np.all(np.isfinite(tau)), (k, tau)
            assert np.all(tau <= ctrl.params.tau_max) and np.all(tau >= ctrl.params.tau_min), (k, tau)
            inside &= bool(ctrl.last.tube_violation <= 1e-9)
            x = plant.step(x, tau, t, 0.1)
        outcomes.append(inside)

    run()
    share = float(np.mean(outcomes))
    print(
        f"\nfull tube containment in {sum(outcomes)}/{len(outcomes)} random runs ({share:.0%}); "
        f"{len(rejected)} paths rejected at construction"
    )
    assert len(outcomes) >= 20  # the discarded draws are few
