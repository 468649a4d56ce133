"""A shooting QP solved by a Riccati recursion and a small active set (compiled).

A real-time iteration's QP of Problem 1 has few active inequalities: none once the nominal
state has settled towards the reference, and in the approach a handful (thrust rows at their
limits, the terminal set's cut). With the active rows ``C w = d`` as equalities, the QP on
the states and inputs (the exact-penalty slacks at zero) is an LQ problem with a few extra
equality rows,

    min  Σ_k ½ Z_kᵀ Q_k Z_k + q_kᵀ Z_k + ½ V_kᵀ R_k V_k + r_kᵀ V_k  (+ ½ Z_Nᵀ Q_N Z_N + q_Nᵀ Z_N)
    s.t. Z_0 = z_0,   Z_{k+1} = A_k Z_k + B_k V_k + c_k,   C w = d,

whose solution is ``w = w_0 + Σ_j λ_j δw_j``: ``w_0`` the LQ solution without the extra
rows, ``δw_j`` the LQ response to the linear term ``C_jᵀ`` (one backward and forward vector
pass each, on the one Riccati factorisation), and ``λ`` from the ``r × r`` system
``C δW λ = d − C w_0``. :func:`active_set_lq` starts from no active row and, one row at a
time, drops the active row whose multiplier has the wrong sign or adds the most violated
row, until the solution satisfies every row with multipliers of the right signs and the
slacks' reduced costs are non-negative: the KKT conditions of the QP, so the solution is its
optimum (the problem is strictly convex in the states and inputs). It gives up — the caller
solves with the back-end — where the rows become dependent, a slack would have to leave
zero, or the set does not settle within ``max_iter`` changes.

Everything is read from the QP's own data arrays (``P_data``, ``q``, ``A_data``, ``l``,
``u``) through index maps built once (:class:`sqp_tube.ocp.active_lq.ActiveSetLQ`): the
formulas of the dynamics, the costs and the rows stay those of the linearisation kernels.
The multipliers come out in OSQP's convention (``P z + q + Aᵀ y = 0``, ``y > 0`` at an upper
bound), for the warm start of later solves.
"""

from __future__ import annotations

import math

import numpy as np

from sqp_tube.kernels._jit import jit

__all__ = [
    "active_set_lq", "lq_prepare", "lq_feedback", "shifted_active_set", "lq_work", "lq_views", "lq_maps",
    "lq_map_views", "MAP_NDIMS", "soc_excess",
    "last_stage_min_norm", "min_norm_work", "min_norm_views", "MIN_NORM_FAILED", "LQ_SOLVED", "LQ_NOT_CONVEX",
    "LQ_NOT_SETTLED", "LQ_NOT_STAGED", "LQ_SLACK", "LQ_DEPENDENT",
]

#: the solution meets the QP's KKT conditions: it is the QP's optimum
LQ_SOLVED = 0
#: a stage's input Hessian ``R_k + B_kᵀ S_{k+1} B_k`` is not positive definite
LQ_NOT_CONVEX = 1
#: the active set did not settle within ``max_iter`` changes (or outgrew the work arrays)
LQ_NOT_SETTLED = 2
#: the initial-state or dynamics rows are not ``Z_0 = z_0``, ``Z_{k+1} − … = c_k`` here
LQ_NOT_STAGED = 3
#: a slack would have to leave zero (its reduced cost is negative)
LQ_SLACK = 4
#: the active rows are linearly dependent on the states and inputs
LQ_DEPENDENT = 5
#: a multiplier this far on the wrong side of zero is wrong (rounding below it is not)
DUAL_TOL = 1e-10


def lq_work(N: int, nx: int, nu: int, n: int, n_fixed: int, max_active: int) -> tuple[np.ndarray, np.ndarray]:
    """The work arrays of :func:`active_set_lq` for ``N`` stages, ``nx`` states, ``nu``
    inputs, ``n`` variables of which ``n_fixed`` fixed, and at most ``max_active`` active
    rows (allocated once, by the caller), as two flat buffers, ``(fwork, iwork)``: the float
    and the integer arrays, zeroed (``iwork[:6]`` holds the sizes). The kernels take the
    buffers and see the arrays as views (:func:`lq_views`): a call with two arrays instead of
    a tuple of 34 costs numba's dispatch 0.4 instead of 5.3 µs (the tuple's type is worked out
    element by element at every call)."""
    ma = max_active
    n_float = (
        N * nx * nx + N * nx * nu + (N + 1) * nx * nx + N * nu * nx + N * nu * nu  # A B S K L
        + 2 * nx * nx + nx * nu + 2 * nu * nu + nu * nx  # Q R SA SB H G
        + 3 * nx + N * nu + nu  # tmp v s kff g
        + 2 * (N + 1) * nx + 2 * N * nu + N * nx + nx  # Zs Vs gz gv c z0
        + n + ma * n + 2 * ma * ma + 3 * ma + n_fixed + N * nu  # w0 dW M Lm lam b side red kff0
        + ma * (5 * nx + 2 * N * nu + 2 * nu + (N + 1) * nx)  # by columns, for _responses
    )  # fmt: skip
    iwork = np.zeros(6 + 2 * ma + 1, dtype=np.int64)  # sizes, rows, prepared, left_out
    iwork[:6] = (N, nx, nu, n, n_fixed, ma)
    return np.zeros(n_float), iwork


#: The dimensions of the index maps :func:`lq_maps` packs, in their order: ``a_indptr,
#: a_indices, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp, z_idx, v_idx, pz_pos, pv_pos,
#: ax_pos, au_pos, next_pos, dyn_rows, init_rows, init_pos, fixed, fixed_rows, fixed_pos``
#: (:func:`_active_set_lq`'s docstring says what each one is).
MAP_NDIMS = (1, 1, 1, 1, 1, 1, 1, 1, 2, 2, 3, 3, 3, 3, 2, 2, 1, 1, 1, 1, 1)


def lq_maps(*maps: np.ndarray) -> np.ndarray:
    """The solve's index maps (built once, in :data:`MAP_NDIMS`' order) packed into one
    ``int64`` buffer, ``imap``: a header of ``(offset, d0, d1, d2)`` per map, then their
    entries. The kernels take the buffer and see the maps as views (:func:`lq_map_views`):
    numba's dispatch unboxes every array argument at every call, so one buffer instead of 21
    maps takes 0.6–1.5 µs off each call of the three solve kernels (paired in one process on
    the 2-core EPYC: ``docs/results/hot-path-limits.md``, twentieth session)."""
    if len(maps) != len(MAP_NDIMS):
        raise ValueError(f"lq_maps: {len(MAP_NDIMS)} index maps expected, got {len(maps)}")
    head = 4 * len(maps)
    header, parts, o = [], [], head
    for i, (m, nd) in enumerate(zip(maps, MAP_NDIMS, strict=True)):
        a = np.ascontiguousarray(m, dtype=np.int64)
        if a.ndim != nd:
            raise ValueError(f"lq_maps: map {i} has {a.ndim} dimensions, {nd} expected")
        dims = list(a.shape) + [1] * (3 - nd)
        header += [o, *dims]
        parts.append(a.ravel())
        o += a.size
    return np.concatenate([np.array(header, dtype=np.int64), *parts])


