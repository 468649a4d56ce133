"""StepCPU: one entry per step, the longer of a split step's calls, nested calls once."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sqp_tube.benchmarks.common import StepCPU


def _spin(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


class _Spinner:
    """A controller whose calls burn known wall (and CPU) time: ``step()`` calls
    ``feedback()`` as :class:`sqp_tube.control_base.ControllerBase` does."""

    def __init__(self, feedback_s: float, prepare_s: float) -> None:
        self.feedback_s, self.prepare_s = feedback_s, prepare_s
        self.calls: list[str] = []

    def step(self, t, x):
        self.calls.append("step")
        return self.feedback(t, x)

    def feedback(self, t, x):
        self.calls.append("feedback")
        _spin(self.feedback_s)
        return np.zeros(3)

    def prepare(self, t=None):
        self.calls.append("prepare")
        _spin(self.prepare_s)


def test_step_calls_feedback_inside_and_counts_once():
    ctrl = _Spinner(0.002, 0.0)
    cpu = StepCPU(ctrl, 5)
    for k in range(4):
        ctrl.step(0.1 * k, np.zeros(6))
    assert ctrl.calls == ["step", "feedback"] * 4  # (the wrapped calls still run, once each)
    assert cpu.count == 4
    # each entry is the step's 2 ms of spinning (CPU: at most its wall time, and most of it)
    assert np.all(cpu.cpu_s[:4] <= 0.002 + 0.002)
    assert np.all(cpu.cpu_s[:4] >= 0.001)
    assert np.all(cpu.cpu_s[4:] == 0.0)


@pytest.mark.parametrize(("feedback_s", "prepare_s"), [(0.001, 0.006), (0.006, 0.001)])
def test_a_split_step_takes_its_longer_call(feedback_s, prepare_s):
    ctrl = _Spinner(feedback_s, prepare_s)
    cpu = StepCPU(ctrl, 10)
    n = 4
    for k in range(n):  # (as simulate(split=True): feedback, then the next instant's prepare)
        ctrl.feedback(0.1 * k, np.zeros(6))
        if k + 1 < n:
            ctrl.prepare(0.1 * (k + 1))
    assert cpu.count == n
    longer = max(feedback_s, prepare_s)
    # step 0 was not prepared by a prepare() call: its feedback call alone
    assert cpu.cpu_s[0] <= feedback_s + 0.002
    # steps 1 … n−1: the longer of their prepare() and feedback() calls (6 ms of spinning:
    # at least 3 ms of CPU even on a busy machine, where the shorter call has 1 ms)
    assert np.all(cpu.cpu_s[1:n] >= 0.5 * longer)
    assert np.all(cpu.cpu_s[1:n] <= longer + 0.002)


def test_steps_beyond_the_arrays_are_not_recorded():
    ctrl = _Spinner(0.0, 0.0)
    cpu = StepCPU(ctrl, 2)
    for k in range(5):
        ctrl.step(0.1 * k, np.zeros(6))
    assert cpu.count == 2
    assert cpu.cpu_s.shape == (2,)
