"""QP back-ends for the SQP tube MPC: one stateful interface, one registry.

>>> import solvers
>>> qp = solvers.get("osqp", eps_abs=1e-6)          # doctest: +SKIP
>>> qp.setup(P, q, A, l, u); res = qp.solve()       # doctest: +SKIP

Names: ``"osqp"``, ``"clarabel"`` (native, stateful) and ``"qpsolvers:<solver>"``
(any solver in ``qpsolvers.available_solvers``; stateless per-call path).
A new back-end is one module in this package plus one line in ``_BACKENDS``.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
from dataclasses import dataclass
from typing import Any

from solvers.base import QPBackend, QPResult, QPSettings, QPStatus, SOCBlocks

__all__ = [
    "QPBackend",
    "QPResult",
    "QPSettings",
    "QPStatus",
    "SOCBlocks",
    "available",
    "failing",
    "get",
    "installed",
    "self_check",
    "supports_cones",
]


@dataclass(frozen=True)
class _Entry:
    module: str  # module of this package holding the class
    cls: str
    requires: str  # import name of the solver package
    pip: str  # pip package to install
    cones: bool  # takes second-order cones (the class's ``supports_cones``)


#: The registry: name -> where the back-end lives and what it needs.
_BACKENDS: dict[str, _Entry] = {
    "osqp": _Entry("solvers.osqp_", "OSQPBackend", "osqp", "osqp", cones=False),
    "clarabel": _Entry("solvers.clarabel_", "ClarabelBackend", "clarabel", "clarabel", cones=True),
}

_QPSOLVERS_PREFIX = "qpsolvers:"
#: The qpsolvers path passes no cones (``QpsolversBackend.supports_cones``).
_QPSOLVERS_CONES = False

#: pip package of each qpsolvers solver (for the install hint).
_QPSOLVERS_PIP: dict[str, str] = {
    "clarabel": "clarabel",
    "copt": "coptpy",
    "cvxopt": "cvxopt",
    "daqp": "daqp",
    "ecos": "ecos",
    "gurobi": "gurobipy",
    "highs": "highspy",
    "hpipm": "hpipm_python",
    "kvxopt": "kvxopt",
    "mosek": "mosek",
    "osqp": "osqp",
    "piqp": "piqp",
    "proxqp": "proxsuite",
    "qpalm": "qpalm",
    "qpoases": "qpoases",
    "qpswift": "qpSWIFT",
    "quadprog": "quadprog",
    "scs": "scs",
}


def _importable(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def _qpsolvers_available() -> list[str]:
    if not _importable("qpsolvers"):
        return []
    import qpsolvers

    return sorted(qpsolvers.available_solvers)


def available(include_failing: bool = False) -> list[str]:
    """Names of the back-ends whose solver packages are importable now and that pass
    the self-check on an MPC-structured QP of this project (:func:`solvers.selfcheck.self_check`;
    ``qpsolvers:quadprog`` does not: it needs a positive definite Hessian).
    ``include_failing=True``: every importable back-end, checked or not.

    Parameters
    ----------
    include_failing : bool
        Also list the back-ends that fail the self-check.
    """
    names = [name for name, e in _BACKENDS.items() if _importable(e.requires)]
    names += [_QPSOLVERS_PREFIX + s for s in _qpsolvers_available()]
    if include_failing:
        return names
    return [name for name in names if self_check(name) is None]


def failing() -> dict[str, str]:
    """The importable back-ends that fail the self-check, with the reason each fails."""
    return {name: why for name in available(include_failing=True) if (why := self_check(name)) is not None}


@functools.cache
def self_check(name: str) -> str | None:
    """``None`` if back-end ``name`` solves an MPC-structured QP of this project (dynamics
    equalities, boxes, L1-penalised soft rows, a semidefinite Hessian:
    :mod:`solvers.selfcheck`), else why not; cached per process.

    >>> self_check("clarabel") is None
    True
    """
    from solvers.selfcheck import check_backend

    return check_backend(functools.partial(get, name))


def installed(name: str) -> bool:
    """Whether :func:`get` can create ``name`` now (a native name is checked without
    importing qpsolvers, which is slow); self-check failures are installed too.

    Parameters
    ----------
    name : str
        A registry name (``"osqp"``, ``"clarabel"``, ``"qpsolvers:<solver>"``).
    """
    entry = _BACKENDS.get(name)
    if entry is not None:
        return _importable(entry.requires)
    return name in available(include_failing=True)


def supports_cones(name: str) -> bool:
    """Whether the back-end ``name`` takes second-order cones, from the registry alone
    (nothing is imported or constructed).

    Parameters
    ----------
    name : str
        A registry name.

    Raises
    ------
    ValueError
        ``name`` is neither a native name nor ``"qpsolvers:<solver>"``.
    """
    if not isinstance(name, str):
        raise TypeError(f"name must be a str, got {type(name).__name__}")
    entry = _BACKENDS.get(name)
    if entry is not None:
        return entry.cones
    if name.startswith(_QPSOLVERS_PREFIX):
        return _QPSOLVERS_CONES
    known = ", ".join([*_BACKENDS, _QPSOLVERS_PREFIX + "<solver>"])
    raise _missing(name, f"unknown name; known forms: {known}")


def _missing(name: str, hint: str) -> ValueError:
    return ValueError(
        f"QP back-end {name!r} is not available ({hint}). Available: {available(include_failing=True)}"
    )


def get(name: str, **settings: Any) -> QPBackend:
    """Create the back-end ``name``.

    Parameters
    ----------
    name : str
        ``"osqp"``, ``"clarabel"`` or ``"qpsolvers:<solver>"``.
    **settings
        QPSettings fields (``eps_abs``, ``max_iter``, ``settings=QPSettings(...)``,
        ...); other keywords go into ``QPSettings.options`` (or, for the
        qpsolvers path, ``sparse=``).

    Raises
    ------
    ValueError
        Unknown or not installed name; the message lists what is available and
        the pip package to install.
    """
    if not isinstance(name, str):
        raise TypeError(f"name must be a str, got {type(name).__name__}")
    entry = _BACKENDS.get(name)
    if entry is not None:
        if not _importable(entry.requires):
            raise _missing(name, f"install it with `pip install {entry.pip}`")
        cls = getattr(importlib.import_module(entry.module), entry.cls)
        return cls(**settings)
    if name.startswith(_QPSOLVERS_PREFIX):
        solver = name[len(_QPSOLVERS_PREFIX):]
        if not _importable("qpsolvers"):
            raise _missing(name, "install qpsolvers with `pip install qpsolvers`")
        if solver not in _qpsolvers_available():
            pip = _QPSOLVERS_PIP.get(solver)
            hint = (f"install it with `pip install {pip}`" if pip is not None
                    else f"qpsolvers knows no solver {solver!r}")
            raise _missing(name, hint)
        from solvers.qpsolvers_ import QpsolversBackend

        return QpsolversBackend(solver, **settings)
    known = ", ".join([*_BACKENDS, _QPSOLVERS_PREFIX + "<solver>"])
    raise _missing(name, f"unknown name; known forms: {known}")