@jit
def _map1(imap, i):
    o, d0 = imap[4 * i], imap[4 * i + 1]
    return imap[o : o + d0]


@jit
def _map2(imap, i):
    o, d0, d1 = imap[4 * i], imap[4 * i + 1], imap[4 * i + 2]
    return imap[o : o + d0 * d1].reshape((d0, d1))


@jit
def _map3(imap, i):
    o, d0, d1, d2 = imap[4 * i], imap[4 * i + 1], imap[4 * i + 2], imap[4 * i + 3]
    return imap[o : o + d0 * d1 * d2].reshape((d0, d1, d2))


@jit
def lq_map_views(imap):
    """The index maps of :func:`lq_maps`' buffer as views, in :data:`MAP_NDIMS`' order."""
    return (
        _map1(imap, 0), _map1(imap, 1), _map1(imap, 2), _map1(imap, 3), _map1(imap, 4), _map1(imap, 5),
        _map1(imap, 6), _map1(imap, 7), _map2(imap, 8), _map2(imap, 9), _map3(imap, 10), _map3(imap, 11),
        _map3(imap, 12), _map3(imap, 13), _map2(imap, 14), _map2(imap, 15), _map1(imap, 16), _map1(imap, 17),
        _map1(imap, 18), _map1(imap, 19), _map1(imap, 20),
    )  # fmt: skip


@jit
def _take1(f, o, n):
    """``f[o : o + n]`` and the offset after it."""
    return f[o : o + n], o + n


@jit
def _take2(f, o, n0, n1):
    """The next ``n0 × n1`` of ``f`` from ``o`` as a 2-D view, and the offset after it."""
    return f[o : o + n0 * n1].reshape((n0, n1)), o + n0 * n1


@jit
def _take3(f, o, n0, n1, n2):
    """The next ``n0 × n1 × n2`` of ``f`` from ``o`` as a 3-D view, and the offset after it."""
    return f[o : o + n0 * n1 * n2].reshape((n0, n1, n2)), o + n0 * n1 * n2


@jit
def lq_views(fwork, iwork):
    """The work arrays of :func:`lq_work`'s buffers, as the tuple the solve's parts read:
    ``A B S K L | Q R SA SB H G | tmp v s kff g | Zs Vs gz gv c z0 | w0 dW M Lm lam b rows side
    red | kff0 prepared left_out | by_columns`` (views: no copy; the last one flat, the work
    arrays of :func:`_responses`)."""
    N, nx, nu, n, nf, ma = iwork[0], iwork[1], iwork[2], iwork[3], iwork[4], iwork[5]
    f = fwork
    A, o = _take3(f, 0, N, nx, nx)
    B, o = _take3(f, o, N, nx, nu)
    S, o = _take3(f, o, N + 1, nx, nx)
    K, o = _take3(f, o, N, nu, nx)
    L, o = _take3(f, o, N, nu, nu)
    Q, o = _take2(f, o, nx, nx)
    R, o = _take2(f, o, nu, nu)
    SA, o = _take2(f, o, nx, nx)
    SB, o = _take2(f, o, nx, nu)
    H, o = _take2(f, o, nu, nu)
    G, o = _take2(f, o, nu, nx)
    tmp, o = _take1(f, o, nx)
    v, o = _take1(f, o, nx)
    s, o = _take1(f, o, nx)
    kff, o = _take2(f, o, N, nu)
    g, o = _take1(f, o, nu)
    Zs, o = _take2(f, o, N + 1, nx)
    Vs, o = _take2(f, o, N, nu)
    gz, o = _take2(f, o, N + 1, nx)
    gv, o = _take2(f, o, N, nu)
    c, o = _take2(f, o, N, nx)
    z0, o = _take1(f, o, nx)
    w0, o = _take1(f, o, n)
    dW, o = _take2(f, o, ma, n)
    M, o = _take2(f, o, ma, ma)
    Lm, o = _take2(f, o, ma, ma)
    lam, o = _take1(f, o, ma)
    b, o = _take1(f, o, ma)
    side, o = _take1(f, o, ma)
    red, o = _take1(f, o, nf)
    kff0, o = _take2(f, o, N, nu)
    by_columns, o = _take1(f, o, f.size - o)  # (carved by _responses for its number of columns)
    rows, i = _take1(iwork, 6, ma)
    prepared, i = _take1(iwork, i, 1)
    left_out, i = _take1(iwork, i, ma)
    return (
        A, B, S, K, L, Q, R, SA, SB, H, G, tmp, v, s, kff, g, Zs, Vs, gz, gv, c, z0,
        w0, dW, M, Lm, lam, b, rows, side, red, kff0, prepared, left_out, by_columns,
    )  # fmt: skip


@jit
def _sym_block(P_data, pos, out):
    """``out`` (n, n) ← the symmetric block whose upper-triangle positions in ``P_data`` are
    ``pos`` (n, n), −1 where the pattern has no entry."""
    n = pos.shape[0]
    for i in range(n):
        for j in range(n):
            p = pos[i, j]
            out[i, j] = P_data[p] if p >= 0 else 0.0


@jit
def _cholesky(H, L, n):
    """``L`` (lower) with ``L Lᵀ = H[:n, :n]``; False if not (numerically) positive definite."""
    return _cholesky_from(H, L, 0, n)


