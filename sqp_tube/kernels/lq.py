"""A shooting QP solved as its equality-constrained LQ subproblem (compiled).

A real-time iteration's QP of Problem 1 has, once the nominal state has settled towards the
reference, no active inequality: the thrust rows, the norm rows and the terminal rows all
hold with room to spare, and the exact-penalty slacks sit at zero. Its solution is then the
solution of the LQ problem that keeps only the initial-state and dynamics rows,

    min  Σ_k ½ Z_kᵀ Q_k Z_k + q_kᵀ Z_k + ½ V_kᵀ R_k V_k + r_kᵀ V_k  (+ ½ Z_Nᵀ Q_N Z_N + q_Nᵀ Z_N)
    s.t. Z_0 = z_0,   Z_{k+1} = A_k Z_k + B_k V_k + c_k,

which one backward Riccati recursion and one forward pass solve exactly. That LQ problem
with the slacks kept at ``s ≥ 0`` (their cost is linear with a non-negative coefficient, and
they couple with nothing else in the cost) is a relaxation of the QP; so when its solution
satisfies every row of the QP, it is the QP's optimum, with zero multipliers on the rows that
were left out. :func:`interior_lq` computes it, checks the rows, and returns the multipliers
in OSQP's convention (``P z + q + Aᵀ y = 0``) for the warm start of later solves.

Everything is read from the QP's own data arrays (``P_data``, ``q``, ``A_data``, ``l``,
``u``) through index maps built once (:class:`sqp_tube.ocp.interior.InteriorLQ`): the
formulas of the dynamics, the costs and the rows stay those of the linearisation kernels.
"""

from __future__ import annotations

import math

import numpy as np

from sqp_tube.kernels._jit import jit

__all__ = ["interior_lq", "lq_work", "LQ_SOLVED", "LQ_NOT_CONVEX", "LQ_ROWS_VIOLATED", "LQ_NOT_STAGED", "LQ_SLACK_COST"]

#: the LQ solution satisfies every row: it is the QP's optimum
LQ_SOLVED = 0
#: a stage's input Hessian ``R_k + B_kᵀ S_{k+1} B_k`` is not positive definite
LQ_NOT_CONVEX = 1
#: the LQ solution violates a row that the LQ problem left out: an inequality is active
LQ_ROWS_VIOLATED = 2
#: the initial-state or dynamics rows are not ``Z_0 = z_0``, ``Z_{k+1} − … = c_k`` here
LQ_NOT_STAGED = 3
#: a slack's linear cost is negative: zero is not its optimum
LQ_SLACK_COST = 4


