"""The reference window: the values it hands out, when it evaluates the path, and paths
that cannot be evaluated over a whole chunk."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sqp_tube import TubeMPC, paths
from sqp_tube.benchmarks.common import StepCPU
from sqp_tube.scenarios import get
from sqp_tube.steptime import REFERENCE_CHUNK, HorizonReference, ReferenceWindow

DT, N = 0.1, 30


class CountingPath(paths.Sinusoid):
    """The paper's sinusoid, counting its evaluations; optionally undefined after ``t_end``."""

    precomputable = True

    def __init__(self, t_end: float | None = None) -> None:
        super().__init__()
        self.calls = 0
        self.t_end = t_end

    def reference(self, t):
        self.calls += 1
        if self.t_end is not None and np.max(t) > self.t_end:
            raise ValueError(f"path undefined after t = {self.t_end} s")
        return super().reference(t)


@pytest.mark.parametrize("k", [0, 1, 7, REFERENCE_CHUNK - 1, REFERENCE_CHUNK, REFERENCE_CHUNK + 3])
def test_window_values_equal_direct_evaluation(k):
    path = CountingPath()
    window = ReferenceWindow(path, DT, N)
    window.prefill(0.0)
    for j in range(k):  # the steps before, as a controller makes them
        window.at(j * DT)
    t = k * DT
    got = window.at(t).table
    want = HorizonReference.evaluate(paths.Sinusoid(), t, DT, N).table
    assert got.shape == want.shape == (9, 2 * N + 1)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_prefill_evaluates_once_for_a_whole_chunk():
    path = CountingPath()
    window = ReferenceWindow(path, DT, N)
    window.prefill(0.0)
    assert path.calls == 1
    for k in range(REFERENCE_CHUNK):
        window.at(k * DT)
    assert path.calls == 1  # every instant of the chunk from the one evaluation
    window.at(REFERENCE_CHUNK * DT)
    assert path.calls == 2  # the next chunk


def test_chunk_halves_where_the_path_ends():
    t_end = 20.0  # a path defined over 20 s: 1 000 instants + the horizon do not fit
    path = CountingPath(t_end=t_end)
    window = ReferenceWindow(path, DT, N)
    window.prefill(0.0)
    # halved until the chunk and its horizon lie inside [0, t_end]: then kept for its instants
    assert 0 < window._cur.count < REFERENCE_CHUNK
    assert (window._cur.count + N - 1) * DT <= t_end
    calls = path.calls
    for k in range(window._cur.count):
        np.testing.assert_allclose(
            window.at(k * DT).table, HorizonReference.evaluate(paths.Sinusoid(), k * DT, DT, N).table, atol=1e-12
        )
    assert path.calls == calls  # no evaluation per instant inside the chunk
    with pytest.raises(ValueError, match="undefined after"):  # past the end: the path's own error
        window.at(t_end)


def test_controller_first_step_does_not_evaluate_the_path():
    sc = get("paper-w1")
    path = CountingPath()
    ctrl = TubeMPC(path, config=sc.controller_config(), backend="osqp")
    calls = path.calls
    tau = ctrl.step(0.0, sc.initial_state())
    assert np.all(np.isfinite(tau))
    assert path.calls == calls  # the first chunk was evaluated at construction


def test_a_path_that_ends_is_not_asked_for_the_full_chunk_at_every_refill():
    path = CountingPath(t_end=20.0)
    window = ReferenceWindow(path, DT, N)
    window.prefill(0.0)
    first = window._cur.count
    calls = path.calls
    window.at(first * DT)  # the next refill asks only for what ends before the failed evaluations did
    assert path.calls - calls <= 3  # (against 6 from the full chunk down)
    assert (window._cur.count + N - 1) * DT <= 20.0 - first * DT + 1e-9


def test_the_next_chunk_evaluated_ahead_is_switched_to_without_evaluating_the_path():
    path = CountingPath()
    window = ReferenceWindow(path, DT, N, chunk=50, margin=10)
    window.prefill(0.0)
    assert [window.due(k * DT) for k in (0, 39, 40, 49, 50)] == [False, False, True, True, False]
    window.prefetch()
    assert path.calls == 2 and not window.due(45 * DT)  # evaluated once, then no longer due
    for k in range(101):  # across the switch at 50: no evaluation, the values of the path
        np.testing.assert_allclose(
            window.at(k * DT).table, HorizonReference.evaluate(paths.Sinusoid(), k * DT, DT, N).table, atol=1e-12
        )
    assert path.calls == 3  # the chunk from 100 was evaluated when asked (nothing prefetched it)
    assert window.covers(100 * DT) and not window.covers(0.0)