@jit
def _cholesky_from(H, L, start, n):
    """Rows ``start … n−1`` of the lower ``L`` with ``L Lᵀ = H[:n, :n]``, its rows before
    ``start`` being those of ``H[:start, :start]`` already (a factor grown by rows: those
    rows, unchanged, are the factor of the leading block); False if not (numerically)
    positive definite. Row by row, each entry from the same terms in the same order as
    column by column: the factor does not depend on how many rows were there before."""
    for i in range(start, n):
        for j in range(i):
            s = H[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
        d = H[i, i]
        for k in range(i):
            d -= L[i, k] * L[i, k]
        if not d > 1e-13 * (1.0 + abs(H[i, i])):
            return False
        L[i, i] = math.sqrt(d)
    return True


@jit
def _cholesky_solve(L, n, b, x):
    """``x`` ← ``(L Lᵀ)⁻¹ b`` for the first ``n`` entries (``x`` may be ``b``)."""
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@jit
def _product_into(X, Y, out, transpose_x):
    """``out += X Y`` (``transpose_x``: ``out += Xᵀ Y``), each entry summed in the order of
    the inner index; ``out`` holds the term to add to on entry. A row's entries are updated
    side by side, and a zero coefficient of ``X`` is skipped (its terms are ±0: the sums keep
    their values; the problems' dynamics and costs are block-diagonal, e.g. Problem 2's tube
    size apart from the error state)."""
    n_out, m_out = out.shape
    inner = X.shape[0] if transpose_x else X.shape[1]
    for i in range(n_out):
        for m in range(inner):
            x = X[m, i] if transpose_x else X[i, m]
            if x != 0.0:
                for j in range(m_out):
                    out[i, j] += x * Y[m, j]


@jit
def _factor(P_data, A_data, pz_pos, pv_pos, ax_pos, au_pos, work):
    """The Riccati recursion's matrices (``A_k``, ``B_k``, ``S_k``, ``K_k`` and the
    Cholesky factor of ``H_k = R_k + B_kᵀ S_{k+1} B_k``) from the QP's data; False if an
    ``H_k`` is not positive definite."""
    Aall, Ball, Sall, Kall, Lall, Q, _, SA, SB, H, G = work[:11]  # (work[6]: unused here)
    g = work[15]
    N, nx, nu = Ball.shape
    for k in range(N):  # (a position −1: no entry in the pattern, a zero coefficient)
        for i in range(nx):
            for j in range(nx):
                p = ax_pos[k, i, j]
                Aall[k, i, j] = -A_data[p] if p >= 0 else 0.0
            for j in range(nu):
                p = au_pos[k, i, j]
                Ball[k, i, j] = -A_data[p] if p >= 0 else 0.0
    _sym_block(P_data, pz_pos[N], Sall[N])
    for k in range(N - 1, -1, -1):
        A, B, S = Aall[k], Ball[k], Sall[k + 1]
        SA[:, :] = 0.0
        _product_into(S, A, SA, False)
        SB[:, :] = 0.0
        _product_into(S, B, SB, False)
        _sym_block(P_data, pv_pos[k], H)  # H = R + Bᵀ S B
        _product_into(B, SB, H, True)
        G[:, :] = 0.0  # G = Bᵀ S A
        _product_into(B, SA, G, True)
        if not _cholesky(H, Lall[k], nu):
            return False
        for j in range(nx):  # K_k = −H⁻¹ G, column by column
            for i in range(nu):
                g[i] = G[i, j]
            _cholesky_solve(Lall[k], nu, g, g)
            for i in range(nu):
                Kall[k, i, j] = -g[i]
        # S_k = Q_k + Aᵀ S A + Gᵀ K_k
        _sym_block(P_data, pz_pos[k], Q)
        Sk, Kk = Sall[k], Kall[k]
        for i in range(nx):  # (as _product_into: Q, then the terms in the order of m)
            for j in range(nx):
                Sk[i, j] = Q[i, j]
            for m in range(nx):
                a = A[m, i]
                if a != 0.0:
                    for j in range(nx):
                        Sk[i, j] += a * SA[m, j]
            for m in range(nu):
                gm = G[m, i]
                if gm != 0.0:
                    for j in range(nx):
                        Sk[i, j] += gm * Kk[m, j]
        for i in range(nx):
            for j in range(i + 1, nx):
                a = 0.5 * (Sk[i, j] + Sk[j, i])
                Sk[i, j] = Sk[j, i] = a
    return True


@jit
def _vector_pass(work):
    """The LQ solution ``Zs``, ``Vs`` for the linear terms ``gz``, ``gv``, the offsets ``c``
    and the initial state ``z0`` (all in ``work``) on the factorisation of :func:`_factor`."""
    _backward_pass(work)
    _forward_pass(work)


@jit
def _backward_pass(work):
    """The backward half of :func:`_vector_pass`: the feedforward terms ``kff`` from ``gz``,
    ``gv`` and ``c`` (the initial state is not read)."""
    Aall, Ball, Sall = work[:3]
    Lall = work[4]
    tmp, v, s, kff, g = work[11:16]
    gz, gv, c = work[18:21]
    N, nx, nu = Ball.shape
    zero = True  # s_{k+1} = 0 and so far no term: a row's response is zero after its stage
    for i in range(nx):
        s[i] = gz[N, i]
        zero = zero and s[i] == 0.0
    for k in range(N - 1, -1, -1):
        if zero:
            for i in range(nu):
                zero = zero and gv[k, i] == 0.0
            for i in range(nx):
                zero = zero and c[k, i] == 0.0
            if zero:  # k_k = 0, s_k = gz_k
                for i in range(nu):
                    kff[k, i] = 0.0
                for i in range(nx):
                    s[i] = gz[k, i]
                    zero = zero and s[i] == 0.0
                continue
        A, B, S = Aall[k], Ball[k], Sall[k + 1]
        for i in range(nx):  # tmp = S_{k+1} c_k + s_{k+1}
            acc = s[i]
            for m in range(nx):
                acc += S[i, m] * c[k, m]
            tmp[i] = acc
        for i in range(nu):  # k_k = −H⁻¹ (gv_k + Bᵀ tmp)
            acc = gv[k, i]
            for m in range(nx):
                acc += B[m, i] * tmp[m]
            g[i] = acc
        _cholesky_solve(Lall[k], nu, g, g)
        for i in range(nu):
            kff[k, i] = -g[i]
        for m in range(nx):  # v = B k_k, then tmp += S_{k+1} v (in the former's order)
            bk = 0.0
            for j in range(nu):
                bk += B[m, j] * kff[k, j]
            v[m] = bk
        for i in range(nx):
            acc = tmp[i]
            for m in range(nx):
                acc += S[i, m] * v[m]
            tmp[i] = acc
        for i in range(nx):  # s_k = gz_k + Aᵀ tmp
            acc = gz[k, i]
            for m in range(nx):
                acc += A[m, i] * tmp[m]
            s[i] = acc


@jit
def _forward_pass(work):
    """The forward half of :func:`_vector_pass`: ``Zs``, ``Vs`` from ``z0``, ``kff``, the gains
    and ``c``."""
    Aall, Ball = work[:2]
    Kall = work[3]
    kff = work[14]
    Zs, Vs = work[16:18]
    c, z0 = work[20:22]
    N, nx, nu = Ball.shape
    for i in range(nx):
        Zs[0, i] = z0[i]
    for k in range(N):
        for i in range(nu):
            acc = kff[k, i]
            for j in range(nx):
                acc += Kall[k, i, j] * Zs[k, j]
            Vs[k, i] = acc
        for i in range(nx):
            acc = c[k, i]
            for j in range(nx):
                acc += Aall[k, i, j] * Zs[k, j]
            for j in range(nu):
                acc += Ball[k, i, j] * Vs[k, j]
            Zs[k + 1, i] = acc


@jit
def _scatter(z_idx, v_idx, Zs, Vs, out):
    out[:] = 0.0
    for k in range(z_idx.shape[0]):
        for i in range(z_idx.shape[1]):
            out[z_idx[k, i]] = Zs[k, i]
    for k in range(v_idx.shape[0]):
        for i in range(v_idx.shape[1]):
            out[v_idx[k, i]] = Vs[k, i]


@jit
def _row_dot(A_data, r_ptr, r_pos, r_col, row, x):
    acc = 0.0
    for p in range(r_ptr[row], r_ptr[row + 1]):
        acc += A_data[r_pos[p]] * x[r_col[p]]
    return acc


@jit
def active_set_lq(P_data, q, A_data, l, u, imap, candidate, tol, max_iter, w, y, Aw, fwork, iwork):
    """:func:`_active_set_lq` with the index maps of :func:`lq_maps`' buffer ``imap``."""
    (a_indptr, a_indices, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp, z_idx, v_idx, pz_pos, pv_pos,
     ax_pos, au_pos, next_pos, dyn_rows, init_rows, init_pos, fixed, fixed_rows, fixed_pos) = lq_map_views(imap)
    return _active_set_lq(
        P_data, q, A_data, l, u, a_indptr, a_indices, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp,
        z_idx, v_idx, pz_pos, pv_pos, ax_pos, au_pos, next_pos, dyn_rows, init_rows, init_pos,
        fixed, fixed_rows, fixed_pos, candidate, tol, max_iter, w, y, Aw, fwork, iwork,
    )  # fmt: skip


@jit
def _active_set_lq(
    P_data, q, A_data, l, u, a_indptr, a_indices, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp,
    z_idx, v_idx, pz_pos, pv_pos, ax_pos, au_pos, next_pos, dyn_rows, init_rows, init_pos,
    fixed, fixed_rows, fixed_pos, candidate, tol, max_iter, w, y, Aw, fwork, iwork,
):  # fmt: skip
    """Solve the QP by the Riccati recursion with a small active set (module docstring):
    :func:`lq_prepare` without a guess, then :func:`lq_feedback`.

    ``z_idx`` (N+1, nx), ``v_idx`` (N, nu): the state and input variables; ``var_kind``,
    ``var_stage``, ``var_comp`` (n): each variable's kind (0 state, 1 input, 2 fixed), stage
    (for a fixed one: its index in ``fixed``) and component; ``r_ptr``, ``r_pos``, ``r_col``:
    the rows of ``A`` (positions in ``A_data``, columns), for row-wise access to the CSC data;
    ``pz_pos`` (N+1, nx, nx), ``pv_pos`` (N, nu, nu): the Hessian blocks' positions in
    ``P_data``; ``ax_pos`` (N, nx, nx), ``au_pos`` (N, nx, nu), ``next_pos`` (N, nx): the
    positions in ``A_data`` of the dynamics rows' coefficients on ``Z_k``, ``V_k`` (``−A_k``,
    ``−B_k``) and ``Z_{k+1}`` (1); ``dyn_rows`` (N, nx), ``init_rows`` / ``init_pos`` (nx):
    the rows and the positions of the initial-state row's coefficients (1). ``fixed``: the
    other variables (slacks, held at zero), ``fixed_rows`` / ``fixed_pos`` the row ``s ≥ 0``
    of each and its coefficient's position. ``candidate`` (m, bool): the rows that may become
    active. ``tol``: how far a row may be outside its bounds; ``max_iter``: the most changes
    of the active set (0: only a solution with no active row is taken).

    Writes the primal ``w`` (n), the multipliers ``y`` (m) and ``A w`` (``Aw``, m); ``work``
    and ``iwork`` are the buffers of :func:`lq_work`. Returns ``(code, active rows, changes)``,
    ``code`` one of the ``LQ_*`` values.
    """
    work = lq_views(fwork, iwork)
    code = _lq_prepare(
        P_data, q, A_data, l, u, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp, z_idx, v_idx, pz_pos, pv_pos,
        ax_pos, au_pos, next_pos, dyn_rows, work[28], work[29], 0, work,
    )  # fmt: skip
    if code != LQ_SOLVED:
        return code, 0, 0
    return _lq_feedback(
        P_data, q, A_data, l, u, a_indptr, a_indices, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp,
        z_idx, v_idx, pz_pos, dyn_rows, init_rows, init_pos, fixed, fixed_rows, fixed_pos, candidate, tol, max_iter,
        False, w, y, Aw, work,
    )  # fmt: skip


@jit
def _row_response(A_data, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp, z_idx, v_idx, row, out, work):
    """``out`` (n) ← the LQ response to the linear term of ``row``'s coefficients (zero
    offsets and initial state), on the factorisation of :func:`_factor`."""
    gz, gv, c, z0 = work[18:22]
    Zs, Vs = work[16:18]
    gz[:, :] = 0.0
    gv[:, :] = 0.0
    c[:, :] = 0.0
    z0[:] = 0.0
    for p in range(r_ptr[row], r_ptr[row + 1]):
        col = r_col[p]
        if var_kind[col] == 0:
            gz[var_stage[col], var_comp[col]] = A_data[r_pos[p]]
        elif var_kind[col] == 1:
            gv[var_stage[col], var_comp[col]] = A_data[r_pos[p]]
    _vector_pass(work)
    _scatter(z_idx, v_idx, Zs, Vs, out)


@jit
def _responses(A_data, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp, z_idx, v_idx, rows, nb, dW, work):
    """``dW[j]`` (n) ← the LQ response to the linear term of ``rows[j]``'s coefficients, for
    ``j < nb``: :func:`_row_response` of ``nb`` rows at once, the recursion of
    :func:`_vector_pass` (zero offsets and initial state) on one column per row. Each column's
    sums are the single pass's, term by term in the same order, so the responses are the same
    numbers; the columns are updated side by side (measured on Problem 2's 13 prepared rows:
    13 µs against 35 µs one row after the other; one row alone is faster by itself)."""
    Aall, Ball, Sall, Kall, Lall = work[:5]
    N, nx, nu = Ball.shape
    f = work[34]  # (arrays of nb columns, packed: the fewer columns, the less memory touched)
    tmp, o = _take2(f, 0, nx, nb)
    v, o = _take2(f, o, nx, nb)
    s, o = _take2(f, o, nx, nb)
    g, o = _take2(f, o, nu, nb)
    kff, o = _take3(f, o, N, nu, nb)
    Z, o = _take2(f, o, nx, nb)  # Z_k, then Z_{k+1}: the forward pass scatters as it goes
    Zn, o = _take2(f, o, nx, nb)
    V, o = _take2(f, o, nu, nb)
    gz, o = _take3(f, o, N + 1, nx, nb)
    gv, o = _take3(f, o, N, nu, nb)
    for k in range(N + 1):
        for i in range(nx):
            for j in range(nb):
                gz[k, i, j] = 0.0
    for k in range(N):
        for i in range(nu):
            for j in range(nb):
                gv[k, i, j] = 0.0
    for j in range(nb):
        row = rows[j]
        for p in range(r_ptr[row], r_ptr[row + 1]):
            col = r_col[p]
            if var_kind[col] == 0:
                gz[var_stage[col], var_comp[col], j] = A_data[r_pos[p]]
            elif var_kind[col] == 1:
                gv[var_stage[col], var_comp[col], j] = A_data[r_pos[p]]
    # backward: k_k = −H⁻¹ (gv_k + Bᵀ s_{k+1}), s_k = gz_k + Aᵀ (s_{k+1} + S_{k+1} B k_k)
    zero = True  # (no term yet in any column: the responses are zero after their stages)
    for i in range(nx):
        for j in range(nb):
            s[i, j] = gz[N, i, j]
            zero = zero and s[i, j] == 0.0
    for k in range(N - 1, -1, -1):
        if zero:
            for i in range(nu):
                for j in range(nb):
                    zero = zero and gv[k, i, j] == 0.0
            if zero:
                for i in range(nu):
                    for j in range(nb):
                        kff[k, i, j] = 0.0
                for i in range(nx):
                    for j in range(nb):
                        s[i, j] = gz[k, i, j]
                        zero = zero and s[i, j] == 0.0
                continue
        A, B, S, L = Aall[k], Ball[k], Sall[k + 1], Lall[k]
        _copy_rows(s, tmp)  # tmp = s_{k+1}
        _copy_rows(gv[k], g)  # g = gv_k + Bᵀ tmp
        _product_into(B, tmp, g, True)
        for i in range(nu):  # (_cholesky_solve, by columns)
            for j in range(nb):
                acc = g[i, j]
                for q in range(i):
                    acc -= L[i, q] * g[q, j]
                g[i, j] = acc / L[i, i]
        for i in range(nu - 1, -1, -1):
            for j in range(nb):
                acc = g[i, j]
                for q in range(i + 1, nu):
                    acc -= L[q, i] * g[q, j]
                g[i, j] = acc / L[i, i]
        for i in range(nu):
            for j in range(nb):
                kff[k, i, j] = -g[i, j]
        v[:, :] = 0.0  # v = B k_k, then tmp += S_{k+1} v
        _product_into(B, kff[k], v, False)
        _product_into(S, v, tmp, False)
        _copy_rows(gz[k], s)  # s_k = gz_k + Aᵀ tmp
        _product_into(A, tmp, s, True)
    # forward from Z_0 = 0: V_k = k_k + K_k Z_k, Z_{k+1} = A_k Z_k + B_k V_k, each stage
    # written into the responses as it is computed (:func:`_scatter`)
    for j in range(nb):
        dW[j, :] = 0.0
    Z[:, :] = 0.0
    for k in range(N):
        _copy_rows(kff[k], V)
        _product_into(Kall[k], Z, V, False)
        Zn[:, :] = 0.0
        _product_into(Aall[k], Z, Zn, False)
        _product_into(Ball[k], V, Zn, False)
        for j in range(nb):
            for i in range(nx):
                dW[j, z_idx[k, i]] = Z[i, j]
            for i in range(nu):
                dW[j, v_idx[k, i]] = V[i, j]
        _copy_rows(Zn, Z)
    for j in range(nb):
        for i in range(nx):
            dW[j, z_idx[N, i]] = Z[i, j]


@jit
def _copy_rows(src, dst):
    """``dst[:, :] = src`` as loops (an array assignment compiles numpy's broadcasting
    checks: seconds of first-use compile time)."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@jit
def _listed(rows, n, row):
    """``row`` is among ``rows[:n]``."""
    for j in range(n):
        if rows[j] == row:
            return True
    return False


@jit
def _lq_prepare(
    P_data, q, A_data, l, u, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp, z_idx, v_idx, pz_pos, pv_pos,
    ax_pos, au_pos, next_pos, dyn_rows, guess, guess_side, n_guess, work,
):  # fmt: skip
    """The part of the solve that does not read the initial state or the stage-0 rows'
    bounds (a feedback phase writes those): the dynamics rows checked, the Riccati
    factorisation, the backward pass of the solution without active rows (its feedforward
    kept in ``work``), and the responses of the ``n_guess`` rows ``guess`` (sides
    ``guess_side``: +1 upper, −1 lower) that the active set starts from in :func:`lq_feedback`.
    Returns :data:`LQ_SOLVED` (prepared), :data:`LQ_NOT_STAGED` or :data:`LQ_NOT_CONVEX`."""
    N, nx = dyn_rows.shape
    for i in range(nx):  # the structure the recursion assumes, read from the data
        for k in range(N):
            if A_data[next_pos[k, i]] != 1.0 or l[dyn_rows[k, i]] != u[dyn_rows[k, i]]:
                return LQ_NOT_STAGED
    prepared = work[32]
    prepared[0] = -1
    if not _factor(P_data, A_data, pz_pos, pv_pos, ax_pos, au_pos, work):
        return LQ_NOT_CONVEX
    gz, gv, c = work[18:21]
    dW = work[23]
    act, side = work[28], work[29]
    kff, kff0 = work[14], work[31]
    for k in range(N + 1):
        for i in range(nx):
            gz[k, i] = q[z_idx[k, i]]
    for k in range(N):
        for i in range(v_idx.shape[1]):
            gv[k, i] = q[v_idx[k, i]]
        for i in range(nx):
            c[k, i] = l[dyn_rows[k, i]]
    _backward_pass(work)
    _copy_rows(kff, kff0)
    for j in range(n_guess):  # (guess may be act itself)
        act[j], side[j] = guess[j], guess_side[j]
    _responses(A_data, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp, z_idx, v_idx, act, n_guess, dW, work)
    prepared[0] = n_guess
    return LQ_SOLVED


@jit
def _exchange(M, Lm, lam, alpha, act, side, dW, r, l, u):
    """The row that just joined (``act[r − 1]``) made the active rows dependent: its
    coefficients are, on the states and inputs, a combination ``Σ α_i`` of the others'
    (``M_old α = M[:r−1, r−1]``). Along the dual step that gives it the multiplier
    ``side · t`` and the others ``λ_i − side · t α_i`` (stationarity holds, the primal does
    not move), the first inequality row whose multiplier reaches zero leaves, and the
    joining row takes its place (Goldfarb and Idnani's step for a dependent constraint).
    Returns False, changing nothing, where no row's multiplier reaches zero (the rows cannot
    all hold: the QP needs a slack) or the rows before were not independent."""
    n = r - 1
    if n == 0 or not _cholesky(M, Lm, n):
        return False
    for i in range(n):
        alpha[i] = M[i, n]
    _cholesky_solve(Lm, n, alpha, alpha)
    s_new = side[n]
    leave, t_min = -1, math.inf
    for i in range(n):
        if l[act[i]] == u[act[i]]:
            continue  # (an equality row's multiplier may take either sign)
        rate = side[i] * s_new * alpha[i]
        if rate > 1e-12:
            t = side[i] * lam[i] / rate
            if t < t_min:
                leave, t_min = i, t
    if leave < 0:
        return False
    act[leave], side[leave] = act[n], side[n]
    for p in range(dW.shape[1]):
        dW[leave, p] = dW[n, p]
    return True


@jit
def _lq_feedback(
    P_data, q, A_data, l, u, a_indptr, a_indices, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp,
    z_idx, v_idx, pz_pos, dyn_rows, init_rows, init_pos, fixed, fixed_rows, fixed_pos, candidate, tol, max_iter,
    skip_dependent, w, y, Aw, work,
):  # fmt: skip
    """The rest of the solve on a :func:`lq_prepare`-d QP: the forward pass from the initial
    state, then the active set from the prepared rows — a row of the wrong sign leaves, the
    most violated row joins, one at a time — until the KKT conditions hold; the multipliers.
    A prepared set whose rows are dependent is dropped (the set starts empty). With
    ``skip_dependent``, a row whose joining makes the active rows dependent takes the place
    of the active row whose multiplier reaches zero first along the dual step
    (:func:`_exchange`: on the QPs right after a cold start, where the tube grows at its
    bound on every stage); where no multiplier does, it is left out instead of ending the
    solve, and the solution is taken only if it satisfies that row too (its multiplier
    zero: the KKT conditions still hold). Without, such a row ends it
    (:data:`LQ_DEPENDENT`). Returns ``(code, active rows, changes)`` as
    :func:`active_set_lq`."""
    N, nx = dyn_rows.shape
    prepared = work[32]
    r = prepared[0]
    prepared[0] = -1  # (used up: a solve needs its own preparation)
    if r < 0:
        return LQ_NOT_STAGED, 0, 0
    for i in range(nx):
        if A_data[init_pos[i]] != 1.0 or l[init_rows[i]] != u[init_rows[i]]:
            return LQ_NOT_STAGED, 0, 0
    Zs, Vs, gz, gv, c, z0, w0, dW, M, Lm, lam, b, act, side, red = work[16:31]
    kff, kff0, left_out = work[14], work[31], work[33]
    n_left = 0
    max_active = lam.shape[0]
    # w0: the LQ solution without extra rows (its backward pass prepared)
    for k in range(N):
        for i in range(nx):
            c[k, i] = l[dyn_rows[k, i]]
    for i in range(nx):
        z0[i] = l[init_rows[i]]
    _copy_rows(kff0, kff)
    _forward_pass(work)
    _scatter(z_idx, v_idx, Zs, Vs, w0)
    changes = 0
    just_added = -1
    # the leading rows of the active set whose entries of M and b and rows of its factor Lm
    # are up to date: a row that joins adds one row to each (r² row products and an r³
    # factorisation per change otherwise: 20 changes after a cold start took 0.18 ms)
    n_valid = 0
    while True:
        if r > 0:  # λ from C δW λ = d − C w0 (C δW = −C H⁻¹ Cᵀ: negative definite)
            for i in range(n_valid, r):
                for j in range(i):
                    M[i, j] = -_row_dot(A_data, r_ptr, r_pos, r_col, act[i], dW[j])
                    M[j, i] = -_row_dot(A_data, r_ptr, r_pos, r_col, act[j], dW[i])
                M[i, i] = -_row_dot(A_data, r_ptr, r_pos, r_col, act[i], dW[i])
                bound = u[act[i]] if side[i] > 0.0 else l[act[i]]
                b[i] = -(bound - _row_dot(A_data, r_ptr, r_pos, r_col, act[i], w0))
            if not _cholesky_from(M, Lm, n_valid, r):
                if changes == 0:  # the prepared rows are dependent: start from none
                    r = n_valid = 0
                    changes = 1
                    continue
                if skip_dependent and just_added >= 0:
                    exchanged = _exchange(M, Lm, lam, b, act, side, dW, r, l, u)
                    n_valid = 0  # (its dual step is worked out in b; the rows after the one that left move)
                    if exchanged:
                        r -= 1  # (the joining row took the place of the row that left)
                        just_added = -1
                        continue
                if not skip_dependent or just_added < 0 or n_left == left_out.shape[0]:
                    return LQ_DEPENDENT, r, changes
                r -= 1  # (the row that just joined: act[r]) leaves, and is not taken again
                n_valid = min(n_valid, r)
                left_out[n_left] = act[r]
                n_left += 1
                just_added = -1
                continue
            n_valid = r
            _cholesky_solve(Lm, r, b, lam)
        for p in range(w.shape[0]):
            acc = w0[p]
            for j in range(r):
                acc += lam[j] * dW[j, p]
            w[p] = acc
        # an active row whose multiplier has the wrong sign leaves (y > 0 at an upper bound;
        # an equality row's may have either)
        worst, worst_v = -1, -DUAL_TOL
        for j in range(r):
            if l[act[j]] == u[act[j]]:
                continue
            vj = lam[j] * side[j]
            if vj < worst_v:
                worst, worst_v = j, vj
        if worst >= 0:
            if changes == max_iter:
                return LQ_NOT_SETTLED, r, changes
            changes += 1
            r -= 1
            act[worst], side[worst] = act[r], side[r]
            dW[worst, :] = dW[r, :]
            n_valid = min(n_valid, worst)  # (the last row took the place of the one that left)
            just_added = -1
            continue
        # the most violated row joins
        Aw[:] = 0.0
        for col in range(w.shape[0]):
            wc = w[col]
            if wc != 0.0:
                for p in range(a_indptr[col], a_indptr[col + 1]):
                    Aw[a_indices[p]] += A_data[p] * wc
        worst, worst_v, worst_side = -1, tol, 0.0
        for row in range(Aw.shape[0]):
            v = Aw[row]
            if not (v == v):  # NaN: nothing to take
                return LQ_NOT_CONVEX, r, changes
            if v - u[row] > worst_v and candidate[row] and not _listed(left_out, n_left, row):
                worst, worst_v, worst_side = row, v - u[row], 1.0
            elif l[row] - v > worst_v and candidate[row] and not _listed(left_out, n_left, row):
                worst, worst_v, worst_side = row, l[row] - v, -1.0
        if worst < 0:
            for j in range(n_left):  # a row left out must be met by the solution without it
                row = left_out[j]
                if Aw[row] - u[row] > tol or l[row] - Aw[row] > tol:
                    return LQ_DEPENDENT, r, changes
            break
        if changes == max_iter or r == max_active:
            return LQ_NOT_SETTLED, r, changes
        changes += 1
        act[r], side[r] = worst, worst_side
        _row_response(A_data, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp, z_idx, v_idx, worst, dW[r], work)
        just_added = worst
        r += 1
    # the slacks' reduced costs q_s + Σ λ a_s: a negative one would leave its zero
    for j in range(fixed.shape[0]):
        red[j] = q[fixed[j]]
    for i in range(r):
        for p in range(r_ptr[act[i]], r_ptr[act[i] + 1]):
            col = r_col[p]
            if var_kind[col] == 2:
                red[var_stage[col]] += lam[i] * A_data[r_pos[p]]
    for j in range(fixed.shape[0]):
        if red[j] < -DUAL_TOL:
            return LQ_SLACK, r, changes
    # multipliers: the active rows' λ; the dynamics rows' from stationarity in Z_k
    # backwards (P z + q + Aᵀ y = 0); the slacks' rows from stationarity in the slacks
    y[:] = 0.0
    for i in range(r):
        y[act[i]] = lam[i]
    for k in range(N + 1):
        for i in range(nx):
            gz[k, i] = q[z_idx[k, i]]
    for i in range(r):
        for p in range(r_ptr[act[i]], r_ptr[act[i] + 1]):
            col = r_col[p]
            if var_kind[col] == 0:
                gz[var_stage[col], var_comp[col]] += lam[i] * A_data[r_pos[p]]
    Aall, Q, tmp = work[0], work[5], work[11]
    for k in range(N, -1, -1):
        _sym_block(P_data, pz_pos[k], Q)
        for i in range(nx):
            acc = gz[k, i]
            for j in range(nx):
                acc += Q[i, j] * w[z_idx[k, j]]
            if k < N:  # the coefficient −A_k of Z_k in the rows of stage k
                for m in range(nx):
                    acc -= Aall[k, m, i] * y[dyn_rows[k, m]]
            tmp[i] = acc
        for i in range(nx):
            if k > 0:
                y[dyn_rows[k - 1, i]] = -tmp[i]
            else:
                y[init_rows[i]] = -tmp[i]
    for j in range(fixed.shape[0]):
        y[fixed_rows[j]] = -red[j] / A_data[fixed_pos[j]]
    return LQ_SOLVED, r, changes


@jit
def lq_prepare(P_data, q, A_data, l, u, imap, guess, guess_side, n_guess, fwork, iwork):
    """:func:`_lq_prepare` with the index maps of :func:`lq_maps`' buffer ``imap``, on the
    buffers of :func:`lq_work` (``fwork``, ``iwork``)."""
    (_, _, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp, z_idx, v_idx, pz_pos, pv_pos,
     ax_pos, au_pos, next_pos, dyn_rows, _, _, _, _, _) = lq_map_views(imap)
    return _lq_prepare(
        P_data, q, A_data, l, u, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp, z_idx, v_idx, pz_pos, pv_pos,
        ax_pos, au_pos, next_pos, dyn_rows, guess, guess_side, n_guess, lq_views(fwork, iwork),
    )  # fmt: skip


@jit
def lq_feedback(P_data, q, A_data, l, u, imap, candidate, tol, max_iter, skip_dependent, w, y, Aw, fwork, iwork):
    """:func:`_lq_feedback` with the index maps of :func:`lq_maps`' buffer ``imap``, on the
    buffers of :func:`lq_work` (``fwork``, ``iwork``)."""
    (a_indptr, a_indices, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp, z_idx, v_idx, pz_pos, _,
     _, _, _, dyn_rows, init_rows, init_pos, fixed, fixed_rows, fixed_pos) = lq_map_views(imap)
    return _lq_feedback(
        P_data, q, A_data, l, u, a_indptr, a_indices, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp,
        z_idx, v_idx, pz_pos, dyn_rows, init_rows, init_pos, fixed, fixed_rows, fixed_pos, candidate, tol, max_iter,
        skip_dependent, w, y, Aw, lq_views(fwork, iwork),
    )  # fmt: skip


@jit
def soc_excess(g_indptr, g_indices, G_data, g, block_starts, w, s):
    """The largest ``‖s_{r0+1 : r0+size}‖ − s_{r0}`` over the second-order-cone blocks of
    ``s = G w + g`` (``G`` in CSC: ``g_indptr``, ``g_indices``, ``G_data``; block ``b`` the
    rows ``block_starts[b] … block_starts[b+1] − 1``): ≤ 0 where ``w`` meets every cone
    (:class:`solvers.SOCBlocks`); ``inf`` if a value is not finite. ``s`` is a work array."""
    for i in range(s.shape[0]):
        s[i] = g[i]
    for col in range(g_indptr.shape[0] - 1):
        wc = w[col]
        if wc != 0.0:
            for p in range(g_indptr[col], g_indptr[col + 1]):
                s[g_indices[p]] += G_data[p] * wc
    worst = -math.inf
    for b in range(block_starts.shape[0] - 1):
        r0, r1 = block_starts[b], block_starts[b + 1]
        sq = 0.0
        for i in range(r0 + 1, r1):
            sq += s[i] * s[i]
        excess = math.sqrt(sq) - s[r0]
        if not math.isfinite(excess):
            return math.inf
        worst = max(worst, excess)
    return worst


#: :func:`last_stage_min_norm` found no multipliers it can vouch for (its active set did not
#: settle, stationarity is not met to :data:`MIN_NORM_STAT_TOL`, or a slack's row would take a
#: multiplier of the wrong sign): the solve's own multipliers stand
MIN_NORM_FAILED = -1
#: how far ``G y`` may end from the last stage's stationarity it must keep (relative)
MIN_NORM_STAT_TOL = 1e-9


def min_norm_work(n_vars: int, n_rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The work arrays of :func:`last_stage_min_norm` for ``n_vars`` last-stage variables and
    ``n_rows`` candidate rows (allocated once, by the caller), as three zeroed flat buffers
    ``(fwork, iwork, bwork)`` — float, integer (``iwork[:2]`` holds the sizes), bool — seen as
    arrays by :func:`min_norm_views` (see :func:`lq_work` for why)."""
    iwork = np.zeros(2 + n_rows, dtype=np.int64)
    iwork[:2] = (n_vars, n_rows)
    n_float = n_vars * n_rows + 2 * n_rows + 2 * n_vars * n_vars + 2 * n_vars + 3 * n_rows
    return np.zeros(n_float), iwork, np.zeros(n_rows, dtype=np.bool_)


@jit
def min_norm_views(fwork, iwork, bwork):
    """The work arrays of :func:`min_norm_work`'s buffers: ``G v sign held M L nu h ve p
    kept idx`` (views: no copy)."""
    nv, nr = iwork[0], iwork[1]
    f = fwork
    G, o = _take2(f, 0, nv, nr)
    v, o = _take1(f, o, nr)
    sign, o = _take1(f, o, nr)
    M, o = _take2(f, o, nv, nv)
    L, o = _take2(f, o, nv, nv)
    nu, o = _take1(f, o, nv)
    h, o = _take1(f, o, nv)
    ve, o = _take1(f, o, nr)
    p, o = _take1(f, o, nr)
    kept, o = _take1(f, o, nr)
    return G, v, sign, bwork, M, L, nu, h, ve, p, kept, iwork[2 : 2 + nr]


@jit
def last_stage_min_norm(
    A_data, q, l, u, Aw, y, rows, g_pos, a_indptr, a_indices, fixed, fixed_rows, fixed_pos, tol, max_iter,
    fwork, iwork, bwork,
):  # fmt: skip
    """The least-norm multipliers of the last stage's rows at their bounds, in place in ``y``.

    A QP whose last stage is pinned (Problem 2's terminal equality fixes ``X_N``) has that
    stage's rows at their bounds linearly dependent: the tube's cut and box rows there all
    bound ``S_N`` alone, and any split of one multiplier among them is optimal. The Riccati
    solve puts it on the rows its active set took; an interior-point or ADMM solver spreads it
    over all of them. The split matters beyond the QP: the next linearisation takes the cut
    rows' multipliers for the norm's curvature. This picks the split of least norm:

        min ½ Σ_i y_i²  over the rows i of ``rows`` at a bound of theirs (within ``tol``)
        s.t. Σ_i y_i a_i = Σ_i y*_i a_i   (their gradient on the last stage's variables, so that
                                            every other multiplier stays: the costates too)
             y_i ≥ 0 at an upper bound, y_i ≤ 0 at a lower one (either at an equality row)

    from the feasible start ``y*`` (the solve's), by a primal active-set method whose
    equality-constrained steps are the least-norm solutions ``y_F = G_Fᵀ (G_F G_Fᵀ)⁻¹ h`` on
    the rows not held at zero (``G`` the rows' coefficients on the last stage's variables,
    ``g_pos`` (rows, n_vars) their positions in ``A_data``, −1 where absent). The rows of the
    fixed variables (slacks at zero, ``s ≥ 0``) then take what stationarity in each slack
    leaves, ``y_s = −(q_s + Σ_r a_rs y_r) / a_s``, as :func:`active_set_lq` computes them; one of
    the wrong sign (above :data:`DUAL_TOL`) and the solve's multipliers are put back.

    ``Aw`` is ``A w`` at the solution; ``fwork``, ``iwork``, ``bwork`` are the buffers of
    :func:`min_norm_work`. Returns the number of active-set iterations, or
    :data:`MIN_NORM_FAILED` (``y`` then as on entry).
    """
    G, v, sign, held, M, L, nu, h, ve, p, kept, idx = min_norm_views(fwork, iwork, bwork)
    nv = g_pos.shape[1]
    k = 0
    for t in range(rows.shape[0]):
        r = rows[t]
        eq = l[r] == u[r]
        at_u = abs(Aw[r] - u[r]) <= tol
        at_l = abs(Aw[r] - l[r]) <= tol
        if not (eq or at_u or at_l):
            continue  # (off its bounds: its multiplier is zero, and stays)
        idx[k] = r
        sign[k] = 0.0 if (eq or (at_u and at_l)) else (1.0 if at_u else -1.0)
        for i in range(nv):
            pos = g_pos[t, i]
            G[i, k] = A_data[pos] if pos >= 0 else 0.0
        v[k] = y[r]
        kept[k] = y[r]
        held[k] = False
        k += 1
    if k < 2:
        return 0
    scale = 1.0
    for i in range(nv):
        acc = 0.0
        for j in range(k):
            acc += G[i, j] * v[j]
        h[i] = acc
        scale = max(scale, abs(acc))
    iters = 0
    done = False
    while iters < max_iter:
        iters += 1
        # the least-norm solution on the rows not held: (G_F G_Fᵀ + ε I) ν = h, y_F = G_Fᵀ ν
        # (ε: the rows' gradients may span less than the last stage's variables)
        trace = 0.0
        for i in range(nv):
            for j in range(nv):
                acc = 0.0
                for c in range(k):
                    if not held[c]:
                        acc += G[i, c] * G[j, c]
                M[i, j] = acc
            trace += M[i, i]
        eps = 1e-13 * (trace + 1.0)
        for i in range(nv):
            M[i, i] += eps
        if not _cholesky(M, L, nv):
            return MIN_NORM_FAILED
        _cholesky_solve(L, nv, h, nu)
        step = 0.0
        vmax = 1.0
        for c in range(k):
            acc = 0.0
            if not held[c]:
                for i in range(nv):
                    acc += G[i, c] * nu[i]
            ve[c] = acc
            p[c] = acc - v[c]
            step = max(step, abs(p[c]))
            vmax = max(vmax, abs(v[c]))
        if step <= 1e-13 * vmax:
            # at the subspace's optimum: a held row whose sign constraint pulls (its multiplier
            # −(Gᵀν)_c · sign_c < 0) is released, the most negative first; else optimal
            worst, worst_v = -1, -1e-12 * vmax
            for c in range(k):
                if held[c]:
                    acc = 0.0
                    for i in range(nv):
                        acc += G[i, c] * nu[i]
                    mu = -acc * sign[c]
                    if mu < worst_v:
                        worst, worst_v = c, mu
            if worst < 0:
                done = True
                break
            held[worst] = False
            continue
        # towards it, as far as the signs allow; the first row to reach zero is held there
        alpha, block = 1.0, -1
        for c in range(k):
            if held[c] or sign[c] == 0.0:
                continue
            d = sign[c] * p[c]
            if d < 0.0:
                a = -sign[c] * v[c] / d
                if a < alpha:
                    alpha, block = a, c
        for c in range(k):
            if not held[c]:
                v[c] += alpha * p[c]
        if block >= 0:
            v[block] = 0.0
            held[block] = True
    if not done:
        return MIN_NORM_FAILED
    for i in range(nv):  # the last stage's stationarity kept
        acc = 0.0
        for c in range(k):
            acc += G[i, c] * v[c]
        if abs(acc - h[i]) > MIN_NORM_STAT_TOL * scale:
            return MIN_NORM_FAILED
    for c in range(k):
        y[idx[c]] = v[c]
    if not _slack_rows(A_data, q, y, a_indptr, a_indices, fixed, fixed_rows, fixed_pos):
        for c in range(k):
            y[idx[c]] = kept[c]
        _slack_rows(A_data, q, y, a_indptr, a_indices, fixed, fixed_rows, fixed_pos)
        return MIN_NORM_FAILED
    return iters


@jit
def _slack_rows(A_data, q, y, a_indptr, a_indices, fixed, fixed_rows, fixed_pos):
    """The fixed variables' rows' multipliers from stationarity in each (the variable at zero,
    its row ``s ≥ 0`` at its lower bound); False if one is positive beyond :data:`DUAL_TOL`."""
    ok = True
    for j in range(fixed.shape[0]):
        col, own = fixed[j], fixed_rows[j]
        acc = q[col]
        for pos in range(a_indptr[col], a_indptr[col + 1]):
            row = a_indices[pos]
            if row != own:
                acc += A_data[pos] * y[row]
        y[own] = -acc / A_data[fixed_pos[j]]
        if y[own] > DUAL_TOL:
            ok = False
    return ok


@jit
def shifted_active_set(act, side, r, row_shift, row_side, out_rows, out_side):
    """The active rows ``act[:r]`` (sides ``side``) of one sampling instant's solution as the
    next instant's guess: row ``i`` where the row it shifts from, ``row_shift[i]``, was
    active (a stage-wise shift: the last stage's rows stay; rows that are not staged map to
    themselves; −1: not guessed). ``row_side`` (m) is a zeroed work array (left zeroed). Returns the number of
    rows written to ``out_rows`` / ``out_side`` (at most their size)."""
    for j in range(r):
        row_side[act[j]] = side[j]
    n = 0
    for i in range(row_shift.shape[0]):
        if row_shift[i] < 0:
            continue
        sd = row_side[row_shift[i]]
        if sd != 0.0 and n < out_rows.shape[0]:
            out_rows[n], out_side[n] = i, sd
            n += 1
    for j in range(r):
        row_side[act[j]] = 0.0
    return n


@jit
def equality_rows(l, u, guessable, out_rows, out_side):
    """The ``guessable`` equality rows (``l == u``), the active set a QP's solution has at
    least (sides +1: an equality row's may be either); the guess where no last active set
    is known. Returns the number of rows written to ``out_rows`` / ``out_side`` (at most
    their size)."""
    n = 0
    for row in range(l.shape[0]):
        if guessable[row] and l[row] == u[row] and n < out_rows.shape[0]:
            out_rows[n], out_side[n] = row, 1.0
            n += 1
    return n
