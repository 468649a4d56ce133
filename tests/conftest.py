"""Shared test set-up.

Helpers that several test files use live in the ``helpers`` package beside this
file (``helpers.qp``: the back-end table, tolerances and reference solutions of
the solver tests; ``helpers.jacobians``: finite differences and hypothesis
strategies), not in test files that import each other. Hypothesis strategies and
parametrisations are needed when a module is imported, so they are plain
functions and constants rather than fixtures. This file puts ``tests/`` on
``sys.path`` so that ``import helpers`` works under any pytest import mode.
"""

from __future__ import annotations

import sys
from pathlib import Path

_TESTS = str(Path(__file__).resolve().parent)
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)


def pytest_configure(config) -> None:
    """Under pytest-xdist (``-n``), compile the kernels in the controlling process before the
    workers start (:mod:`helpers.kernels`); a serial run compiles them as it goes."""
    if getattr(config, "workerinput", None) is not None or not getattr(config.option, "numprocesses", None):
        return
    if getattr(config.option, "collectonly", False):
        return
    from helpers.kernels import compile_kernels

    compile_kernels()
