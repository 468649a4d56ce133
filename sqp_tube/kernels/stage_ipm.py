"""A shooting QP with second-order cones by a primal-dual interior point on its stages.

The QP in step form around an iterate: per stage ``k = 0 … N`` a vector
``v_k = [x_k, u_k, s_k]`` of the state's step (``nx``), the input's (``nu``; none at
``k = N``) and the stage's own slack variables (``ns[k]``), with

    min   Σ_k ½ v_kᵀ H0_k v_k + g0_kᵀ v_k
    s.t.  x_0 = 0,   x_{k+1} = A_k x_k + B_k u_k + d_k,
          c0r_k + R_k v_k ≥ 0              (``nr[k]`` scalar rows of stage k)
          c0c_kj + C_kj v_k ∈ 𝒦₇           (``nc[k]`` cones of dimension 7 of stage k)

Every inequality touches one stage. So each Newton system of the interior point, after the
Nesterov–Todd scaling, is an LQ problem whose stage Hessians hold the scaled constraints;
the stage's slack variables are eliminated in it (a Cholesky factor of their block), and the
LQ problem is solved by one Riccati recursion, factorised once per iteration for the
predictor (affine) and the corrector (Mehrotra) directions. The cone arithmetic (Jordan
products, scaling, step lengths, the start) is :mod:`sqp_tube.kernels.cone_qp`'s.

Layouts: the constraints' slacks ``u`` and multipliers ``z`` hold the scalar rows stage by
stage, then the cones stage by stage (7 entries each); ``lam`` (N+1, nx) the dynamics'
multipliers (``lam[k]`` of the row that defines ``x_k``, in the convention
``∇f − Σ zᵀ∇c + Σ λ_kᵀ ∇(x_k − A x − B u) = 0``).
"""

from __future__ import annotations

import numpy as np

from sqp_tube.kernels._jit import jit
from sqp_tube.kernels.cone_qp import (
    _C,
    _centering,
    _complementarity_target,
    _constraint_steps,
    _max_step,
    _scaled_target,
    _scaling,
    _start,
)  # fmt: skip
from sqp_tube.kernels.lq import _cholesky, _cholesky_solve, _take1, _take2, _take3

__all__ = [
    "stage_qp_solve", "stage_work_size", "STAGE_QP_SOLVED", "STAGE_QP_ITERATIONS", "STAGE_QP_FAILED", "NX", "NU", "NS",
]  # fmt: skip

#: The stage dimensions the kernel is compiled for (Problem 2's: ``[X, S]``, ``[U, γ]``, at most
#: 8 slack variables a stage, :mod:`sqp_tube.kernels.tube_qp`): as constants, the compiler
#: unrolls the small products (the Riccati factorisation took 15.5 µs with the dimensions
#: read from the arrays, 4.3 µs for Problem 1's hand-sized 6 × 3 one).
NX, NU, NS = 7, 4, 8

#: :func:`stage_qp_solve`'s outcomes: the tolerance met (or, where the iteration stalled,
#: within 100 times of it at its best iterate) …
STAGE_QP_SOLVED = 0
#: … its iterations used up first …
STAGE_QP_ITERATIONS = 1
#: … or a breakdown (a block not positive definite, no step left) far from it.
STAGE_QP_FAILED = 2


@jit
def _take4(f, o, n0, n1, n2, n3):
    """The next ``n0 × n1 × n2 × n3`` of ``f`` from ``o`` as a 4-D view, and the offset after it."""
    n = n0 * n1 * n2 * n3
    return f[o : o + n].reshape((n0, n1, n2, n3)), o + n


