"""The package's numba kernels compiled once, before a parallel run's workers start.

With ``-n 2`` (pytest-xdist) two worker processes would otherwise compile the same kernels at
the same time on a fresh clone and write the same on-disk cache entries concurrently, which
numba does not guard against (numba issues #4807 and #10128). ``tests/conftest.py`` calls
:func:`compile_kernels` in the controlling process; the workers then load the kernels from
the cache. On a machine whose cache is already filled this takes about a second.
"""

from __future__ import annotations

import warnings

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


def compile_kernels(steps: int = 3) -> None:
    """Build the tube MPC in each of :data:`TUBE_CONFIGS` and every comparison controller, and
    run ``steps`` steps of paper-w1 with each (warnings ignored: only the compilation counts)."""
    sc = paper_w1()
    x = sc.initial_state()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for backend, changes in TUBE_CONFIGS:
            ctrl = CONTROLLERS["tube"](sc.path, AUVParams(), sc.controller_config().replace(**changes), backend)
            for k in range(steps):
                ctrl.step(k * sc.dt, x)
        for name in CONTROLLERS:
            if name != "tube":
                ctrl = CONTROLLERS[name](sc.path, AUVParams(), sc.controller_config(), "osqp")
                for k in range(steps):
                    ctrl.step(k * sc.dt, x)
