"""Acceptance 7: no sparse-matrix construction in ``update`` / ``solve`` after ``setup``.

The stateless qpsolvers path builds its matrices per call by design
(documented, ``stateful = False``) and is excluded.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from helpers.qp import backend_params, perturbed_copy

import solvers
from solvers.problems import catalogue, mpc_qp

CONSTRUCTORS = ("csc_matrix", "csr_matrix", "coo_matrix", "csc_array", "csr_array", "coo_array")


class SparseConstructed(AssertionError):
    pass


def _forbid_sparse(monkeypatch) -> None:
    def raiser(*args, **kwargs):
        raise SparseConstructed("sparse matrix constructed in the hot path")

    for name in CONSTRUCTORS:
        cls = getattr(sp, name)
        monkeypatch.setattr(sp, name, raiser)  # module-level constructor calls
        monkeypatch.setattr(cls, "__init__", raiser)  # any construction of the class


def test_forbid_sparse_really_forbids(monkeypatch):
    A = mpc_qp(0, horizon=2, n_soft=1).A
    _forbid_sparse(monkeypatch)
    with pytest.raises(SparseConstructed):
        sp.csc_matrix(np.eye(2))
    with pytest.raises(SparseConstructed):
        A.tocsr()


@pytest.mark.parametrize("name", backend_params(("osqp", "clarabel")))
def test_update_and_solve_build_no_sparse_matrix(name: str, monkeypatch):
    case = mpc_qp(0, slack_l1=10.0)
    backend = solvers.get(name)
    backend.setup(*case.data())
    first = backend.solve()
    new = perturbed_copy(case, size=0.01)
    _forbid_sparse(monkeypatch)
    for step in range(3):
        backend.update(q=new["q"] * (1 + 0.01 * step), l=new["l"], u=new["u"],
                       P_data=new["P_data"], A_data=new["A_data"])
        backend.warm_start(z=first.z, y=first.y)
        res = backend.solve()
        assert res.status.usable
    monkeypatch.undo()


@pytest.mark.parametrize("name", backend_params(("clarabel",)))
def test_cone_update_builds_no_sparse_matrix(name: str, monkeypatch):
    case = next(c for c in catalogue() if c.name == "soc_two_blocks")
    backend = solvers.get(name)
    backend.setup(*case.data())
    backend.solve()
    new = perturbed_copy(case, size=0.01)
    _forbid_sparse(monkeypatch)
    backend.update(**new)
    assert backend.solve().status.usable
    monkeypatch.undo()