@jit
def stage_work_size(N, NR, NC, m, nk):
    """The lengths of the float and int work buffers :func:`stage_qp_solve` needs for ``N``
    stages of at most ``NR`` rows and ``NC`` cones, ``m`` constraint entries and ``nk`` cones."""
    nx, nu, nv, S1 = NX, NU, NX + NU + NS, max(NS, 1)
    nxu = nx + nu
    zeros = (
        (N + 1) * (nv + 3 * nx + S1 * S1 + S1 * nxu + 2 * nx * nx) + N * (nx * nu + 2 * nu * nu + 2 * nu * nx + nu) + 3
    )
    rest = (
        18 * m + 3 * nk * _C * _C + (N + 1) * (4 * nv + nx + nv * nv) + S1 + S1 * S1 + nx * nx + 2 * nx * nu
        + nu * nu + nx + 2 * _C
    )  # fmt: skip
    ints = (N + 1) * (NR * nv + NR + NC * _C * nv + NC * _C + 2 * nv * nv + 1) + 2 * (N + 2)
    return zeros + rest, ints


@jit
def _riccati(A, B, Hxx, Hxu, Huu, P, Kf, Lq, Qux, T1, T2, T3, Tb):
    """The backward Riccati factorisation of the LQ problem with stage Hessians ``Hxx``,
    ``Hxu``, ``Huu`` and dynamics ``A``, ``B``: the cost-to-go ``P``, the gains ``Kf``, the
    lower Cholesky factors of ``Q_uu`` (``Lq``) and ``Q_ux`` (``Qux``); ``T*``: work. False
    if a ``Q_uu`` is not positive definite."""
    N, nx, nu = B.shape[0], NX, NU
    P[N] = Hxx[N]
    for k in range(N - 1, -1, -1):
        for a in range(nx):  # T1 = P_{k+1} A_k, T2 = P_{k+1} B_k
            for b in range(nx):
                acc = 0.0
                for l in range(nx):
                    acc += P[k + 1, a, l] * A[k, l, b]
                T1[a, b] = acc
            for b in range(nu):
                acc = 0.0
                for l in range(nx):
                    acc += P[k + 1, a, l] * B[k, l, b]
                T2[a, b] = acc
        for a in range(nu):
            for b in range(nu):
                acc = Huu[k, a, b]
                for l in range(nx):
                    acc += B[k, l, a] * T2[l, b]
                Lq[k, a, b] = acc
            for b in range(nx):
                acc = Hxu[k, b, a]
                for l in range(nx):
                    acc += B[k, l, a] * T1[l, b]
                Qux[k, a, b] = acc
        if not _cholesky(Lq[k], T3, nu):
            return False
        for a in range(nu):
            for b in range(nx):
                Tb[a, b] = Qux[k, a, b]
        for b in range(nx):  # K_k = −Q_uu⁻¹ Q_ux, by columns
            _cholesky_solve(T3, nu, Tb[:, b], Tb[:, b])
        for a in range(nu):
            for b in range(a + 1):
                Lq[k, a, b] = T3[a, b]
            for b in range(nx):
                Kf[k, a, b] = -Tb[a, b]
        if k == 0:
            break
        for a in range(nx):
            for b in range(nx):
                acc = Hxx[k, a, b]
                for l in range(nx):
                    acc += A[k, l, a] * T1[l, b]
                for l in range(nu):
                    acc += Qux[k, l, a] * Kf[k, l, b]
                P[k, a, b] = acc
        for a in range(nx):
            for b in range(a):
                v = 0.5 * (P[k, a, b] + P[k, b, a])
                P[k, a, b] = v
                P[k, b, a] = v
    return True


@jit
def _nonzeros(R, nr, C, nc, rj, rn, cj, cn):
    """The columns of each row's and each cone entry's non-zero coefficients (``rj``, ``cj``)
    and their counts (``rn``, ``cn``): the rows touch few of a stage's variables."""
    nv = NX + NU + NS
    for k in range(R.shape[0]):
        for i in range(nr[k]):
            n = 0
            for j in range(nv):
                if R[k, i, j] != 0.0:
                    rj[k, i, n] = j
                    n += 1
            rn[k, i] = n
        for i in range(nc[k]):
            for a in range(_C):
                n = 0
                for j in range(nv):
                    if C[k, i, a, j] != 0.0:
                        cj[k, i, a, n] = j
                        n += 1
                cn[k, i, a] = n