def lq_work(N: int, nx: int, nu: int) -> tuple:
    """The work arrays of :func:`interior_lq` for ``N`` stages, ``nx`` states, ``nu``
    inputs (allocated once, by the caller)."""
    e = np.empty
    return (
        e((nx, nx)), e(nx), e((N, nu, nx)), e((N, nu)), e((N + 1, nx)), e((N, nu)), e((nx, nx)), e((nu, nu)),
        e((nx, nx)), e((nx, nu)), e((nx, nx)), e((nx, nu)), e((nu, nu)), np.zeros((nu, nu)), e((nu, nx + 1)),
        e((nu, nx + 1)), e(nx),
    )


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
def _cholesky_solve_into(H, L, rhs, out):
    """``out`` ← ``H⁻¹ rhs`` (rhs, out: (n, k)) by Cholesky, ``L`` the work factor; returns
    False if ``H`` is not (numerically) positive definite."""
    n = H.shape[0]
    for j in range(n):
        d = H[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 1e-14 * (1.0 + abs(H[j, j])):
            return False
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            s = H[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    ncol = rhs.shape[1]
    for c in range(ncol):
        for i in range(n):  # L x = b
            s = rhs[i, c]
            for k in range(i):
                s -= L[i, k] * out[k, c]
            out[i, c] = s / L[i, i]
        for i in range(n - 1, -1, -1):  # Lᵀ x = y
            s = out[i, c]
            for k in range(i + 1, n):
                s -= L[k, i] * out[k, c]
            out[i, c] = s / L[i, i]
    return True


@jit
def interior_lq(
    P_data, q, A_data, l, u, a_indptr, a_indices,
    z_idx, v_idx, pz_pos, pv_pos, ax_pos, au_pos, next_pos, dyn_rows, init_rows, init_pos,
    fixed, fixed_rows, fixed_pos, tol, w, y, Aw, work,
):  # fmt: skip
    """Solve the QP as its LQ subproblem if that is its optimum (module docstring).

    ``z_idx`` (N+1, nx), ``v_idx`` (N, nu): the state and input variables; ``pz_pos``
    (N+1, nx, nx), ``pv_pos`` (N, nu, nu): their Hessian blocks' positions in ``P_data``;
    ``ax_pos`` (N, nx, nx), ``au_pos`` (N, nx, nu), ``next_pos`` (N, nx): the positions in
    ``A_data`` of the dynamics rows' coefficients on ``Z_k``, ``V_k`` (``−A_k``, ``−B_k``) and
    ``Z_{k+1}`` (1); ``dyn_rows`` (N, nx), ``init_rows`` / ``init_pos`` (nx): the rows and the
    positions of the initial-state row's coefficients (1). ``fixed``: every other variable
    (the slacks, held at zero), ``fixed_rows`` / ``fixed_pos`` the row ``s ≥ 0`` of each and
    its coefficient's position. ``tol``: how far a row may be outside its bounds.

    Writes the primal ``w`` (n), the multipliers ``y`` (m) and ``A w`` (``Aw``, m); ``work``
    is the tuple of work arrays of :func:`lq_work`. Returns one of the ``LQ_*`` codes.
    """
    N, nx = dyn_rows.shape
    nu = v_idx.shape[1]
    # the structure the recursion assumes, read from the data (cheap: a few dozen entries)
    for i in range(nx):
        if A_data[init_pos[i]] != 1.0 or l[init_rows[i]] != u[init_rows[i]]:
            return LQ_NOT_STAGED
        for k in range(N):
            if A_data[next_pos[k, i]] != 1.0 or l[dyn_rows[k, i]] != u[dyn_rows[k, i]]:
                return LQ_NOT_STAGED
    for j in range(fixed.shape[0]):
        if q[fixed[j]] < 0.0:
            return LQ_SLACK_COST
    S, s, K, kff, Zs, Vs, Q, R, A, B, SA, SB, H, L, rhs, sol, tmp = work
    # backward: S_N = Q_N, s_N = q_N
    _sym_block(P_data, pz_pos[N], S)
    for i in range(nx):
        s[i] = q[z_idx[N, i]]
    for k in range(N - 1, -1, -1):
        for i in range(nx):
            for j in range(nx):
                A[i, j] = -A_data[ax_pos[k, i, j]]
            for j in range(nu):
                B[i, j] = -A_data[au_pos[k, i, j]]
        # SA = S A, SB = S B, tmp = S c + s
        for i in range(nx):
            for j in range(nx):
                acc = 0.0
                for m in range(nx):
                    acc += S[i, m] * A[m, j]
                SA[i, j] = acc
            for j in range(nu):
                acc = 0.0
                for m in range(nx):
                    acc += S[i, m] * B[m, j]
                SB[i, j] = acc
            acc = s[i]
            for m in range(nx):
                acc += S[i, m] * l[dyn_rows[k, m]]
            tmp[i] = acc
        _sym_block(P_data, pv_pos[k], R)
        # H = R + Bᵀ S B; rhs = [Bᵀ S A | r + Bᵀ tmp]
        for i in range(nu):
            for j in range(nu):
                acc = R[i, j]
                for m in range(nx):
                    acc += B[m, i] * SB[m, j]
                H[i, j] = acc
            for j in range(nx):
                acc = 0.0
                for m in range(nx):
                    acc += B[m, i] * SA[m, j]
                rhs[i, j] = acc
            acc = q[v_idx[k, i]]
            for m in range(nx):
                acc += B[m, i] * tmp[m]
            rhs[i, nx] = acc
        if not _cholesky_solve_into(H, L, rhs, sol):
            return LQ_NOT_CONVEX
        for i in range(nu):  # K_k = −H⁻¹ G, k_k = −H⁻¹ g
            for j in range(nx):
                K[k, i, j] = -sol[i, j]
            kff[k, i] = -sol[i, nx]
        # S_k = Q_k + Aᵀ S A + Gᵀ K_k, s_k = q_k + Aᵀ tmp + Gᵀ k_k  (G = rhs[:, :nx], g = rhs[:, nx])
        _sym_block(P_data, pz_pos[k], Q)
        for i in range(nx):
            for j in range(nx):
                acc = Q[i, j]
                for m in range(nx):
                    acc += A[m, i] * SA[m, j]
                for m in range(nu):
                    acc += rhs[m, i] * K[k, m, j]
                Q[i, j] = acc
            acc = q[z_idx[k, i]]
            for m in range(nx):
                acc += A[m, i] * tmp[m]
            for m in range(nu):
                acc += rhs[m, i] * kff[k, m]
            s[i] = acc
        for i in range(nx):
            for j in range(nx):
                S[i, j] = 0.5 * (Q[i, j] + Q[j, i])
    # forward: Z_0 = z_0, V_k = K_k Z_k + k_k, Z_{k+1} = A_k Z_k + B_k V_k + c_k
    for i in range(nx):
        Zs[0, i] = l[init_rows[i]]
    for k in range(N):
        for i in range(nu):
            acc = kff[k, i]
            for j in range(nx):
                acc += K[k, i, j] * Zs[k, j]
            Vs[k, i] = acc
        for i in range(nx):
            acc = l[dyn_rows[k, i]]
            for j in range(nx):
                acc -= A_data[ax_pos[k, i, j]] * Zs[k, j]
            for j in range(nu):
                acc -= A_data[au_pos[k, i, j]] * Vs[k, j]
            Zs[k + 1, i] = acc
    w[:] = 0.0
    for k in range(N + 1):
        for i in range(nx):
            w[z_idx[k, i]] = Zs[k, i]
    for k in range(N):
        for i in range(nu):
            w[v_idx[k, i]] = Vs[k, i]
    # every row of the QP at w
    Aw[:] = 0.0
    for c in range(w.shape[0]):
        wc = w[c]
        if wc != 0.0:
            for p in range(a_indptr[c], a_indptr[c + 1]):
                Aw[a_indices[p]] += A_data[p] * wc
    for r in range(Aw.shape[0]):
        v = Aw[r]
        if not (v >= l[r] - tol and v <= u[r] + tol):  # (NaN fails too)
            return LQ_ROWS_VIOLATED
    # multipliers: zero on the rows left out; the dynamics rows' from stationarity in Z_k
    # backwards (P z + q + Aᵀ y = 0), the slacks' rows from stationarity in the slacks
    y[:] = 0.0
    for k in range(N, -1, -1):
        _sym_block(P_data, pz_pos[k], Q)
        for i in range(nx):
            acc = q[z_idx[k, i]]
            for j in range(nx):
                acc += Q[i, j] * Zs[k, j]
            if k < N:  # the coefficient −A_k of Z_k in the rows of stage k
                for m in range(nx):
                    acc += A_data[ax_pos[k, m, i]] * y[dyn_rows[k, m]]
            tmp[i] = acc
        for i in range(nx):
            if k > 0:
                y[dyn_rows[k - 1, i]] = -tmp[i]
            else:
                y[init_rows[i]] = -tmp[i]
    for j in range(fixed.shape[0]):
        y[fixed_rows[j]] = -q[fixed[j]] / A_data[fixed_pos[j]]
    return LQ_SOLVED
