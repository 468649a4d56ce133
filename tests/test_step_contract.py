"""One step contract: the tube MPC and every comparison controller reject the same bad
inputs with the same messages, hold the same way, and share one implementation."""

from __future__ import annotations

import numpy as np
import pytest

from sqp_tube import scenarios
from sqp_tube.baselines.base import BaselineController
from sqp_tube.control_base import ControllerBase
from sqp_tube.controller import TubeMPC
from sqp_tube.params import AUVParams
from sqp_tube.registry import CONTROLLERS

NAMES = ("tube", "mpc1", "mpc2", "lmpc", "mpc3")
X_GOOD = [0.0, 0.5, 0.0, 0.9, 0.0, 0.0]  # beside the sinusoid's start, moving along it

#: (label, t, x, the expected message) — the second step, after a good one at t = 0.
BAD_INPUTS = [
    ("string", 0.1, np.array(["0"] * 6), "x must hold real numbers, got dtype <U1"),
    ("bool", 0.1, np.ones(6, dtype=bool), "x must hold real numbers, got dtype bool"),
    ("complex", 0.1, np.zeros(6, dtype=complex), "x must hold real numbers, got dtype complex128"),
    ("nan", 0.1, [np.nan, 0.5, 0.0, 0.9, 0.0, 0.0], "x must be finite, got [nan 0.5 0.  0.9 0.  0. ]"),
    ("shape (5,)", 0.1, np.zeros(5), "x must have shape (6,) (or (..., 6)), got shape (5,)"),
    ("shape (2, 6)", 0.1, np.zeros((2, 6)), "x must have shape (6,), got (2, 6)"),
    ("time repeated", 0.0, X_GOOD, "t must increase from step to step: got t=0.0 after t=0.0"),
    ("time going back", -0.1, X_GOOD, "t must increase from step to step: got t=-0.1 after t=0.0"),
    ("time nan", float("nan"), X_GOOD, "t must be finite, got nan"),
    ("time str", "0.1", X_GOOD, "t must be a real number (s), got '0.1'"),
    ("time bool", True, X_GOOD, "t must be a real number (s), got True"),
]


def _controller(name: str, hold: bool = False):
    sc = scenarios.get("paper-w1")
    config = sc.controller_config().replace(on_bad_measurement="hold" if hold else "raise")
    ctrl = CONTROLLERS[name](sc.path, AUVParams(), config, "clarabel")
    tau0 = ctrl.step(0.0, X_GOOD)
    return ctrl, tau0


@pytest.fixture(scope="module")
def raising():
    return {name: _controller(name)[0] for name in NAMES}


@pytest.mark.parametrize("name", NAMES)
def test_every_controller_shares_the_one_implementation(name):
    ctrl = _controller(name)[0]
    assert isinstance(ctrl, ControllerBase)
    assert isinstance(ctrl, TubeMPC) or isinstance(ctrl, BaselineController)
    for method in ("_check_step", "_check_time", "_bad_step", "_hold", "_finish", "step"):
        assert getattr(type(ctrl), method) is getattr(ControllerBase, method), method


@pytest.mark.parametrize(("label", "t", "x", "message"), BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_bad_inputs_give_the_same_message_on_every_controller(raising, label, t, x, message):
    messages = {}
    for name, ctrl in raising.items():
        with pytest.raises(ValueError) as info:
            ctrl.step(t, x)
        messages[name] = str(info.value)
        assert ctrl.last.t == 0.0  # nothing recorded for the rejected step
    assert messages == dict.fromkeys(NAMES, message)


@pytest.mark.parametrize(("label", "t", "x", "message"), BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_hold_mode_holds_the_same_way_on_every_controller(label, t, x, message):
    for name in NAMES:
        ctrl, tau0 = _controller(name, hold=True)
        if label.startswith("time"):
            ctrl.prepare(t)  # a bad t does not raise in prepare either
        held = ctrl.step(t, x)
        np.testing.assert_array_equal(held, tau0)
        rec = ctrl.last
        assert rec.bad_measurement and rec.fallback, name
        assert rec.fallback_reason == f"bad measurement: {message}", name
        real_t = isinstance(t, float) and np.isfinite(t)
        np.testing.assert_equal(rec.t, t if real_t else np.nan)  # the time held, if it is a number
        assert len(ctrl.history) == 2


def test_reset_forgets_the_step_state_on_every_controller(raising):
    for name, ctrl in raising.items():
        ctrl.reset()
        assert ctrl.expected_time is None and len(ctrl.history) == 0, name
        ctrl.step(0.0, X_GOOD)  # t = 0 is accepted again
        assert ctrl.expected_time == pytest.approx(ctrl.config.dt), name