@jit
def _constraint_values(v, nr, R, rj, rn, c0r, nc, C, cj, cn, c0c, roff, coff, nL, out):
    """``out`` = the rows and cones at the steps ``v`` (``c0 + R v``, ``c0 + C v``), or with
    ``c0r``/``c0c`` zero-sized arrays ``R v`` and ``C v`` alone."""
    with_c0 = c0r.shape[0] > 0
    for k in range(v.shape[0]):
        for i in range(nr[k]):
            acc = c0r[k, i] if with_c0 else 0.0
            for n in range(rn[k, i]):
                j = rj[k, i, n]
                acc += R[k, i, j] * v[k, j]
            out[roff[k] + i] = acc
        for i in range(nc[k]):
            o = nL + _C * (coff[k] + i)
            for a in range(_C):
                acc = c0c[k, i, a] if with_c0 else 0.0
                for n in range(cn[k, i, a]):
                    j = cj[k, i, a, n]
                    acc += C[k, i, a, j] * v[k, j]
                out[o + a] = acc


@jit
def _minus_transpose(gv, y, nr, R, rj, rn, nc, C, cj, cn, roff, coff, nL, out):
    """``out = gv − Rᵀ y_rows − Cᵀ y_cones``, stage by stage."""
    nv = NX + NU + NS
    for k in range(gv.shape[0]):
        for j in range(nv):
            out[k, j] = gv[k, j]
        for i in range(nr[k]):
            yi = y[roff[k] + i]
            for n in range(rn[k, i]):
                j = rj[k, i, n]
                out[k, j] -= yi * R[k, i, j]
        for i in range(nc[k]):
            o = nL + _C * (coff[k] + i)
            for a in range(_C):
                ya = y[o + a]
                for n in range(cn[k, i, a]):
                    j = cj[k, i, a, n]
                    out[k, j] -= ya * C[k, i, a, j]


@jit
def _objective(H0, g0, v):
    """``Σ_k ½ v_kᵀ H0_k v_k + g0_kᵀ v_k``."""
    f = 0.0
    nv = NX + NU + NS
    for k in range(v.shape[0]):
        for a in range(nv):
            acc = 0.5 * H0[k, a, a] * v[k, a]
            for b in range(a + 1, nv):
                acc += H0[k, a, b] * v[k, b]
            f += v[k, a] * (acc + g0[k, a])
    return f


