"""The controller's step allocates nothing that stays, builds no sparse matrix and sets up
no back-end after construction (the hot-path contract)."""

from __future__ import annotations

import gc
import inspect
import tracemalloc

import numpy as np
import pytest
import scipy.sparse as sp

import solvers.base
import solvers.clarabel_
from sqp_tube import TubeMPC
from sqp_tube.plant import Plant
from sqp_tube.scenarios import paper_w1

CONSTRUCTORS = ("csc_matrix", "csr_matrix", "coo_matrix", "csc_array", "csr_array", "coo_array")
CASES = [("osqp", "linearized"), ("clarabel", "soc")]


def _loop(backend: str, mode: str, **changes):
    sc = paper_w1()
    # a history smaller than the run: its ring buffer is full before the measurement
    cfg = sc.controller_config().replace(norm_mode=mode, history_size=20, **changes)
    ctrl = TubeMPC(sc.path, config=cfg, backend=backend)
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()

    def run(k0: int, n: int) -> np.ndarray:
        nonlocal x
        for k in range(k0, k0 + n):
            t = k * sc.dt
            tau = ctrl.step(t, x)
            x = plant.step(x, tau, t, sc.dt)
        return x

    return ctrl, run


@pytest.mark.parametrize("backend,mode", CASES)
def test_no_memory_growth_over_100_steps(backend: str, mode: str):
    # No QP time limit here: Clarabel's back-end then never replaces its solver object
    # (it does every few thousand solves to reset Clarabel's accumulating timer, a
    # replacement that tracemalloc would count in the window where it happens).
    ctrl, run = _loop(backend, mode, qp_time_limit=None)
    run(0, 50)  # cold start, first code paths, ring buffer filled
    gc.collect()
    tracemalloc.start()
    run(50, 10)
    gc.collect()
    before = _traced_bytes()
    run(60, 100)
    gc.collect()
    after = _traced_bytes()
    tracemalloc.stop()
    assert ctrl.history.capacity == 20
    # nothing accumulates per step: < 4 kB over 100 steps. The smallest array kept per step
    # (a 6-vector, 160 B with its header) would add 16 kB.
    assert after - before < 4096, f"memory grew by {after - before} B over 100 steps"


def _binding_update_line() -> tuple[str, int]:
    """Where ``ClarabelBackend`` calls Clarabel's own ``update``: its Python binding keeps small
    objects (~55 B) of its own across those calls, a pool that fluctuates by up to ~100 of them
    between two instants and creeps up slowly (27 / 111 / 148 after 100 / 1 000 / 4 000 steps,
    measured), which a 100-step window saw as 1.4–5.6 kB from one run to the next."""
    lines, start = inspect.getsourcelines(solvers.clarabel_.ClarabelBackend._update)
    line = next(i for i, text in enumerate(lines) if "self._solver.update(" in text)
    return solvers.clarabel_.__file__, start + line


def _traced_bytes() -> int:
    """Traced memory held now, without what Clarabel's binding allocates in its update call."""
    path, line = _binding_update_line()
    snap = tracemalloc.take_snapshot().filter_traces([tracemalloc.Filter(False, path, lineno=line)])
    return sum(stat.size for stat in snap.statistics("filename"))


@pytest.mark.parametrize("backend,mode", CASES)
def test_no_sparse_matrix_and_no_setup_after_construction(backend: str, mode: str, monkeypatch):
    ctrl, run = _loop(backend, mode)
    calls = {"sparse": 0, "setup": 0}

    def counting(name, original):
        def wrapper(*args, **kwargs):
            calls[name] += 1
            return original(*args, **kwargs)

        return wrapper

    for name in CONSTRUCTORS:
        cls = getattr(sp, name)
        monkeypatch.setattr(cls, "__init__", counting("sparse", cls.__init__))
    monkeypatch.setattr(solvers.base.QPBackend, "setup", counting("setup", solvers.base.QPBackend.setup))
    run(0, 50)  # including the cold start: everything was built at construction
    monkeypatch.undo()
    assert calls == {"sparse": 0, "setup": 0}
    assert not ctrl.history.column("fallback").any()


_NO_COMPILES = r"""
import json, sys, warnings
import numba
import sqp_tube.kernels.lq as kl
import sqp_tube.kernels.model as km
import sqp_tube.kernels.rk4 as kr
import sqp_tube.kernels.rows as kw
import sqp_tube.kernels.step as ks
import sqp_tube.kernels.tiny as kt
from sqp_tube import TubeMPC
from sqp_tube.plant import Plant
from sqp_tube.scenarios import paper_w2

warnings.simplefilter("ignore")


def signatures():
    return {
        mod.__name__ + "." + name: len(obj.signatures)
        for mod in (kl, km, kr, kw, ks, kt)
        for name, obj in vars(mod).items()
        if isinstance(obj, numba.core.registry.CPUDispatcher)
    }


sc = paper_w2()
new = {}
for mode, backend, budget, initialize in json.loads(sys.argv[1]):
    cfg = sc.controller_config().replace(norm_mode=mode, step_budget=budget)
    ctrl = TubeMPC(sc.path, config=cfg, backend=backend)
    x = sc.initial_state()
    if initialize:  # the cold start before the loop: the steps after it have their own paths
        ctrl.initialize(0.0, x)
    elif budget is not None:  # the cold start across the first steps: its own code paths,
        ctrl._cold_solver.per_step = 2  # the line search of a step's second SQP iteration too
    before = signatures()
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    for k in range(15):
        tau = ctrl.step(k * sc.dt, x)
        x = plant.step(x, tau, k * sc.dt, sc.dt)
    after = signatures()
    added = {k: (before.get(k), v) for k, v in after.items() if before.get(k) != v}
    new[f"{mode}/{backend}/{budget}/{initialize}"] = added
print(json.dumps(new))
"""


def test_no_kernel_compiles_during_the_steps():
    """Every kernel a step calls is compiled (or loaded from the cache) at construction
    with the hot path's argument types: the steps add no signature to any dispatcher,
    the steps of a budgeted cold start and those after ``initialize()`` included. In a
    fresh interpreter, the budgeted controllers first: in this process earlier tests have
    loaded most kernels, and an unbudgeted first step loads the cold start's (loading one
    inside a budgeted cold step took 7–9 ms; loading the Riccati solve's shifted guess in
    the first step after ``initialize()`` took 3–4 ms and cut Problem 2 short)."""
    import json
    import subprocess
    import sys

    cases = [
        ["linearized", "osqp", 0.02, True],
        ["linearized", "osqp", 0.02, False],
        ["linearized", "osqp", None, False],
        ["soc", "clarabel", None, False],
    ]
    proc = subprocess.run(
        [sys.executable, "-c", _NO_COMPILES, json.dumps(cases)], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    new = json.loads(proc.stdout.strip().splitlines()[-1])
    assert set(new) == {f"{m}/{b}/{s}/{i}" for m, b, s, i in cases}
    assert all(not added for added in new.values()), new
