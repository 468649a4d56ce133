"""Comparing QP back-ends on the same problem: tracking and step time per back-end.

Every back-end solves the same QPs (the structure is fixed once); the tracking
agrees to the solvers' tolerances while their speed differs. Clarabel takes the
norm constraints as exact cones (``norm_mode="auto"``), the others their cut.
"""

import solvers
from sqp_tube import TubeMPC, simulate
from sqp_tube.scenarios import paper_w2

scenario = paper_w2().replace(duration=6.0)
wanted = ["clarabel", "osqp", "qpsolvers:daqp", "qpsolvers:proxqp"]
rows = {}
for name in [b for b in wanted if b in solvers.available()]:
    ctrl = TubeMPC(scenario.path, config=scenario.controller_config(), backend=name)
    result = simulate(ctrl, scenario)
    m = result.metrics()
    rms = m["rms_x_e_after_2s"] + m["rms_y_e_after_2s"] + m["rms_psi_e_after_2s"]
    step_ms = 1e3 * result.to_pandas().total_s.iloc[1:].median()
    rows[ctrl.backend_name] = (rms, step_ms, result.fallbacks)

print(f"{'back-end':<22} {'RMS x_e+y_e+psi_e after 2 s':>28} {'median step (ms)':>17} {'fallbacks':>10}")
for name, (rms, step_ms, fallbacks) in rows.items():
    print(f"{name:<22} {rms:>28.4f} {step_ms:>17.2f} {fallbacks:>10d}")