@jit
def stage_qp_solve(
    A, B, d, H0, g0, nr, R, c0r, nc, C, c0c, ns, max_iter, tol, v, lam, u, z, info, warm, delta, fw, iw,
):  # fmt: skip
    """Interior-point iterations on the QP of the module's form; the solution in ``v``
    (N+1, nx + nu + max ns: ``[x_k, u_k, s_k]``, ``x_0 = 0``, ``u_N`` unused and zero), the
    dynamics' multipliers in ``lam`` (N+1, nx), the constraints' slacks and multipliers in
    ``u`` and ``z`` (the module's layout).

    ``warm``: start from the ``u``, ``z`` and ``lam`` passed in (the last solve's), each slack
    and multiplier at least ``delta`` (a cone's first entry ``delta`` beyond the norm of the
    others); else from the rows' values at ``v = 0`` pushed inside and the identity.
    ``info``: [status (:data:`STAGE_QP_SOLVED` …), iterations, μ, primal residual, dual
    residual, objective (of the steps, ``Σ ½ vᵀH0v + g0ᵀv``)]. ``fw``, ``iw``: the work
    buffers (float, int) of at least :func:`stage_work_size`'s lengths; every work array is a
    view of them, so that a solve allocates nothing. Returns the status."""
    N, nx, nu = B.shape[0], NX, NU
    nxu = nx + nu
    nv = nxu + NS
    if B.shape[1] != NX or B.shape[2] != NU or v.shape[1] != nv:
        raise ValueError("stage_qp_solve: the stages are not NX, NU, NS's")
    NR = R.shape[1]
    NC = C.shape[1]
    nL = 0
    nk = 0
    for k in range(N + 1):
        nL += nr[k]
        nk += nc[k]
    m = nL + _C * nk
    nmu = nL + nk
    nf, ni = stage_work_size(N, NR, NC, m, nk)
    if fw.shape[0] < nf or iw.shape[0] < ni:
        raise ValueError("stage_qp_solve: work buffers smaller than stage_work_size's")
    S1 = max(NS, 1)
    # work, carved from the buffers (no allocation): first what starts at zero
    o = 0
    dv, o = _take2(fw, o, N + 1, nv)
    req, o = _take2(fw, o, N + 1, nx)
    Ls, o = _take3(fw, o, N + 1, S1, S1)
    Y, o = _take3(fw, o, N + 1, S1, nxu)  # Hss⁻¹ H_s,xu
    Hxx, o = _take3(fw, o, N + 1, nx, nx)
    Hxu, o = _take3(fw, o, N, nx, nu)
    Huu, o = _take3(fw, o, N, nu, nu)
    P, o = _take3(fw, o, N + 1, nx, nx)
    Kf, o = _take3(fw, o, N, nu, nx)
    Lq, o = _take3(fw, o, N, nu, nu)
    Qux, o = _take3(fw, o, N, nu, nx)
    kf, o = _take2(fw, o, N, nu)
    p, o = _take2(fw, o, N + 1, nx)
    dl, o = _take2(fw, o, N + 1, nx)
    binfo, o = _take1(fw, o, 3)
    fw[:o] = 0.0
    c0, o = _take1(fw, o, m)
    c, o = _take1(fw, o, m)
    rp, o = _take1(fw, o, m)
    lmb, o = _take1(fw, o, m)
    dd, o = _take1(fw, o, m)
    tt, o = _take1(fw, o, m)
    ee, o = _take1(fw, o, m)
    We, o = _take1(fw, o, m)
    Jd, o = _take1(fw, o, m)
    duc, o = _take1(fw, o, m)
    dzc, o = _take1(fw, o, m)
    duc_a, o = _take1(fw, o, m)
    dzc_a, o = _take1(fw, o, m)
    a_, o = _take1(fw, o, m)
    b_, o = _take1(fw, o, m)
    ab, o = _take1(fw, o, m)
    bU, o = _take1(fw, o, m)
    bZ, o = _take1(fw, o, m)
    W, o = _take3(fw, o, nk, _C, _C)
    Wi, o = _take3(fw, o, nk, _C, _C)
    Mc, o = _take3(fw, o, nk, _C, _C)
    gv, o = _take2(fw, o, N + 1, nv)
    rv, o = _take2(fw, o, N + 1, nv)
    qv, o = _take2(fw, o, N + 1, nv)
    bv, o = _take2(fw, o, N + 1, nv)
    bl, o = _take2(fw, o, N + 1, nx)
    H, o = _take3(fw, o, N + 1, nv, nv)
    ys, o = _take1(fw, o, S1)
    Hs, o = _take2(fw, o, S1, S1)
    T1, o = _take2(fw, o, nx, nx)
    T2, o = _take2(fw, o, nx, nu)
    T3, o = _take2(fw, o, nu, nu)
    Tb, o = _take2(fw, o, nu, nx)
    vx, o = _take1(fw, o, nx)
    wv, o = _take2(fw, o, 2, _C)
    no_s, o = _take1(fw, o, 0)
    empty2, o = _take2(fw, o, 0, 0)
    empty3, o = _take3(fw, o, 0, 0, 0)
    rj, o = _take3(iw, 0, N + 1, NR, nv)
    rn, o = _take2(iw, o, N + 1, NR)
    cj, o = _take4(iw, o, N + 1, NC, _C, nv)
    cn, o = _take3(iw, o, N + 1, NC, _C)
    hj, o = _take3(iw, o, N + 1, nv * nv, 2)  # the cost Hessian's non-zeros
    hn, o = _take1(iw, o, N + 1)
    roff, o = _take1(iw, o, N + 2)
    coff, o = _take1(iw, o, N + 2)
    rn[:] = 0
    cn[:] = 0
    hn[:] = 0
    _nonzeros(R, nr, C, nc, rj, rn, cj, cn)
    for k in range(N + 1):
        for a in range(nv):
            for b in range(nv):
                if H0[k, a, b] != 0.0:
                    hj[k, hn[k], 0] = a
                    hj[k, hn[k], 1] = b
                    hn[k] += 1
    roff[0] = coff[0] = 0
    for k in range(N + 1):
        roff[k + 1] = roff[k] + nr[k]
        coff[k + 1] = coff[k] + nc[k]
    v[:] = 0.0
    _constraint_values(v, nr, R, rj, rn, c0r, nc, C, cj, cn, c0c, roff, coff, nL, c0)
    _start(u, z, no_s, lam, c0, nL, nk, warm, delta)
    status = 1
    it = 0
    mu = rpn = rdn = sig = 0.0
    best = np.inf
    while True:
        _constraint_values(v, nr, R, rj, rn, c0r, nc, C, cj, cn, c0c, roff, coff, nL, c)
        for k in range(N + 1):  # the cost's gradient at v
            for a in range(nv):
                gv[k, a] = g0[k, a]
            for n in range(hn[k]):
                a, b = hj[k, n, 0], hj[k, n, 1]
                gv[k, a] += H0[k, a, b] * v[k, b]
        _minus_transpose(gv, z, nr, R, rj, rn, nc, C, cj, cn, roff, coff, nL, rv)
        for k in range(N):  # the dynamics' terms, and their residuals (row k+1)
            for a in range(nx):
                acc = 0.0
                for b in range(nx):
                    acc += A[k, b, a] * lam[k + 1, b]
                rv[k, a] -= acc
                rv[k + 1, a] += lam[k + 1, a]
            for a in range(nu):
                acc = 0.0
                for b in range(nx):
                    acc += B[k, b, a] * lam[k + 1, b]
                rv[k, nx + a] -= acc
            for a in range(nx):
                acc = d[k, a] - v[k + 1, a]
                for b in range(nx):
                    acc += A[k, a, b] * v[k, b]
                for b in range(nu):
                    acc += B[k, a, b] * v[k, nx + b]
                req[k + 1, a] = acc
        rdn = 0.0  # (over the free variables: not x_0, which is data, nor u_N)
        for k in range(N + 1):
            for a in range(nx if k == 0 else 0, nx if k == N else nxu):
                rdn = max(rdn, abs(rv[k, a]))
            for a in range(nxu, nxu + ns[k]):
                rdn = max(rdn, abs(rv[k, a]))
        rpn = 0.0
        mu = 0.0
        for i in range(m):
            rp[i] = c[i] - u[i]
            rpn = max(rpn, abs(rp[i]))
            mu += u[i] * z[i]
        for k in range(1, N + 1):
            for a in range(nx):
                rpn = max(rpn, abs(req[k, a]))
        mu /= nmu
        kkt = max(rpn, rdn, mu)
        if not (rpn == rpn and rdn == rdn and mu == mu):  # (NaN, which max() can drop: the
            status = 0 if best <= 1e2 * tol else 2  # iterate is lost, the best one is the outcome)
            break
        if kkt < best:
            best = kkt
            bv[:] = v
            bl[:] = lam
            bU[:] = u
            bZ[:] = z
            binfo[0], binfo[1], binfo[2] = mu, rpn, rdn
        if rpn <= tol and rdn <= tol and mu <= tol:
            status = 0
            break
        if it >= max_iter or kkt > 1e2 * best:
            status = 0 if best <= 1e2 * tol else 1
            break
        _scaling(u, z, nL, nk, W, Wi, Mc, lmb, wv)
        # stage Hessians H0 + Rᵀ (z/u) R + Cᵀ W⁻² C, the slacks eliminated
        ok = True
        H[:] = 0.0
        for k in range(N + 1):
            for n in range(hn[k]):
                a, b = hj[k, n, 0], hj[k, n, 1]
                H[k, a, b] = H0[k, a, b]
            for i in range(nr[k]):
                r = roff[k] + i
                w = z[r] / u[r]
                for n1 in range(rn[k, i]):
                    a = rj[k, i, n1]
                    wa = w * R[k, i, a]
                    for n2 in range(rn[k, i]):
                        b = rj[k, i, n2]
                        H[k, a, b] += wa * R[k, i, b]
            for i in range(nc[k]):
                M_ = Mc[coff[k] + i]
                for e1 in range(_C):
                    for n1 in range(cn[k, i, e1]):
                        a = cj[k, i, e1, n1]
                        ca = C[k, i, e1, a]
                        for e2 in range(_C):
                            wm = M_[e1, e2] * ca
                            for n2 in range(cn[k, i, e2]):
                                b = cj[k, i, e2, n2]
                                H[k, a, b] += wm * C[k, i, e2, b]
            n_s = ns[k]
            nxu_k = nxu if k < N else nx
            if n_s > 0:
                for a in range(n_s):
                    for b in range(n_s):
                        Hs[a, b] = H[k, nxu + a, nxu + b]
                if not _cholesky(Hs, Ls[k], n_s):
                    ok = False
                    break
                for b in range(nxu_k):
                    for a in range(n_s):
                        ys[a] = H[k, nxu + a, b]
                    _cholesky_solve(Ls[k], n_s, ys, ys)
                    for a in range(n_s):
                        Y[k, a, b] = ys[a]
                for a in range(nxu_k):
                    for b in range(nxu_k):
                        acc = 0.0
                        for l in range(n_s):
                            acc += H[k, a, nxu + l] * Y[k, l, b]
                        H[k, a, b] -= acc
            for a in range(nx):
                for b in range(nx):
                    Hxx[k, a, b] = H[k, a, b]
            if k < N:
                for a in range(nx):
                    for b in range(nu):
                        Hxu[k, a, b] = H[k, a, nx + b]
                for a in range(nu):
                    for b in range(nu):
                        Huu[k, a, b] = H[k, nx + a, nx + b]
        if ok:
            ok = _riccati(A, B, Hxx, Hxu, Huu, P, Kf, Lq, Qux, T1, T2, T3, Tb)
        if not ok:
            status = 0 if best <= 1e2 * tol else 2
            break
        for phase in range(2):
            _complementarity_target(phase == 1, u, z, lmb, W, Wi, duc_a, dzc_a, sig, mu, nL, nk, dd, a_, b_, ab)
            # the LQ's linear terms q = r − Jᵀ t
            _scaled_target(u, z, rp, dd, lmb, W, Mc, nL, nk, ee, We, tt)
            _minus_transpose(rv, tt, nr, R, rj, rn, nc, C, cj, cn, roff, coff, nL, qv)
            for k in range(N + 1):  # the slacks eliminated from the linear terms: q_xu − Yᵀ q_s
                n_s = ns[k]
                nxu_k = nxu if k < N else nx
                for b in range(nxu_k):
                    acc = 0.0
                    for l in range(n_s):
                        acc += Y[k, l, b] * qv[k, nxu + l]
                    qv[k, b] -= acc
            # backward: p_N = q_N; p_k = q_x + Aᵀ(P req + p) + Q_uxᵀ k_ff
            for a in range(nx):
                p[N, a] = qv[N, a]
            for k in range(N - 1, -1, -1):
                for a in range(nx):
                    acc = p[k + 1, a]
                    for b in range(nx):
                        acc += P[k + 1, a, b] * req[k + 1, b]
                    vx[a] = acc
                for a in range(nu):
                    acc = qv[k, nx + a]
                    for b in range(nx):
                        acc += B[k, b, a] * vx[b]
                    kf[k, a] = acc
                _cholesky_solve(Lq[k], nu, kf[k], kf[k])
                for a in range(nu):
                    kf[k, a] = -kf[k, a]
                if k == 0:
                    break
                for a in range(nx):
                    acc = qv[k, a]
                    for b in range(nx):
                        acc += A[k, b, a] * vx[b]
                    for l in range(nu):
                        acc += Qux[k, l, a] * kf[k, l]
                    p[k, a] = acc
            # forward
            for a in range(nx):
                dv[0, a] = 0.0
            for k in range(N):
                for a in range(nu):
                    acc = kf[k, a]
                    for b in range(nx):
                        acc += Kf[k, a, b] * dv[k, b]
                    dv[k, nx + a] = acc
                for a in range(nx):
                    acc = req[k + 1, a]
                    for b in range(nx):
                        acc += A[k, a, b] * dv[k, b]
                    for b in range(nu):
                        acc += B[k, a, b] * dv[k, nx + b]
                    dv[k + 1, a] = acc
            for a in range(nu):
                dv[N, nx + a] = 0.0
            for k in range(1, N + 1):  # the dynamics' multipliers' steps
                for a in range(nx):
                    acc = p[k, a]
                    for b in range(nx):
                        acc += P[k, a, b] * dv[k, b]
                    dl[k, a] = -acc
            for k in range(N + 1):  # the slacks: Δs = −Hss⁻¹ q_s − Y Δxu
                n_s = ns[k]
                nxu_k = nxu if k < N else nx
                for a in range(n_s):
                    ys[a] = qv[k, nxu + a]
                _cholesky_solve(Ls[k], n_s, ys, ys)
                for a in range(n_s):
                    acc = -ys[a]
                    for b in range(nxu_k):
                        acc -= Y[k, a, b] * dv[k, b]
                    dv[k, nxu + a] = acc
                for a in range(n_s, NS):
                    dv[k, nxu + a] = 0.0
            # the constraints' steps: Δu = J Δv + r_p, Δz = t − W⁻² J Δv
            _constraint_values(dv, nr, R, rj, rn, empty2, nc, C, cj, cn, empty3, roff, coff, nL, Jd)
            _constraint_steps(Jd, rp, tt, u, z, Mc, m, nL, nk, duc, dzc)
            if phase == 0:
                sig = _centering(u, z, duc, dzc, mu, m, nL, nk, nmu, duc_a, dzc_a)
        alpha = min(1.0, 0.99 * _max_step(u, z, duc, dzc, nL, nk))
        if not alpha > 1e-10:
            status = 0 if best <= 1e2 * tol else 2
            break
        for k in range(N + 1):
            for a in range(nv):
                v[k, a] += alpha * dv[k, a]
            for a in range(nx):
                lam[k, a] += alpha * dl[k, a]
        for i in range(m):
            u[i] += alpha * duc[i]
            z[i] += alpha * dzc[i]
        it += 1
    if status != 0 or not max(rpn, rdn, mu) <= best:  # (the best iterate, not the last or a NaN one)
        v[:] = bv
        lam[:] = bl
        u[:] = bU
        z[:] = bZ
        mu, rpn, rdn = binfo[0], binfo[1], binfo[2]
    info[0] = status
    info[1] = it
    info[2] = mu
    info[3] = rpn
    info[4] = rdn
    info[5] = _objective(H0, g0, v)
    if status == 0 and not info[5] == info[5]:  # (never a non-finite solution as solved)
        status = 2
        info[0] = status
    return status
