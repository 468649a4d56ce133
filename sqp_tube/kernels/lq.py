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
    "active_set_lq", "lq_work", "soc_excess", "LQ_SOLVED", "LQ_NOT_CONVEX", "LQ_NOT_SETTLED", "LQ_NOT_STAGED",
    "LQ_SLACK", "LQ_DEPENDENT",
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


def lq_work(N: int, nx: int, nu: int, n: int, n_fixed: int, max_active: int) -> tuple:
    """The work arrays of :func:`active_set_lq` for ``N`` stages, ``nx`` states, ``nu``
    inputs, ``n`` variables of which ``n_fixed`` fixed, and at most ``max_active`` active
    rows (allocated once, by the caller)."""
    e = np.empty
    return (
        e((N, nx, nx)), e((N, nx, nu)), e((N + 1, nx, nx)), e((N, nu, nx)), np.zeros((N, nu, nu)),  # A B S K L
        e((nx, nx)), e((nu, nu)), e((nx, nx)), e((nx, nu)), e((nu, nu)), e((nu, nx)),  # Q R SA SB H G
        e(nx), e(nx), e(nx), e((N, nu)), e(nu),  # tmp v s kff g
        e((N + 1, nx)), e((N, nu)), e((N + 1, nx)), e((N, nu)), e((N, nx)), e(nx),  # Zs Vs gz gv c z0
        e(n), e((max_active, n)), e((max_active, max_active)), np.zeros((max_active, max_active)),  # w0 dW M Lm
        e(max_active), e(max_active), np.zeros(max_active, dtype=np.int64), e(max_active),  # lam b rows side
        e(n_fixed),  # red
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
    for j in range(n):
        d = H[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 1e-13 * (1.0 + abs(H[j, j])):
            return False
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            s = H[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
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
    the inner index; ``out`` holds the term to add to on entry."""
    n_out, m_out = out.shape
    inner = X.shape[0] if transpose_x else X.shape[1]
    for i in range(n_out):
        for j in range(m_out):
            acc = out[i, j]
            for m in range(inner):
                acc += (X[m, i] if transpose_x else X[i, m]) * Y[m, j]
            out[i, j] = acc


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
        Sk = Sall[k]
        for i in range(nx):
            for j in range(nx):
                acc = Q[i, j]
                for m in range(nx):
                    acc += A[m, i] * SA[m, j]
                for m in range(nu):
                    acc += G[m, i] * Kall[k, m, j]
                Sk[i, j] = acc
        for i in range(nx):
            for j in range(i + 1, nx):
                a = 0.5 * (Sk[i, j] + Sk[j, i])
                Sk[i, j] = Sk[j, i] = a
    return True


@jit
def _vector_pass(work):
    """The LQ solution ``Zs``, ``Vs`` for the linear terms ``gz``, ``gv``, the offsets ``c``
    and the initial state ``z0`` (all in ``work``) on the factorisation of :func:`_factor`."""
    Aall, Ball, Sall, Kall, Lall = work[:5]
    tmp, v, s, kff, g, Zs, Vs, gz, gv, c, z0 = work[11:22]
    N, nx, nu = Ball.shape
    for i in range(nx):
        s[i] = gz[N, i]
    for k in range(N - 1, -1, -1):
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
        for i in range(nx):  # v = tmp + S_{k+1} B k_k
            acc = tmp[i]
            for m in range(nx):
                bk = 0.0
                for j in range(nu):
                    bk += B[m, j] * kff[k, j]
                acc += S[i, m] * bk
            v[i] = acc
        for i in range(nx):  # s_k = gz_k + Aᵀ v
            acc = gz[k, i]
            for m in range(nx):
                acc += A[m, i] * v[m]
            s[i] = acc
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
def active_set_lq(
    P_data, q, A_data, l, u, a_indptr, a_indices, r_ptr, r_pos, r_col, var_kind, var_stage, var_comp,
    z_idx, v_idx, pz_pos, pv_pos, ax_pos, au_pos, next_pos, dyn_rows, init_rows, init_pos,
    fixed, fixed_rows, fixed_pos, candidate, tol, max_iter, w, y, Aw, work,
):  # fmt: skip
    """Solve the QP by the Riccati recursion with a small active set (module docstring).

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
    is the tuple of :func:`lq_work`. Returns ``(code, active rows, changes)``, ``code`` one
    of the ``LQ_*`` values.
    """
    N, nx = dyn_rows.shape
    for i in range(nx):  # the structure the recursion assumes, read from the data
        if A_data[init_pos[i]] != 1.0 or l[init_rows[i]] != u[init_rows[i]]:
            return LQ_NOT_STAGED, 0, 0
        for k in range(N):
            if A_data[next_pos[k, i]] != 1.0 or l[dyn_rows[k, i]] != u[dyn_rows[k, i]]:
                return LQ_NOT_STAGED, 0, 0
    if not _factor(P_data, A_data, pz_pos, pv_pos, ax_pos, au_pos, work):
        return LQ_NOT_CONVEX, 0, 0
    Zs, Vs, gz, gv, c, z0, w0, dW, M, Lm, lam, b, act, side, red = work[16:]
    max_active = lam.shape[0]
    # w0: the LQ solution without extra rows
    for k in range(N + 1):
        for i in range(nx):
            gz[k, i] = q[z_idx[k, i]]
    for k in range(N):
        for i in range(v_idx.shape[1]):
            gv[k, i] = q[v_idx[k, i]]
        for i in range(nx):
            c[k, i] = l[dyn_rows[k, i]]
    for i in range(nx):
        z0[i] = l[init_rows[i]]
    _vector_pass(work)
    _scatter(z_idx, v_idx, Zs, Vs, w0)
    r = 0
    changes = 0
    while True:
        if r > 0:  # λ from C δW λ = d − C w0 (C δW = −C H⁻¹ Cᵀ: negative definite)
            for i in range(r):
                for j in range(r):
                    M[i, j] = -_row_dot(A_data, r_ptr, r_pos, r_col, act[i], dW[j])
                bound = u[act[i]] if side[i] > 0.0 else l[act[i]]
                b[i] = -(bound - _row_dot(A_data, r_ptr, r_pos, r_col, act[i], w0))
            if not _cholesky(M, Lm, r):
                return LQ_DEPENDENT, r, changes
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
            if v - u[row] > worst_v and candidate[row]:
                worst, worst_v, worst_side = row, v - u[row], 1.0
            elif l[row] - v > worst_v and candidate[row]:
                worst, worst_v, worst_side = row, l[row] - v, -1.0
        if worst < 0:
            break
        if changes == max_iter or r == max_active:
            return LQ_NOT_SETTLED, r, changes
        changes += 1
        act[r], side[r] = worst, worst_side
        gz[:, :] = 0.0
        gv[:, :] = 0.0
        c[:, :] = 0.0
        z0[:] = 0.0
        for p in range(r_ptr[worst], r_ptr[worst + 1]):
            col = r_col[p]
            if var_kind[col] == 0:
                gz[var_stage[col], var_comp[col]] = A_data[r_pos[p]]
            elif var_kind[col] == 1:
                gv[var_stage[col], var_comp[col]] = A_data[r_pos[p]]
        _vector_pass(work)
        _scatter(z_idx, v_idx, Zs, Vs, dW[r])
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
