"""Shared conversions: row classes, stacking with index maps, stored zeros kept."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from solvers._layout import (
    BoundLayout,
    ConeForm,
    SymmetricPattern,
    is_canonical_csc,
    stack_rows,
)
from solvers.problems import csc_with_pattern


def _random_csc(seed: int, m: int, n: int, density: float) -> sp.csc_matrix:
    rng = np.random.default_rng(seed)
    pattern = rng.random((m, n)) < density
    values = rng.standard_normal((m, n))
    values[rng.random((m, n)) < 0.3] = 0.0  # some stored zeros
    return csc_with_pattern(values * pattern, pattern)


def test_csc_with_pattern_keeps_stored_zeros():
    M = csc_with_pattern(np.zeros((3, 3)), np.eye(3, dtype=bool))
    assert M.nnz == 3 and np.all(M.data == 0)
    assert is_canonical_csc(M)


def test_is_canonical_csc_detects_unsorted_and_duplicates():
    good = sp.csc_matrix((np.ones(3), np.array([0, 2, 1]), np.array([0, 2, 3])), shape=(3, 2))
    assert is_canonical_csc(good)
    unsorted = sp.csc_matrix((np.ones(3), np.array([2, 0, 1]), np.array([0, 2, 3])), shape=(3, 2))
    assert not is_canonical_csc(unsorted)
    dup = sp.csc_matrix((np.ones(3), np.array([1, 1, 1]), np.array([0, 2, 3])), shape=(3, 2))
    assert not is_canonical_csc(dup)


def test_bound_layout_classes():
    l = np.array([1.0, -np.inf, 0.0, -1e20, -1.0, -1e30])
    u = np.array([1.0, 2.0, np.inf, 1e25, 1.0, 3.0])
    lay = BoundLayout(l, u)
    assert lay.eq.tolist() == [0]
    assert lay.upper.tolist() == [1, 5]
    assert lay.lower.tolist() == [2]
    assert lay.free.tolist() == [3]
    assert lay.two.tolist() == [4]
    assert np.isneginf(lay.l[5]) and np.isposinf(lay.u[3])


def test_bound_layout_write_keeps_pattern():
    l = np.array([1.0, -np.inf, 0.0])
    u = np.array([1.0, 2.0, np.inf])
    lay = BoundLayout(l, u)
    lb, ub = lay.l.copy(), lay.u.copy()
    lay.write(lb, ub, np.array([5.0, 7.0, -1.0]), None)
    assert lb.tolist() == [5.0, -np.inf, -1.0] and ub.tolist() == [5.0, 2.0, np.inf]
    lay.write(lb, ub, None, np.array([3.0, 4.0, 9.0]))
    assert lb.tolist() == [3.0, -np.inf, -1.0] and ub.tolist() == [3.0, 4.0, np.inf]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), m=st.integers(1, 12), n=st.integers(1, 9),
       density=st.floats(0.05, 1.0))
def test_stack_rows_matches_dense(seed: int, m: int, n: int, density: float):
    A = _random_csc(seed, m, n, density)
    G = _random_csc(seed + 1, 4, n, density)
    rng = np.random.default_rng(seed)
    r1 = rng.permutation(m)[: max(1, m // 2)]
    r2 = rng.permutation(m)[: max(1, m // 3)]
    stack = stack_rows([A, G], [(0, r1, 1.0), (0, r2, -1.0), (1, np.arange(4), -1.0)], n)
    src = np.concatenate([A.data, G.data])
    data = stack.fill(src, np.empty(stack.nnz))
    expect = np.vstack([A.toarray()[r1], -A.toarray()[r2], -G.toarray()])
    assert np.array_equal(stack.dense(data), expect)
    # every stored entry (zeros included) of the selected rows is in the pattern
    assert stack.nnz == sum(np.isin(A.indices, r).sum() for r in (r1, r2)) + G.nnz
    M = stack.matrix(data)
    assert is_canonical_csc(M) and M.nnz == stack.nnz
    # the map follows new values
    src2 = src * 3.0 + 1.0
    A2 = A.copy()
    A2.data = src2[: A.nnz]
    G2 = G.copy()
    G2.data = src2[A.nnz:]
    expect2 = np.vstack([A2.toarray()[r1], -A2.toarray()[r2], -G2.toarray()])
    assert np.allclose(stack.dense(stack.fill(src2, np.empty(stack.nnz))), expect2)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 10), density=st.floats(0.05, 1.0))
def test_symmetric_pattern(seed: int, n: int, density: float):
    M = _random_csc(seed, n, n, density).toarray()
    pattern = np.triu(_random_csc(seed, n, n, density).toarray() != 0) | np.eye(n, dtype=bool)
    P = csc_with_pattern(np.triu(M) * pattern, pattern)
    sym = SymmetricPattern.from_upper(P)
    full = np.triu(M) * pattern
    full = full + full.T - np.diag(np.diag(full))
    assert np.array_equal(sym.dense(P.data), full)
    S = sym.matrix(P.data)
    assert is_canonical_csc(S)
    assert S.nnz == 2 * P.nnz - n  # diagonal stored once, stored zeros kept


def test_cone_form_rows_and_duals():
    A = csc_with_pattern(np.array([[1.0, 0], [0, 1], [1, 1], [1, -1], [2, 0]]))
    l = np.array([1.0, -np.inf, 0.0, -1.0, -np.inf])
    u = np.array([1.0, 2.0, np.inf, 1.0, np.inf])
    form = ConeForm(BoundLayout(l, u), A, None)
    assert (form.n_zero, form.n_nonneg) == (1, 4)  # free row dropped, two-sided doubled
    lug = np.concatenate([l, u])
    b = form.fill_b(lug, np.empty(form.rows))
    assert b.tolist() == [1.0, 2.0, -0.0, 1.0, 1.0]
    assert np.all(np.isfinite(b))
    Ac = form.stack.dense(form.stack.fill(A.data, np.empty(form.stack.nnz)))
    assert np.array_equal(Ac, np.array([[1.0, 0], [0, 1], [-1, -1], [1, -1], [-1, 1]]))
    y = form.row_duals(np.array([0.5, 0.2, 0.3, 0.7, 0.1]))
    assert np.allclose(y, [0.5, 0.2, -0.3, 0.6, 0.0])