def _small_chunks(monkeypatch, chunk: int = 50) -> None:
    import sqp_tube.controller as controller

    monkeypatch.setattr(controller, "REFERENCE_CHUNK", chunk)


# (a 4 ms budget was cut short by a loaded machine's wall clock, 2 fallbacks in 120 steps beside a
# busy-loop: the prefetch's place is what is tested, so the budget is generous)
@pytest.mark.parametrize("budget", [None, 0.02])
def test_the_controller_evaluates_the_next_chunk_after_a_thrust(monkeypatch, budget):
    """With chunks of 50 instants (margin 25) over 120 steps: every evaluation of the path
    after the construction is a prefetch at the end of a step, outside the preparation, and
    its time is in the step's total."""
    _small_chunks(monkeypatch)
    from sqp_tube.simulation import simulate

    path = CountingPath()
    sc = get("paper-w1").replace(duration=12.0, path=path)
    ctrl = TubeMPC(path, config=sc.controller_config().replace(step_budget=budget), backend="osqp")
    refs = ctrl._refs
    cpu = StepCPU(ctrl, sc.n_steps)  # (the step's own CPU time: not the time the OS gave others)
    where, prefetch = [], refs.prefetch

    def watched_prefetch():
        where.append(ctrl._t_last)
        t0 = time.perf_counter()
        prefetch()
        spent.append(time.perf_counter() - t0)

    spent: list[float] = []
    refs.prefetch = watched_prefetch
    fills, fill = [], refs._fill
    refs._fill = lambda target, t: (fills.append(target is refs._next), fill(target, t))
    res = simulate(ctrl, sc, initialize=budget is not None)
    h = ctrl.history
    # 0-49 at construction, 50-99 ahead at construction, 100-149 ahead after a step's thrust
    assert fills == [True] and len(where) == 1  # the window evaluated the path in a prefetch only
    steps = [int(round(t / sc.dt)) for t in where]
    assert all((k + 1) % 50 >= 25 for k in steps)  # the next instant inside its chunk's last 25
    total = h.column("total_s")
    for k, s in zip(steps, spent, strict=True):
        assert total[k] >= s  # the prefetch's time is the step's
    assert res.fallbacks == 0
    if budget is not None:
        assert cpu.count == len(total) and np.all(cpu.cpu_s[1:] <= budget + 2e-4)


def test_a_first_estimate_too_high_for_any_step_is_replaced_by_the_refill_it_causes(monkeypatch):
    """Under a budget the prefetch waits for a step with the time left for it, judged by the
    longest prefetch measured. A first estimate (timed at construction) too high for any step
    would keep every chunk's evaluation in the steps: the refill a step then does itself is
    measured (the thread's CPU time) and replaces it, so that the next chunk is a prefetch
    again. Chunks of 50 instants, 180 steps, the estimate set to 1 s."""
    _small_chunks(monkeypatch)
    from sqp_tube.budget import RollingMax
    from sqp_tube.simulation import simulate

    path = CountingPath()
    sc = get("paper-w1").replace(duration=18.0, path=path)
    ctrl = TubeMPC(path, config=sc.controller_config().replace(step_budget=0.004), backend="osqp")
    ctrl._prefetch_s = RollingMax(1.0, provisional=True)  # (a construction that stalled)
    refs = ctrl._refs
    fills, fill = [], refs._fill

    def watched_fill(target, t):  # (the chunk's first instant, ahead or not, the last step done)
        fills.append((round(t / sc.dt), target is refs._next, round(ctrl._t_last / sc.dt)))
        fill(target, t)

    refs._fill = watched_fill
    simulate(ctrl, sc, initialize=True)
    # 0-49 and 50-99 at construction; 100-149 in step 100 (no step had 1.5 s left); then each
    # chunk ahead, after the thrust of a step whose next instant is among the last 25 of the
    # chunk before
    assert fills[0] == (100, False, 99)
    assert [(base, ahead) for base, ahead, _ in fills[1:]] == [(150, True), (200, True)]
    assert all(base - 26 <= done <= base - 2 for base, _, done in fills[1:])
    assert ctrl._prefetch_s.value() < 0.05  # (measured: a fraction of a millisecond)
    assert refs.refill_cpu_s is None  # (taken up by the controller)


def test_reset_evaluates_the_first_chunk_again(monkeypatch):
    _small_chunks(monkeypatch)
    sc = get("paper-w1")
    path = CountingPath()
    ctrl = TubeMPC(path, config=sc.controller_config(), backend="osqp")
    ctrl._refs.at(70 * DT)  # (a later chunk is current, as after a long run)
    ctrl.reset()
    calls = path.calls
    assert ctrl._refs.covers(0.0)
    ctrl.step(0.0, sc.initial_state())
    assert path.calls == calls
