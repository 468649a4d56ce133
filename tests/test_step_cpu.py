"""StepCPU: one entry per step, the longer of a split step's calls, nested calls once.

The calls run on a fake clock (wall and CPU time advanced by the calls themselves), so the
entries are exact whatever the machine does meanwhile."""

from __future__ import annotations

import types

import numpy as np
import pytest

from sqp_tube.benchmarks import common
from sqp_tube.benchmarks.common import StepCPU


class _Clock:
    """Wall and CPU time (ns) that move only when a call spends them."""

    def __init__(self) -> None:
        self.wall = self.cpu = 0

    def spend(self, wall_s: float, cpu_s: float) -> None:
        self.wall += round(wall_s * 1e9)
        self.cpu += round(cpu_s * 1e9)


@pytest.fixture
def clock(monkeypatch):
    clk = _Clock()
    fake = types.SimpleNamespace(perf_counter_ns=lambda: clk.wall, thread_time_ns=lambda: clk.cpu)
    monkeypatch.setattr(common, "time", fake)
    return clk


class _Controller:
    """Calls that spend given (wall, CPU) times; ``step()`` calls ``feedback()`` as
    :class:`sqp_tube.control_base.ControllerBase` does."""

    def __init__(self, clk: _Clock, feedback: tuple[float, float], prepare: tuple[float, float] = (0.0, 0.0)):
        self.clk, self.feedback_cost, self.prepare_cost = clk, feedback, prepare
        self.calls: list[str] = []

    def step(self, t, x):
        self.calls.append("step")
        self.clk.spend(1e-5, 1e-5)  # (its own work around the feedback call)
        return self.feedback(t, x)

    def feedback(self, t, x):
        self.calls.append("feedback")
        self.clk.spend(*self.feedback_cost)
        return np.zeros(3)

    def prepare(self, t=None):
        self.calls.append("prepare")
        self.clk.spend(*self.prepare_cost)


def test_step_calls_feedback_inside_and_counts_once(clock):
    ctrl = _Controller(clock, feedback=(0.002, 0.0015))
    cpu = StepCPU(ctrl, 5)
    for k in range(4):
        ctrl.step(0.1 * k, np.zeros(6))
    assert ctrl.calls == ["step", "feedback"] * 4  # (the wrapped calls still run, once each)
    assert cpu.count == 4
    np.testing.assert_allclose(cpu.cpu_s[:4], 0.0015 + 1e-5, rtol=0, atol=1e-12)  # (step() and its feedback)
    assert np.all(cpu.cpu_s[4:] == 0.0)


def test_a_split_step_takes_its_longer_call_by_wall_time(clock):
    # prepare(): 5 ms of wall time of which 1 ms running (preempted); feedback(): 3 ms running
    ctrl = _Controller(clock, feedback=(0.003, 0.003), prepare=(0.005, 0.001))
    cpu = StepCPU(ctrl, 10)
    n = 4
    for k in range(n):  # (as simulate(split=True): feedback, then the next instant's prepare)
        ctrl.feedback(0.1 * k, np.zeros(6))
        if k + 1 < n:
            ctrl.prepare(0.1 * (k + 1))
    assert cpu.count == n
    assert cpu.cpu_s[0] == pytest.approx(0.003, abs=1e-12)  # (step 0: no prepare() call before it)
    # steps 1 … n−1: the prepare() call that prepared them was the longer one (wall time)
    np.testing.assert_allclose(cpu.cpu_s[1:n], 0.001, rtol=0, atol=1e-12)


def test_a_split_step_whose_feedback_call_is_longer(clock):
    ctrl = _Controller(clock, feedback=(0.004, 0.0035), prepare=(0.002, 0.002))
    cpu = StepCPU(ctrl, 10)
    for k in range(3):
        ctrl.feedback(0.1 * k, np.zeros(6))
        ctrl.prepare(0.1 * (k + 1))
    assert cpu.count == 3
    np.testing.assert_allclose(cpu.cpu_s[:3], 0.0035, rtol=0, atol=1e-12)


def test_steps_beyond_the_arrays_are_not_recorded(clock):
    ctrl = _Controller(clock, feedback=(0.001, 0.001))
    cpu = StepCPU(ctrl, 2)
    for k in range(5):
        ctrl.step(0.1 * k, np.zeros(6))
    assert cpu.count == 2
    assert cpu.cpu_s.shape == (2,)
