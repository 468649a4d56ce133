"""The package's numba kernels compiled once, before a parallel run's workers start.

With ``-n 2`` (pytest-xdist) two worker processes would otherwise compile the same kernels at
the same time on a fresh clone and write the same on-disk cache entries concurrently, which
numba does not guard against (numba issues #4807 and #10128). ``tests/conftest.py`` calls
:func:`compile_kernels` in the controlling process; the workers then load the kernels from
the cache. On a machine whose cache is already filled this takes about a second. It covers the
controllers' steps and the public model functions: after it, a parallel run of the suite added
no entry to a fresh cache (checked by listing numba's index files before and after).
"""

from __future__ import annotations

import numpy as np

from helpers.closed_loop import run_steps
from sqp_tube import model
from sqp_tube.params import AUVParams
from sqp_tube.registry import CONTROLLERS
from sqp_tube.scenarios import paper_w1

#: The configurations whose steps use distinct kernels (and argument types): both norm modes on
#: their back-ends, both prediction holds, a step budget.
TUBE_CONFIGS = (
    ("osqp", {"norm_mode": "linearized"}),
    ("osqp", {"norm_mode": "linearized", "prediction_hold": "thrust"}),
    ("clarabel", {"norm_mode": "soc"}),
    ("clarabel", {"norm_mode": "soc", "prediction_hold": "thrust"}),
    ("osqp", {"norm_mode": "linearized", "step_budget": 0.02}),
)


def _model_functions(sc) -> None:
    """The public model functions (their own row kernels), for one instant and for several."""
    for t in (0.0, np.array([0.0, 0.1, 0.2])):
        ref = sc.path.reference(t)
        Z = np.broadcast_to(sc.initial_error, np.shape(t) + (6,))
        V = np.zeros(np.shape(t) + (3,))
        x = model.vehicle_state(Z, ref)
        model.error_state(x, ref)
        model.error_rhs(Z, V, ref)
        model.error_jacobians(Z, ref)
        model.thrust_offset(Z, ref)
        model.thrust(Z, V, ref)
        model.thrust_offset_jacobian(Z, ref)


def compile_kernels(steps: int = 3) -> None:
    """Build the tube MPC in each of :data:`TUBE_CONFIGS` and every comparison controller, and
    run ``steps`` closed-loop steps of paper-w1 with each (warnings ignored: only the
    compilation counts); then the public model functions."""
    sc = paper_w1()
    for backend, changes in TUBE_CONFIGS:
        ctrl = CONTROLLERS["tube"](sc.path, AUVParams(), sc.controller_config().replace(**changes), backend)
        run_steps(ctrl, sc, steps, quiet=True)
    for name in CONTROLLERS:
        if name != "tube":
            run_steps(CONTROLLERS[name](sc.path, AUVParams(), sc.controller_config(), "osqp"), sc, steps, quiet=True)
    _model_functions(sc)
