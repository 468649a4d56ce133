"""Reliability, configuration (issue 7, item 6): an inconsistent configuration is rejected
at construction with a message that names the field — every field of TubeMPCConfig has
a case here (a new field without one fails ``test_every_field_has_a_validation_case``),
plus the checks across fields and against the path (feed-forward thrust) in TubeMPC.

Known gaps are marked ``xfail(strict=True)``: they pass once config.py rejects them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sqp_tube import AUVParams, paths
from sqp_tube.config import TubeMPCConfig
from sqp_tube.controller import TubeMPC

NAN, INF = float("nan"), float("inf")
I6, I3 = np.eye(6), np.eye(3)
NONSYM6 = np.eye(6) + np.triu(np.ones((6, 6)), 1)

#: field -> bad values; each must raise a ValueError naming the field.
BAD_VALUES: dict[str, list] = {
    "dt": [0.0, -0.1, NAN, INF],
    "n1": [0, -1, 2.5, True, "7"],
    "n2": [0, -3, 1.5],
    "Q": [-I6, np.zeros((6, 6)), np.eye(5), np.full((6, 6), NAN), NONSYM6],
    "R": [-I3, np.eye(2), I3 + np.triu(np.ones((3, 3)), 1)],
    "terminal_weight": [-I6, I3, NONSYM6],
    "local_gain": [np.zeros((6, 3)), np.full((3, 6), INF)],
    "Q2": [np.zeros((6, 6)), -I6, NONSYM6],
    "R2": [-I3, np.eye(4)],
    "P_tube": [np.diag([0.8, 0.0]), -np.eye(2), np.eye(3)],
    "Qbar": [np.zeros((6, 6)), np.eye(5), NONSYM6],
    "sigma": [0.0, -1.0, NAN, INF],
    "varsigma": [0.0, -5.0, NAN],
    "alpha": [0.0, -0.5, 1.5, NAN, INF],
    "L_x": [-1.0, NAN, INF],
    "L_omega": [-1e-3, NAN, "large"],
    "tightening_kind": ["tube", None],
    "contraction_rate": [0.0, 1.0, NAN, "fast"],
    "contraction_step": [-0.1, NAN, "big"],
    "design_radius": [0.0, -1.0, NAN, "wide"],
    "omega_bar": [[-1.0, 0.0, 0.0], [1.0, 2.0], [NAN, 0.0, 0.0], [[90.0, 250.0, 10.0]]],
    "S_max": [0.0, -1.0, NAN, INF],
    "gamma_max": [0.0, -0.1, NAN],
    "c": [0.0, -1.0, NAN],
    "initial_tube_size": [-0.1, 3.0, NAN, "large"],
    "prediction_hold": ["state", None],
    "rk4_substeps": [0, 1.5],
    "slack_l1": [0.0, -1.0, NAN, INF],
    "slack_l2": [-1.0, NAN],
    "norm_mode": ["exact", None],
    "sqp_iterations": [0, 1.5],
    "sqp_tol": [-1.0, NAN],
    "cold_start_iterations": [0, -1],
    "nominal_reiterate_tol": [-1e-6, NAN, INF],
    "qp_eps_abs": [0.0, -1e-5, NAN],
    "qp_eps_rel": [-1e-5, NAN],
    "qp_max_iter": [0, 10.5],
    "qp_time_limit": [0.0, -1.0, NAN, INF],
    "step_budget": [0.0, -1e-3, NAN, INF],
    "cold_start_converge_iterations": [0, -1, 2.5, True],
    "p1_rescue": ["yes", 1, None],
    "qp_options": [None, 3, "verbose"],
    "on_bad_measurement": ["ignore", None],
    "history_size": [0, -5, 2.0],
    "degraded_after": [0, -1, 2.5, True],
    "hold_limit_s": [0.0, -1.0, float("inf"), "1"],
    "on_time_gap": ["skip", None],
    "cold_start": ["converged", None, 1],
    "p2_qp_start": ["previous", None, 1],
    "p2_rescue": ["yes", 1, None],
    "cut_short_tol": [-1e-3, NAN, INF],
    "initialize_lookahead": [-1, 2.5, True, "20", None],
    "p1_lq_solve": ["yes", 1, None],
    "p2_lq_solve": ["yes", 1, None],
}

#: (field, value) that config.py does not reject, or rejects without naming the field.
KNOWN_GAPS: dict = {}

#: Values of the wrong type: a TypeError or ValueError naming the field.
WRONG_TYPES = [
    ("dt", "0.1"),
    ("dt", True),
    ("dt", None),
    ("sigma", "0.3"),
    ("sigma", None),
    ("alpha", "0.9"),
    ("alpha", True),
    ("L_x", None),
    ("Q", "identity"),
    ("omega_bar", "large"),
    ("initial_tube_size", None),
    ("qp_time_limit", "1"),
    ("nominal_reiterate_tol", "1e-6"),
    ("cut_short_tol", None),
    ("cut_short_tol", True),
    ("qp_eps_abs", None),
]
WRONG_TYPE_GAPS: dict = {
}


def _cases(table, gaps):
    out = []
    for name, values in table:
        for v in values:
            marks = ()
            if (name, _key(v)) in gaps:
                marks = pytest.mark.xfail(strict=True, reason=gaps[(name, _key(v))])
            out.append(pytest.param(name, v, marks=marks, id=f"{name}={v!r}"[:60]))
    return out


def _key(v):
    return v if isinstance(v, str | type(None) | int | float) else id(v)


def _named(exc: BaseException, name: str) -> bool:
    msg = str(exc)
    return f"TubeMPCConfig.{name}" in msg or (name in ("n1", "n2") and "N2" in msg)


def test_every_field_has_a_validation_case():
    names = [f.name for f in dataclasses.fields(TubeMPCConfig)]
    missing = [n for n in names if n not in BAD_VALUES]
    assert not missing, f"TubeMPCConfig fields without a validation case: {missing}"
    assert not [n for n in BAD_VALUES if n not in names], "cases for fields that no longer exist"


@pytest.mark.parametrize("name, value", _cases(BAD_VALUES.items(), KNOWN_GAPS))
def test_bad_value_is_rejected_naming_the_field(name, value):
    with pytest.raises(ValueError) as info:
        TubeMPCConfig(**{name: value})
    assert _named(info.value, name), str(info.value)


@pytest.mark.parametrize("name, value", _cases([(n, [v]) for n, v in WRONG_TYPES], WRONG_TYPE_GAPS))
def test_wrong_type_is_rejected_naming_the_field(name, value):
    with pytest.raises((TypeError, ValueError)) as info:
        TubeMPCConfig(**{name: value})
    assert _named(info.value, name), str(info.value)


@pytest.mark.parametrize(
    "changes, names",
    [
        ({"n1": 5, "n2": 6}, ("N2", "N1")),
        ({"sigma": 0.5, "varsigma": 0.5}, ("sigma", "varsigma")),
        ({"sigma": 2.0, "varsigma": 1.0}, ("sigma", "varsigma")),
        ({"initial_tube_size": 1.0, "S_max": 0.5}, ("initial_tube_size", "S_max")),
    ],
)
def test_inconsistent_fields_are_rejected_naming_both(changes, names):
    with pytest.raises(ValueError) as info:
        TubeMPCConfig(**changes)
    assert all(n in str(info.value) for n in names), str(info.value)


def test_replace_validates_too():
    with pytest.raises(ValueError, match=r"TubeMPCConfig\.alpha"):
        TubeMPCConfig().replace(alpha=0.0)
    with pytest.raises(TypeError):
        TubeMPCConfig().replace(no_such_field=1.0)


def test_matrices_are_copied_and_frozen():
    Q = np.eye(6)
    cfg = TubeMPCConfig(Q=Q)
    Q[0, 0] = -1.0
    assert cfg.Q[0, 0] == 1.0
    with pytest.raises(ValueError):
        cfg.Q[0, 0] = 2.0


def test_limits_that_cannot_hold_the_feed_forward_depend_on_alpha():
    """A line at 2 m/s needs F_u = X_u u + D_u u² ≈ 1019 N: inside 0.95 × 2000 N, outside 0.5 × 2000 N."""
    line = paths.Line(speed=2.0)
    TubeMPC(line, config=TubeMPCConfig(alpha=0.95))
    with pytest.raises(ValueError, match=r"feed-forward.*F0\[u\] = 10[12]\d\.\d.*alpha = 0\.5"):
        TubeMPC(line, config=TubeMPCConfig(alpha=0.5))


@pytest.mark.parametrize(
    "path, axis",
    [
        (paths.Circle(radius=1.0, speed=2.6), "v"),  # M_x u r ≈ 1917 N > 0.95 × 2000 N
        (paths.Circle(radius=0.3, speed=1.1), "r"),  # yaw drag (N_r + D_r r) r ≈ 1047 N m > 950
        (paths.Line(speed=3.0), "u"),  # surge drag (X_u + D_u u) u ≈ 2252 N
    ],
)
def test_paths_the_thrust_limits_cannot_follow_are_rejected(path, axis):
    with pytest.raises(ValueError, match=rf"feed-forward thrust: F0\[{axis}\]"):
        TubeMPC(path)


def test_vehicle_limits_below_the_feed_forward_are_rejected():
    with pytest.raises(ValueError, match=r"F0\[r\]"):
        TubeMPC(paths.Circle(radius=5.0), AUVParams(f_r_max=0.1, f_r_min=-0.1))


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        ({"path": "sinusoid"}, TypeError, "path"),
        ({"params": {"m_x": 1.0}}, TypeError, "params"),
        ({"config": {"dt": 0.1}}, TypeError, "config"),
        ({"backend": ["clarabel"]}, ValueError, "backend"),
        ({"backend": "osqp", "config": TubeMPCConfig(norm_mode="soc")}, ValueError, "second-order cones"),
    ],
)
def test_tube_mpc_rejects_bad_arguments(kwargs, exc, match):
    args = {"path": paths.Sinusoid()} | kwargs
    with pytest.raises(exc, match=match):
        TubeMPC(**args)
