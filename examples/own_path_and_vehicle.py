"""Your own path (the position alone) and your own vehicle, in the library's simulation.

``paths.FromFunction`` takes ``p(t)`` and differentiates it (three derivatives:
the reference speed, yaw rate and its rate); ``AUVParams`` takes your vehicle's
masses, damping and thrust limits; a ``Scenario`` puts them together with a
disturbance and an initial error.
"""

import numpy as np

from sqp_tube import AUVParams, TubeMPC, paths, simulate
from sqp_tube.disturbances import Constant
from sqp_tube.scenarios import Scenario

# a figure eight, 12 m by 6 m, one lap in about 60 s
figure_eight = paths.FromFunction(
    lambda t: np.array([6.0 * np.sin(0.1 * t), 3.0 * np.sin(0.2 * t)]), name="figure-eight"
)
# a lighter vehicle with smaller thrusters than the paper's Falcon
vehicle = AUVParams(m_x=200.0, m_y=420.0, m_psi=22.0, f_u_max=1500.0, f_v_max=1500.0, f_r_max=700.0)

scenario = Scenario(
    name="eight",
    path=figure_eight,
    disturbance=Constant([40.0, 40.0, 4.0]),
    initial_error=np.array([0.5, -0.5, 0.1, 0.0, 0.0, 0.0]),
    duration=10.0,
)
ctrl = TubeMPC(figure_eight, vehicle, scenario.controller_config())
result = simulate(ctrl, scenario)
m = result.metrics()
print(f"derivatives by {figure_eight.method}; RMS after 2 s: x_e {m['rms_x_e_after_2s']:.3f} m, "
      f"y_e {m['rms_y_e_after_2s']:.3f} m, psi_e {m['rms_psi_e_after_2s']:.3f} rad; "
      f"tube containment {100 * m['tube_containment_share']:.0f} %")
frame = result.to_pandas()
print(frame[["t", "x", "y", "x_e", "y_e", "tau_u", "tau_v", "tau_r"]].tail(3).to_string())
