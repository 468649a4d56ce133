"""Shared finite-difference helpers and hypothesis strategies for the Jacobian tests
(``test_model_jacobians``, ``test_thrust_hold``)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st

from sqp_tube.params import AUVParams
from sqp_tube.paths import Circle, Lemniscate, Sinusoid

__all__ = [
    "H", "P", "PATHS", "TOL", "angle", "central_difference", "error_point", "inputs", "many", "paths",
    "position", "scaled_error", "times", "vehicle_point", "velocity",
]  # fmt: skip

P = AUVParams()
H = 1e-5  # difference step (rounding ~ eps |f| / H stays ≤ 1e-7 for |f| ≲ 5e3)
TOL = 1e-6

#: Reference paths (module level, so heading tables are built once).
PATHS = {
    "sinusoid": Sinusoid(),
    "circle": Circle(radius=3.0, speed=-1.2, center=(1.0, -2.0), phase=0.4),
    "lemniscate": Lemniscate(size=6.0, frequency=0.2),
}

_fin = dict(allow_nan=False, allow_infinity=False)
#: Velocities of both signs, tiny ones and exactly zero.
velocity = st.one_of(st.floats(-2.0, 2.0, **_fin), st.floats(-1e-6, 1e-6, **_fin), st.just(0.0))
#: Angles in (−π, π], weighted towards ±π and 0.
angle = st.one_of(
    st.floats(-math.pi, math.pi, **_fin),
    st.floats(math.pi - 1e-3, math.pi, **_fin),
    st.floats(-math.pi + 1e-9, -math.pi + 1e-3, **_fin),
    st.floats(-1e-6, 1e-6, **_fin),
)
position = st.floats(-5.0, 5.0, **_fin)
times = st.floats(0.0, 60.0, **_fin)
paths = st.sampled_from(sorted(PATHS))
inputs = st.lists(st.floats(-3.0, 3.0, **_fin), min_size=3, max_size=3).map(np.array)
many = settings(max_examples=200, deadline=None)


def central_difference(fun, z: np.ndarray, h: float = H) -> np.ndarray:
    """``∂fun/∂z`` by central differences; the last axis indexes ``z``."""
    cols = []
    for j in range(z.size):
        e = np.zeros_like(z)
        e[j] = h
        cols.append((np.asarray(fun(z + e)) - np.asarray(fun(z - e))) / (2.0 * h))
    return np.stack(cols, axis=-1)


def scaled_error(fd: np.ndarray, exact: np.ndarray) -> np.ndarray:
    return np.abs(fd - exact) / np.maximum(1.0, np.abs(exact))


@st.composite
def error_point(draw):
    """``(Z, ref)`` with the vehicle's own velocities ``ū, v̄, r̄`` drawn directly
    (so that they are often tiny or zero) and the error state built from them."""
    ref = PATHS[draw(paths)].reference(draw(times))
    psi_e = draw(angle)
    ub, vb, rb = draw(velocity), draw(velocity), draw(velocity)
    ce, se = math.cos(psi_e), math.sin(psi_e)
    Z = np.array(
        [
            draw(position),
            draw(position),
            psi_e,
            ub - ref.u_m * ce + ref.v_m * se,
            vb - ref.u_m * se - ref.v_m * ce,
            rb - ref.r_m,
        ]
    )
    return Z, ref


@st.composite
def vehicle_point(draw):
    psi = draw(st.one_of(angle, st.floats(-20.0, 20.0, **_fin)))
    x = np.array(
        [draw(position), draw(position), psi, draw(velocity), draw(velocity), draw(velocity)]
    )
    tau = np.array([draw(st.floats(-2000.0, 2000.0, **_fin)) for _ in range(3)])
    return x, tau
