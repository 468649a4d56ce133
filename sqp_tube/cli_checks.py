"""Checks the command line makes before any work starts (design §10: no silent failure).

Every failure is a :class:`~sqp_tube.registry.UsageError` naming the option; ``sqp-tube``
prints it as one line ``sqp-tube: error: …`` and exits with code 2.

* :func:`check_out_dir` — ``--out`` can be created and written (an existing file, a path
  under a file or on a read-only file system is refused before a simulation or a
  benchmark runs, not after);
* :func:`check_duration` — ``--duration`` is finite, at least one sampling interval δ,
  and within the memory a run keeps (:data:`BYTES_PER_STEP` × steps ≤ :data:`MEMORY_BOUND`).
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path as FilePath

from sqp_tube.registry import UsageError

__all__ = ["BYTES_PER_STEP", "MEMORY_BOUND", "check_duration", "check_out_dir"]

#: Memory one simulated step keeps until the run ends (its step record with the plans,
#: the state, thrust and disturbance rows): 6.1 kB measured with tracemalloc on paper-w1.
BYTES_PER_STEP = 6_200
#: The most memory a run may keep (2 GiB): ``--duration`` is refused beyond it.
MEMORY_BOUND = 2 * 1024**3


def check_out_dir(out: str | os.PathLike, option: str = "--out") -> FilePath:
    """``out`` as a path, created if needed and checked writable (a probe file is written
    and removed); a :class:`UsageError` naming ``option`` otherwise."""
    path = FilePath(out)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {str(out)!r} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".sqp-tube-write-check-"):
            pass
    except OSError as exc:
        raise UsageError(f"{option} {str(out)!r} cannot be written: {exc.strerror or exc}") from None
    return path


def check_duration(duration: float, dt: float, option: str = "--duration") -> float:
    """``duration`` (s) checked: finite, ``≥ dt`` (one step), and ``duration/dt`` steps
    within :data:`MEMORY_BOUND`; a :class:`UsageError` naming ``option`` otherwise."""
    if not math.isfinite(duration):
        raise UsageError(f"{option} must be a finite number of seconds, got {duration}")
    if duration < dt * (1.0 - 1e-9):
        raise UsageError(f"{option} {duration:g} s is shorter than one sampling interval δ = {dt:g} s")
    steps = duration / dt
    max_steps = MEMORY_BOUND // BYTES_PER_STEP
    if steps > max_steps:
        raise UsageError(
            f"{option} {duration:g} s is {steps:.3g} steps of δ = {dt:g} s: a run keeps about "
            f"{BYTES_PER_STEP / 1e3:.1f} kB per step, at most {max_steps} steps "
            f"({max_steps * dt:g} s, {MEMORY_BOUND / 1024**3:g} GiB)"
        )
    return float(duration)
