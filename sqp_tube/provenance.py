"""Where a result was produced: machine, CPU, Python, library versions, git commit, date.

Everything here is cheap and never fails: a piece of information that cannot
be found is reported as ``None`` (or left out), so a report can always be written.
"""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import importlib.util
import os
import platform
import subprocess
from pathlib import Path as FilePath

__all__ = [
    "LIBRARIES",
    "cpu_model",
    "library_versions",
    "blas_info",
    "git_commit",
    "gather",
    "to_markdown",
]

#: Distributions whose versions are recorded (import name is not needed: metadata only).
LIBRARIES = ("sqp_tube", "numpy", "scipy", "osqp", "clarabel", "qpsolvers", "matplotlib")


def cpu_model() -> str | None:
    """The CPU model name (``/proc/cpuinfo`` on Linux, ``platform.processor()`` elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.lower().startswith(("model name", "hardware", "cpu model")):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def library_versions(names: tuple[str, ...] = LIBRARIES) -> dict[str, str | None]:
    """Installed version of each distribution (``None`` if not installed)."""
    return {name: _version(name) for name in names}


def blas_info() -> list[dict[str, str]] | None:
    """BLAS/OpenMP libraries in use with their thread counts, via ``threadpoolctl``
    if it is installed (``None`` otherwise: numpy's own report is too noisy)."""
    if importlib.util.find_spec("threadpoolctl") is None:
        return None
    try:
        import threadpoolctl

        return [
            {k: str(v) for k, v in info.items() if k in ("internal_api", "version", "num_threads", "filepath")}
            for info in threadpoolctl.threadpool_info()
        ]
    except Exception:  # noqa: BLE001 - provenance must never stop a report
        return None


def git_commit(start: str | FilePath | None = None) -> str | None:
    """The commit of the git checkout holding this package (with ``-dirty`` if
    there are uncommitted changes), or ``None`` outside git / before the first commit."""
    where = FilePath(start) if start is not None else FilePath(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        if head.returncode != 0:
            return None
        commit = head.stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        return commit + ("-dirty" if dirty.returncode == 0 and dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def gather() -> dict:
    """All provenance as one JSON-ready dictionary."""
    return {
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "python_implementation": platform.python_implementation(),
        "libraries": library_versions(),
        "blas": blas_info(),
        "git_commit": git_commit(),
    }


def to_markdown(info: dict | None = None) -> str:
    """A Markdown bullet list of :func:`gather` (or of ``info``)."""
    info = gather() if info is None else info
    lines = [
        f"- date (UTC): {info.get('date')}",
        f"- platform: {info.get('platform')} ({info.get('machine')})",
        f"- CPU: {info.get('cpu')}, {info.get('cpu_count')} logical cores",
        f"- Python: {info.get('python')} ({info.get('python_implementation')})",
    ]
    libs = info.get("libraries") or {}
    lines.append("- libraries: " + ", ".join(f"{k} {v or 'not installed'}" for k, v in libs.items()))
    blas = info.get("blas")
    if blas:
        lines.append(
            "- BLAS/threads: "
            + "; ".join(f"{b.get('internal_api')} {b.get('version')} ({b.get('num_threads')} threads)" for b in blas)
        )
    else:
        lines.append("- BLAS/threads: not recorded (threadpoolctl not installed)")
    lines.append("- git commit: " + (info.get("git_commit") or "unknown (not a git checkout, or no commit yet)"))
    return "\n".join(lines)
