"""Your own loop and your own plant: the tube MPC's two real-time phases, then the data.

The plant here is a few lines of RK4 on the vehicle model with a steady current
and a thrust lag — stand-ins for your simulator or vehicle. ``prepare()`` runs
before the measurement arrives (all of Problem 1), ``feedback()`` maps the
measurement to thrust (one QP); ``ctrl.history`` keeps every step.
"""

import numpy as np

from sqp_tube import TubeMPC, TubeMPCConfig, model, paths

DT = 0.1
STEPS = 100
CURRENT = np.array([60.0, -40.0, 5.0])  # N, N, N m: what the vehicle feels, unknown to the MPC


def my_plant(x, tau, dt, lag=0.05, substeps=10):
    """RK4 of the vehicle model under CURRENT; the thrust reaches the hull with a first-order lag."""
    h = dt / substeps
    f = lambda x, u: model.vehicle_rhs(x, u, CURRENT)  # noqa: E731
    u = my_plant.applied
    for _ in range(substeps):
        u = u + (h / lag) * (tau - u) if lag > 0 else tau
        k1 = f(x, u)
        k2 = f(x + 0.5 * h * k1, u)
        k3 = f(x + 0.5 * h * k2, u)
        k4 = f(x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    my_plant.applied = u
    return x


my_plant.applied = np.zeros(3)

path = paths.Sinusoid()
# declare a bound on the disturbance the tube must absorb (N, N, N m)
ctrl = TubeMPC(path, config=TubeMPCConfig(dt=DT, omega_bar=np.array([100.0, 100.0, 10.0])))
x = model.vehicle_state(np.array([0.8, -0.8, 0.0, 0.0, 0.0, 0.0]), path.reference(0.0))
for k in range(STEPS):
    t = k * DT
    if k:
        ctrl.prepare(t)  # before the measurement: Problem 1 and Problem 2's data
    tau = ctrl.feedback(t, x)  # measurement -> thrust
    x = my_plant(x, tau, DT)

df = ctrl.history.to_pandas()
late = df[df.t >= 2.0]
print(f"{len(df)} steps; RMS after 2 s: x_e {np.sqrt(np.mean(late.x_e**2)):.3f} m, "
      f"y_e {np.sqrt(np.mean(late.y_e**2)):.3f} m; feedback median {1e3 * df.feedback_s.median():.2f} ms")
print(df[["t", "x_e", "y_e", "psi_e", "tau_u", "tau_v", "tau_r", "tube_size", "p2_status"]].tail(3).to_string())

try:
    from sqp_tube import plotting
except ImportError:  # matplotlib not installed
    pass
else:
    print("figure:", plotting.plot_path(ctrl.history, "own_loop_xy.png", reference=path))
