"""Long runs: the decaying nominal never drags the iterates into subnormal numbers.

The nominal system is undisturbed and its MPC drives it to the origin, so on a long run
the nominal state and Problem 1's plan decay geometrically; subnormal floats (below
2.2e-308) make every arithmetic operation on them slow, and a 100 000-step soak's median
step doubled once they appeared (bench/README.md, ``bench soak``). The stored iterates
and the nominal state are flushed to zero below :data:`sqp_tube.kernels.tiny.TINY`.
"""

from __future__ import annotations

import numpy as np
import pytest

from sqp_tube import TubeMPC
from sqp_tube.kernels.tiny import TINY, flush_tiny
from sqp_tube.plant import Plant
from sqp_tube.scenarios import paper_w1

SMALLEST_NORMAL = np.finfo(float).tiny


def _subnormal(a) -> int:
    a = np.asarray(a)
    return int(np.sum((a != 0.0) & (np.abs(a) < SMALLEST_NORMAL)))


def test_flush_tiny_zeroes_only_what_is_below_the_threshold():
    a = np.array([1e-320, -1e-200, TINY, -2 * TINY, 0.0, 1.0, -5e-324, 1e-101])
    assert flush_tiny(a, TINY) == 4
    assert a.tolist() == [0.0, 0.0, TINY, -2 * TINY, 0.0, 1.0, 0.0, 0.0]


@pytest.mark.parametrize("backend,mode", [("osqp", "linearized"), ("clarabel", "soc")])
def test_a_run_at_the_origin_keeps_no_subnormal_iterate(backend, mode):
    """Undisturbed, from an initial error of 1e-300: the state a long run decays to. Every
    stored iterate and the nominal state stay free of subnormal numbers."""
    sc = paper_w1().replace(initial_error=np.full(6, 1e-300), disturbance=None)
    ctrl = TubeMPC(sc.path, config=sc.controller_config().replace(norm_mode=mode), backend=backend)
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    for k in range(20):
        t = k * sc.dt
        tau = ctrl.step(t, x)
        assert np.all(np.isfinite(tau))
        for arr in (ctrl.nominal_state, ctrl.p1.z, ctrl.p1.y, ctrl.p2.z, ctrl.p2.y):
            assert arr is None or _subnormal(arr) == 0
        x = plant.step(x, tau, t, sc.dt)
