"""Problem 1's QP with exact cones by a primal-dual interior point on the stage structure.

Used by :class:`sqp_tube.ocp.cone_ipm.ConeInteriorPoint` for the cold start's problem under a
step budget (:mod:`sqp_tube.cold_start`), where a QP on Clarabel takes 0.5–0.8 ms.

The QP of one SQP iteration of the cold start's problem (design §8, exact cones) in
multiple-shooting form: steps ``x_k = ΔZ_k`` (``x_0 = 0``), ``u_k = ΔV_k`` and the scaled
slacks ``s'_k`` (k = 1 … N: the state sets; ``s'_f``: the terminal set), around an iterate
``(Z, V)`` with its dynamics linearised, ``x_{k+1} = A_k x_k + B_k u_k + d_k``
(``d_k = Φ_k(Z_k, V_k) − Z_{k+1}``). Every inequality touches one stage: the thrust rows
``(F0_k + J_k x_k + M (V_k + u_k) − αF_min)/ρ ≥ 0`` and ``(αF_max − …)/ρ ≥ 0``, the slacks
``s' ≥ 0`` and the cones ``(ς + s'_k/κ, Z_k + x_k)``, ``(σ + s'_f/κ, Z_N + x_N)``. So each
Newton system of the interior point, after the Nesterov–Todd scaling, is an LQ problem whose
stage Hessians hold the scaled constraints; the slacks are eliminated stage by stage and the
LQ problem is solved by one Riccati recursion (6 × 6 and 3 × 3 blocks), factorised once per
iteration for the predictor (affine) and the corrector (Mehrotra) directions.

A warm start takes the slacks and multipliers of the last solve (of the SQP's previous
QP), pushed into the interior by ``delta``: the multipliers of an active soft constraint
are about κ = 1e4, and from the identity the interior point spends some ten iterations
growing them (measured on paper-w2's first QPs: 24 iterations a QP cold, 14 warm).

Layouts: ``u``/``z`` hold, per stage k < N, the 3 lower and 3 upper thrust rows
(``6k … 6k+5``), then the N + 1 slack rows, then the N + 1 cones of dimension 7 (stages
1 … N, then the terminal one).
"""

from __future__ import annotations

import math

import numpy as np

from sqp_tube.kernels._jit import jit
from sqp_tube.kernels.lq import _cholesky, _cholesky_solve

__all__ = ["cone_qp_solve", "CONE_QP_SOLVED", "CONE_QP_ITERATIONS", "CONE_QP_FAILED"]

_C = 7

#: :func:`cone_qp_solve`'s outcomes: the tolerance met (or, where the iteration stalled,
#: within 100 times of it at its best iterate) …
CONE_QP_SOLVED = 0
#: … its iterations used up first …
CONE_QP_ITERATIONS = 1
#: … or a breakdown (a Riccati block not positive definite, no step left) far from it.
CONE_QP_FAILED = 2


@jit
def _jordan_step(x, d, o, dim):
    """The largest α ≤ 1e30 with ``x + α d`` in the cone (a scalar if ``dim`` is 1)."""
    if dim == 1:
        if d[o] < 0.0:
            return -x[o] / d[o]
        return 1e30
    a = d[o] * d[o]
    b = x[o] * d[o]
    cc = x[o] * x[o]
    for i in range(1, dim):
        a -= d[o + i] * d[o + i]
        b -= x[o + i] * d[o + i]
        cc -= x[o + i] * x[o + i]
    b *= 2.0
    # smallest positive root of a α² + b α + cc (cc > 0)
    if abs(a) < 1e-300:
        return -cc / b if b < 0.0 else 1e30
    disc = b * b - 4.0 * a * cc
    if disc < 0.0:
        return 1e30
    sq = math.sqrt(disc)
    q = -0.5 * (b + sq) if b >= 0.0 else -0.5 * (b - sq)
    best = 1e30
    for r in (q / a, cc / q if q != 0.0 else 1e30):
        if r > 0.0 and r < best:
            best = r
    return best


@jit
def _nt_scaling(u, z, o, W, Wi, lam, wv):
    """The Nesterov–Todd scaling ``W`` (and ``W⁻¹``) of the cone at ``o`` with ``W z = W⁻¹ u
    = λ`` (``wv``: work, shape (2, 7))."""
    a = u[o] * u[o]
    b = z[o] * z[o]
    for i in range(1, _C):
        a -= u[o + i] * u[o + i]
        b -= z[o + i] * z[o + i]
    a = math.sqrt(max(a, 1e-300))
    b = math.sqrt(max(b, 1e-300))
    eta = math.sqrt(a / b)
    dot = 0.0
    for i in range(_C):
        dot += (u[o + i] / a) * (z[o + i] / b)
    gam = math.sqrt(0.5 * (1.0 + dot))
    w = wv[0]
    w[0] = (u[o] / a + z[o] / b) / (2.0 * gam)
    for i in range(1, _C):
        w[i] = (u[o + i] / a - z[o + i] / b) / (2.0 * gam)
    den = math.sqrt(2.0 * (w[0] + 1.0))
    v = wv[1]
    v[0] = (w[0] + 1.0) / den
    for i in range(1, _C):
        v[i] = w[i] / den
    for i in range(_C):
        ji = 1.0 if i == 0 else -1.0
        for j in range(_C):
            jj = 1.0 if j == 0 else -1.0
            Jij = ji if i == j else 0.0
            W[i, j] = eta * (2.0 * v[i] * v[j] - Jij)
            Wi[i, j] = (2.0 * ji * v[i] * jj * v[j] - Jij) / eta
    for i in range(_C):
        acc = 0.0
        for j in range(_C):
            acc += W[i, j] * z[o + j]
        lam[o + i] = acc


@jit
def _cone_divide(lam, d, o, out):
    """``out = λ⁻¹ ∘ d`` (Jordan product of the second-order cone at ``o``)."""
    l0 = lam[o]
    dot = 0.0
    nrm = 0.0
    for i in range(1, _C):
        dot += lam[o + i] * d[o + i]
        nrm += lam[o + i] * lam[o + i]
    e0 = (l0 * d[o] - dot) / (l0 * l0 - nrm)
    out[o] = e0
    for i in range(1, _C):
        out[o + i] = (d[o + i] - e0 * lam[o + i]) / l0


@jit
def _cone_product(a, b, o, out):
    """``out = a ∘ b`` (Jordan product of the second-order cone at ``o``)."""
    acc = 0.0
    for i in range(_C):
        acc += a[o + i] * b[o + i]
    out[o] = acc
    for i in range(1, _C):
        out[o + i] = a[o] * b[o + i] + b[o] * a[o + i]


@jit
def _minus_jt(gx, gu, gs, v, Jt, Mt, kappa, nL, hs_a, hs_b, eliminate, out_x, out_u, out_s):
    """``(out_x, out_u, out_s) = (gx, gu, gs) − Jᵀ v``: a vector ``v`` on the constraints (the thrust
    rows, the slacks' rows, then the cones, the layout of the module) taken back to the steps
    ``x``, ``u`` and the slacks — the dual residual from the multipliers, or the Newton
    system's linear terms from the scaled right-hand side. ``eliminate``: each cone's slack,
    eliminated, moves its linear term to the state of its stage (``hs_a``, ``hs_b``)."""
    N = gu.shape[0]
    nk = N + 1
    for k in range(N + 1):
        for a in range(6):
            out_x[k, a] = gx[k, a]
    for k in range(N):
        for a in range(3):
            out_u[k, a] = gu[k, a]
    for j in range(nk):
        out_s[j] = gs[j] - v[6 * N + j]
    for k in range(N):
        for a in range(3):
            w = v[6 * k + a] - v[6 * k + 3 + a]
            out_u[k, a] -= w * Mt[a]
            for b in range(6):
                out_x[k, b] -= w * Jt[k, a, b]
    for i in range(nk):
        o = nL + _C * i
        kk = i + 1 if i < N else N
        out_s[i] -= v[o] / kappa
        for b in range(6):
            out_x[kk, b] -= v[o + 1 + b]
        if eliminate:
            for b in range(6):
                out_x[kk, b] -= hs_b[i, b] * out_s[i] / hs_a[i]


@jit
def _max_step(u, z, du, dz, nL, nk):
    """The largest step (at most 1e30) along ``(du, dz)`` that keeps ``u`` and ``z`` in their
    cones (``nL`` scalar rows, then ``nk`` cones)."""
    alpha = 1e30
    for i in range(nL):
        alpha = min(alpha, _jordan_step(u, du, i, 1), _jordan_step(z, dz, i, 1))
    for i in range(nk):
        o = nL + _C * i
        alpha = min(alpha, _jordan_step(u, du, o, _C), _jordan_step(z, dz, o, _C))
    return alpha


@jit
def _scaling(u, z, nL, nk, W, Wi, Mc, lmb, wv):
    """The scaled point ``λ`` (a scalar row's ``√(u z)``; a cone's ``W z``) and each cone's
    Nesterov–Todd ``W``, ``W⁻¹`` and ``W⁻² = W⁻¹ W⁻¹`` (``nL`` scalar rows, then ``nk``
    cones; ``wv``: work). (A closed form of ``W⁻²`` in the scaling's ``v`` cancels terms of
    the size of ``‖v‖⁴``: it reached NaN on a QP where this product does not.)"""
    for i in range(nL):
        lmb[i] = math.sqrt(u[i] * z[i])
    for i in range(nk):
        _nt_scaling(u, z, nL + _C * i, W[i], Wi[i], lmb, wv)
        for a in range(_C):
            for b in range(_C):
                acc = 0.0
                for l in range(_C):
                    acc += Wi[i, a, l] * Wi[i, l, b]
                Mc[i, a, b] = acc


@jit
def _complementarity_target(corrector, u, z, lmb, W, Wi, du_a, dz_a, sig, mu, nL, nk, dd, a_, b_, ab):
    """``dd``, the right-hand side of the linearised complementarity: the predictor's
    ``−λ∘λ``, or the corrector's ``−λ∘λ − (W⁻¹Δu_a)∘(WΔz_a) + σμe`` (Mehrotra) from the
    predictor's steps ``du_a``, ``dz_a`` (``a_``, ``b_``, ``ab``: work)."""
    if not corrector:
        for i in range(nL):
            dd[i] = -u[i] * z[i]
        for i in range(nk):
            o = nL + _C * i
            _cone_product(lmb, lmb, o, dd)
            for b in range(_C):
                dd[o + b] = -dd[o + b]
        return
    for i in range(nL):
        dd[i] = -u[i] * z[i] - du_a[i] * dz_a[i] + sig * mu
    for i in range(nk):
        o = nL + _C * i
        for a in range(_C):
            acc1 = 0.0
            acc2 = 0.0
            for b in range(_C):
                acc1 += Wi[i, a, b] * du_a[o + b]
                acc2 += W[i, a, b] * dz_a[o + b]
            a_[o + a] = acc1
            b_[o + a] = acc2
        _cone_product(a_, b_, o, ab)
        _cone_product(lmb, lmb, o, dd)
        for b in range(_C):
            dd[o + b] = -dd[o + b] - ab[o + b]
        dd[o] += sig * mu


@jit
def _scaled_target(u, z, rp, dd, lmb, W, Mc, nL, nk, ee, We, tt):
    """``tt = W⁻²(−r_p + W e)``, ``e = λ⁻¹∘d`` (a scalar row's ``(−z r_p + d)/u``): the
    Newton system's linear terms are ``r − Jᵀ tt`` (``ee``, ``We``: work)."""
    for i in range(nL):
        tt[i] = (-z[i] * rp[i] + dd[i]) / u[i]
    for i in range(nk):
        o = nL + _C * i
        _cone_divide(lmb, dd, o, ee)
        for a in range(_C):
            acc = 0.0
            for b in range(_C):
                acc += W[i, a, b] * ee[o + b]
            We[o + a] = acc
        for a in range(_C):
            acc = 0.0
            for b in range(_C):
                acc += Mc[i, a, b] * (-rp[o + b] + We[o + b])
            tt[o + a] = acc


@jit
def _constraint_steps(Jd, rp, tt, u, z, Mc, m, nL, nk, duc, dzc):
    """The constraints' slack and multiplier steps from ``Jd = J Δw``: ``Δu = J Δw + r_p``,
    ``Δz = tt − W⁻² J Δw``. (Δu from the linearised rows: with weights z/u up to 1e8 near the
    solution, Δu from the complementarity loses the rows' consistency, measured.)"""
    for i in range(m):
        duc[i] = Jd[i] + rp[i]
    for i in range(nL):
        dzc[i] = tt[i] - z[i] / u[i] * Jd[i]
    for i in range(nk):
        o = nL + _C * i
        for a in range(_C):
            acc = 0.0
            for b in range(_C):
                acc += Mc[i, a, b] * Jd[o + b]
            dzc[o + a] = tt[o + a] - acc


@jit
def _centering(u, z, duc, dzc, mu, m, nL, nk, nmu, duc_a, dzc_a):
    """After the predictor: Mehrotra's centring ``σ = (μ_a/μ)³`` (at most 1), ``μ_a`` at the
    predictor's longest step (``m`` entries: ``nL`` scalar rows, then ``nk`` cones, ``nmu``
    complementarity pairs); the predictor's steps kept in ``duc_a``, ``dzc_a``."""
    alpha = min(1.0, _max_step(u, z, duc, dzc, nL, nk))
    mu_a = 0.0
    for i in range(m):
        mu_a += (u[i] + alpha * duc[i]) * (z[i] + alpha * dzc[i])
    mu_a /= nmu
    for i in range(m):
        duc_a[i] = duc[i]
        dzc_a[i] = dzc[i]
    return min(1.0, (mu_a / mu) ** 3)


@jit
def _start(u, z, s, lam, c0, nL, nk, warm, delta):
    """The starting slacks and multipliers: with ``warm`` the last solve's (``s``, ``u``, ``z``,
    ``lam`` as passed in), each at least ``delta`` (a cone's first entry ``delta`` beyond the
    norm of the others); else the slacks ``u`` at the constraints' values at the step 0
    (``c0``) pushed inside, ``z`` at the identity, ``s`` and ``lam`` at zero."""
    if warm:  # the last QP's slacks and multipliers, pushed into the interior
        for i in range(nL):
            u[i] = max(u[i], delta)
            z[i] = max(z[i], delta)
        for i in range(nk):
            o = nL + _C * i
            nu_ = 0.0
            nz_ = 0.0
            for b in range(1, _C):
                nu_ += u[o + b] * u[o + b]
                nz_ += z[o + b] * z[o + b]
            u[o] = max(u[o], math.sqrt(nu_) + delta)
            z[o] = max(z[o], math.sqrt(nz_) + delta)
    else:
        s[:] = 0.0
        lam[:] = 0.0
        for i in range(nL):
            u[i] = max(c0[i], 1.0)
            z[i] = 1.0
        for i in range(nk):
            o = nL + _C * i
            nrm = 0.0
            for b in range(1, _C):
                u[o + b] = c0[o + b]
                nrm += c0[o + b] * c0[o + b]
            u[o] = max(c0[o], math.sqrt(nrm) + 1.0)
            z[o] = 1.0
            for b in range(1, _C):
                z[o + b] = 0.0


@jit
def _riccati_factor(A, B, Hxx, Hxu, Huu, P, Kf, Lq, QuxS, T66, T63, T33, Tb):
    """The backward Riccati factorisation of the Newton system's LQ problem (stage Hessians
    ``Hxx``, ``Hxu``, ``Huu``; dynamics ``A``, ``B``): the cost-to-go ``P``, the gains ``Kf``
    and the factors of ``Q_uu`` (``Lq``; the active-set solve's Cholesky,
    :mod:`sqp_tube.kernels.lq`) with ``Q_ux`` (``QuxS``); ``T*``: work. False if a ``Q_uu`` is
    not positive definite."""
    N = A.shape[0]
    for a in range(6):
        for b in range(6):
            P[N, a, b] = Hxx[N, a, b]
    for k in range(N - 1, -1, -1):
        # T = P_{k+1} A_k (6×6), T63 = P_{k+1} B_k
        for a in range(6):
            for b in range(6):
                acc = 0.0
                for l in range(6):
                    acc += P[k + 1, a, l] * A[k, l, b]
                T66[a, b] = acc
            for b in range(3):
                acc = 0.0
                for l in range(6):
                    acc += P[k + 1, a, l] * B[k, l, b]
                T63[a, b] = acc
        for a in range(3):
            for b in range(3):
                acc = Huu[k, a, b]
                for l in range(6):
                    acc += B[k, l, a] * T63[l, b]
                Lq[k, a, b] = acc
            for b in range(6):
                acc = Hxu[k, b, a]
                for l in range(6):
                    acc += B[k, l, a] * T66[l, b]
                QuxS[k, a, b] = acc
        if not _cholesky(Lq[k], T33, 3):
            return False
        for a in range(3):
            for b in range(6):
                Tb[a, b] = QuxS[k, a, b]
        for b in range(6):  # K_k = −Q_uu⁻¹ Q_ux, by columns
            _cholesky_solve(T33, 3, Tb[:, b], Tb[:, b])
        for a in range(3):
            for b in range(a + 1):
                Lq[k, a, b] = T33[a, b]  # (the factor: its lower triangle)
            for b in range(6):
                Kf[k, a, b] = -Tb[a, b]
        if k == 0:
            break
        for a in range(6):
            for b in range(6):
                acc = Hxx[k, a, b]
                for l in range(6):
                    acc += A[k, l, a] * T66[l, b]
                for l in range(3):
                    acc += QuxS[k, l, a] * Kf[k, l, b]
                P[k, a, b] = acc
        for a in range(6):  # (symmetrise)
            for b in range(a):
                v = 0.5 * (P[k, a, b] + P[k, b, a])
                P[k, a, b] = v
                P[k, b, a] = v
    return True


@jit
def _copy_iterate(x, uu, s, u, z, lam, to_x, to_uu, to_s, to_u, to_z, to_lam):
    """The iterate (steps, slacks, the constraints' slacks and multipliers, the dynamics'
    multipliers) copied into the ``to_*`` arrays: the best one kept, or restored."""
    to_x[:] = x
    to_uu[:] = uu
    to_s[:] = s
    to_u[:] = u
    to_z[:] = z
    to_lam[:] = lam


@jit
def _objective(Z, V, x, uu, s, Q, R, Qf, dt, l2k):
    """The QP's objective at the step ``(x, uu)`` and the slacks ``s``."""
    N = V.shape[0]
    nk = N + 1
    f = 0.0
    for k in range(1, N + 1):
        Wm = Q if k < N else Qf
        wk = dt if k < N else 0.5
        for a in range(6):
            for b in range(6):
                f += wk * (Z[k, a] + x[k, a]) * Wm[a, b] * (Z[k, b] + x[k, b])
    for k in range(N):
        for a in range(3):
            for b in range(3):
                f += dt * (V[k, a] + uu[k, a]) * R[a, b] * (V[k, b] + uu[k, b])
    for j in range(nk):
        f += s[j] + l2k * s[j] * s[j]
    return f


@jit
def cone_qp_solve(
    Z, V, A, B, d, F0, JF, m_diag, f_lo, f_hi, Q, R, Qf, dt, varsigma, sigma, kappa, l2, max_iter, tol,
    x, uu, s, u, z, lam, info, warm, delta,
):  # fmt: skip
    """Interior-point iterations on the QP around ``(Z, V)`` (see the module); the solution
    in ``x`` (N+1, 6; ``x[0] = 0``), ``uu`` (N, 3), ``s`` (N+1: the scaled slacks, the
    terminal one last), the constraints' slacks and multipliers in ``u``, ``z`` and the
    dynamics' multipliers in ``lam`` (N+1, 6; ``lam[k]`` of the row that defines ``x_k``).

    ``warm``: start from the ``s``, ``u``, ``z`` and ``lam`` passed in (the last solve's),
    each slack and multiplier at least ``delta`` (a cone's first entry ``delta`` beyond the
    norm of the others); else from zero steps and slacks at the identity.
    ``info``: [status (:data:`CONE_QP_SOLVED`, :data:`CONE_QP_ITERATIONS`,
    :data:`CONE_QP_FAILED`), iterations, μ, primal residual, dual residual, objective].
    Returns the status."""
    N = V.shape[0]
    nL = 6 * N + N + 1  # scalar rows
    nk = N + 1
    m = nL + _C * nk
    nu = nL + nk
    l2k = l2 / (kappa * kappa)
    rho = np.empty(3)
    for a in range(3):
        rho[a] = 0.5 * (f_hi[a] - f_lo[a])
    # the constraint data: thrust rows per stage (value at the step 0 and gradient rows)
    Jt = np.zeros((N, 3, 6))  # ∂/∂x_k of the lower rows (÷ρ); the upper rows are their negatives
    Mt = np.empty(3)  # ∂/∂u_k (÷ρ), diagonal
    c0 = np.empty(m)  # the constraints at the step 0 (x = 0, u = 0, s' = 0)
    for a in range(3):
        Mt[a] = m_diag[a] / rho[a]
    for k in range(N):
        for a in range(3):
            phi = F0[k, a] + m_diag[a] * V[k, a]
            c0[6 * k + a] = (phi - f_lo[a]) / rho[a]
            c0[6 * k + 3 + a] = (f_hi[a] - phi) / rho[a]
            if k > 0:
                for b in range(6):
                    Jt[k, a, b] = JF[k, a, b] / rho[a]
    for j in range(nk):
        c0[6 * N + j] = 0.0
    for i in range(nk):
        o = nL + _C * i
        kk = i + 1 if i < N else N
        c0[o] = varsigma if i < N else sigma
        for b in range(6):
            c0[o + 1 + b] = Z[kk, b]
    # work
    c = np.empty(m)
    rp = np.empty(m)
    W = np.empty((nk, _C, _C))
    Wi = np.empty((nk, _C, _C))
    Mc = np.empty((nk, _C, _C))
    lmb = np.empty(m)
    dd = np.empty(m)
    tt = np.empty(m)
    ee = np.empty(m)
    We = np.empty(m)
    gx = np.zeros((N + 1, 6))  # the cost's gradient at the current point
    gu = np.zeros((N, 3))
    gs = np.zeros(nk)
    rx = np.zeros((N + 1, 6))  # dual residuals
    ru = np.zeros((N, 3))
    rs = np.zeros(nk)
    req = np.zeros((N + 1, 6))  # dynamics residuals: A x + B u + d − x_{k+1} (row k+1)
    Hxx = np.zeros((N + 1, 6, 6))
    Hxu = np.zeros((N, 6, 3))
    Huu = np.zeros((N, 3, 3))
    hs_a = np.zeros(nk)  # the eliminated slack: its diagonal …
    hs_b = np.zeros((nk, 6))  # … and its coupling to x (stage of its cone)
    P = np.zeros((N + 1, 6, 6))
    Kf = np.zeros((N, 3, 6))
    Lq = np.zeros((N, 3, 3))  # Quu (factored)
    QuxS = np.zeros((N, 3, 6))
    kf = np.zeros((N, 3))
    p = np.zeros((N + 1, 6))
    qx = np.zeros((N + 1, 6))
    qu = np.zeros((N, 3))
    qs = np.zeros(nk)
    dx = np.zeros((N + 1, 6))
    du = np.zeros((N, 3))
    ds = np.zeros(nk)
    dl = np.zeros((N + 1, 6))
    Jd = np.empty(m)
    duc = np.empty(m)
    dzc = np.empty(m)
    duc_a = np.empty(m)
    dzc_a = np.empty(m)
    a_ = np.empty(m)
    b_ = np.empty(m)
    ab = np.empty(m)
    T66 = np.empty((6, 6))
    T63 = np.empty((6, 3))
    T33 = np.empty((3, 3))
    Tb = np.empty((3, 6))
    v6 = np.empty(6)
    wv = np.empty((2, _C))
    # start: x, u, s' at zero, u (slacks) pushed inside, z at the identity
    x[:] = 0.0
    uu[:] = 0.0
    _start(u, z, s, lam, c0, nL, nk, warm, delta)
    status = 1
    it = 0
    mu = rpn = rdn = sig = 0.0
    # the best iterate so far by max(primal, dual, μ): where the iteration stalls or breaks
    # down near μ = 1e-7 (measured), it ends there
    best = np.inf
    bx, bu, bs = x.copy(), uu.copy(), s.copy()
    bU, bZ, bl = u.copy(), z.copy(), lam.copy()
    binfo = np.zeros(3)
    while True:
        # constraints at the current point: c = c0 + J w
        for k in range(N):
            for a in range(3):
                acc = Mt[a] * uu[k, a]
                for b in range(6):
                    acc += Jt[k, a, b] * x[k, b]
                c[6 * k + a] = c0[6 * k + a] + acc
                c[6 * k + 3 + a] = c0[6 * k + 3 + a] - acc
        for j in range(nk):
            c[6 * N + j] = s[j]
        for i in range(nk):
            o = nL + _C * i
            kk = i + 1 if i < N else N
            c[o] = c0[o] + s[i] / kappa
            for b in range(6):
                c[o + 1 + b] = c0[o + 1 + b] + x[kk, b]
        # the cost's gradient at the current point
        for k in range(1, N + 1):
            Wm = Q if k < N else Qf
            wk = 2.0 * dt if k < N else 1.0
            for a in range(6):
                acc = 0.0
                for b in range(6):
                    acc += Wm[a, b] * (Z[k, b] + x[k, b])
                gx[k, a] = wk * acc
        for k in range(N):
            for a in range(3):
                acc = 0.0
                for b in range(3):
                    acc += R[a, b] * (V[k, b] + uu[k, b])
                gu[k, a] = 2.0 * dt * acc
        for j in range(nk):
            gs[j] = 1.0 + 2.0 * l2k * s[j]
        # dual residuals r = ∇f − Jᵀz − (dynamics)ᵀλ; λ[k+1] of x_{k+1} = A x_k + B u_k + d_k
        _minus_jt(gx, gu, gs, z, Jt, Mt, kappa, nL, hs_a, hs_b, False, rx, ru, rs)
        for k in range(N):  # −(A_kᵀ λ_{k+1}), −(B_kᵀ λ_{k+1}), +λ_{k+1} on x_{k+1}
            for a in range(6):
                acc = 0.0
                for b in range(6):
                    acc += A[k, b, a] * lam[k + 1, b]
                rx[k, a] -= acc
                rx[k + 1, a] += lam[k + 1, a]
            for a in range(3):
                acc = 0.0
                for b in range(6):
                    acc += B[k, b, a] * lam[k + 1, b]
                ru[k, a] -= acc
        for k in range(N):
            for a in range(6):
                acc = d[k, a] - x[k + 1, a]
                for b in range(6):
                    acc += A[k, a, b] * x[k, b]
                for b in range(3):
                    acc += B[k, a, b] * uu[k, b]
                req[k + 1, a] = acc
        rdn = 0.0
        for k in range(1, N + 1):
            for a in range(6):
                rdn = max(rdn, abs(rx[k, a]))
        for k in range(N):
            for a in range(3):
                rdn = max(rdn, abs(ru[k, a]))
        for j in range(nk):
            rdn = max(rdn, abs(rs[j]))
        rpn = 0.0
        mu = 0.0
        for i in range(m):
            rp[i] = c[i] - u[i]
            rpn = max(rpn, abs(rp[i]))
            mu += u[i] * z[i]
        for k in range(1, N + 1):
            for a in range(6):
                rpn = max(rpn, abs(req[k, a]))
        mu /= nu
        kkt = max(rpn, rdn, mu)
        if not (rpn == rpn and rdn == rdn and mu == mu):  # (NaN, which max() can drop)
            kkt = np.inf
        if kkt < best:
            best = kkt
            _copy_iterate(x, uu, s, u, z, lam, bx, bu, bs, bU, bZ, bl)
            binfo[0], binfo[1], binfo[2] = mu, rpn, rdn
        if rpn <= tol and rdn <= tol and mu <= tol:
            status = 0
            break
        if it >= max_iter or kkt > 1e2 * best:  # (used up, or it went back a long way)
            status = 0 if best <= 1e2 * tol else 1
            break
        _scaling(u, z, nL, nk, W, Wi, Mc, lmb, wv)
        # the stage Hessians H + Jᵀ W⁻² J, the slacks eliminated
        Hxx[:] = 0.0
        Hxu[:] = 0.0
        Huu[:] = 0.0
        for k in range(1, N + 1):
            Wm = Q if k < N else Qf
            wk = 2.0 * dt if k < N else 1.0
            for a in range(6):
                for b in range(6):
                    Hxx[k, a, b] = wk * Wm[a, b]
        for k in range(N):
            for a in range(3):
                for b in range(3):
                    Huu[k, a, b] = 2.0 * dt * R[a, b]
                w = z[6 * k + a] / u[6 * k + a] + z[6 * k + 3 + a] / u[6 * k + 3 + a]
                Huu[k, a, a] += w * Mt[a] * Mt[a]
                for b in range(6):
                    Hxu[k, b, a] += w * Jt[k, a, b] * Mt[a]
                    for e in range(6):
                        Hxx[k, b, e] += w * Jt[k, a, b] * Jt[k, a, e]
        for i in range(nk):
            kk = i + 1 if i < N else N
            M_ = Mc[i]
            aa = M_[0, 0] / (kappa * kappa) + 2.0 * l2k + z[6 * N + i] / u[6 * N + i]
            hs_a[i] = aa
            for b in range(6):
                hs_b[i, b] = M_[1 + b, 0] / kappa
            for a in range(6):
                for b in range(6):
                    Hxx[kk, a, b] += M_[1 + a, 1 + b] - hs_b[i, a] * hs_b[i, b] / aa
        # Riccati factorisation (backward): P_k, K_k, Quu_k
        ok = _riccati_factor(A, B, Hxx, Hxu, Huu, P, Kf, Lq, QuxS, T66, T63, T33, Tb)
        if not ok:
            status = 0 if best <= 1e2 * tol else 2
            break
        for phase in range(2):
            _complementarity_target(phase == 1, u, z, lmb, W, Wi, duc_a, dzc_a, sig, mu, nL, nk, dd, a_, b_, ab)
            # the LQ's linear terms ĝ = r − Jᵀ t
            _scaled_target(u, z, rp, dd, lmb, W, Mc, nL, nk, ee, We, tt)
            _minus_jt(rx, ru, rs, tt, Jt, Mt, kappa, nL, hs_a, hs_b, True, qx, qu, qs)
            # backward: p_N = q_N; p_k = q_x + Aᵀ(P d̂ + p) + Q_uxᵀ k_ff, with d̂ = r_eq (the
            # step's dynamics: Δx_{k+1} = A Δx + B Δu + req)
            for a in range(6):
                p[N, a] = qx[N, a]
            for k in range(N - 1, -1, -1):
                for a in range(6):
                    acc = p[k + 1, a]
                    for b in range(6):
                        acc += P[k + 1, a, b] * req[k + 1, b]
                    v6[a] = acc
                for a in range(3):
                    acc = qu[k, a]
                    for b in range(6):
                        acc += B[k, b, a] * v6[b]
                    kf[k, a] = acc
                # k_ff = −Quu⁻¹ (q_u + Bᵀ(P d̂ + p))
                _cholesky_solve(Lq[k], 3, kf[k], kf[k])
                for a in range(3):
                    kf[k, a] = -kf[k, a]
                if k == 0:
                    break
                for a in range(6):
                    acc = qx[k, a]
                    for b in range(6):
                        acc += A[k, b, a] * v6[b]
                    for l in range(3):
                        acc += QuxS[k, l, a] * kf[k, l]
                    p[k, a] = acc
            # forward
            for a in range(6):
                dx[0, a] = 0.0
            for k in range(N):
                for a in range(3):
                    acc = kf[k, a]
                    for b in range(6):
                        acc += Kf[k, a, b] * dx[k, b]
                    du[k, a] = acc
                for a in range(6):
                    acc = req[k + 1, a]
                    for b in range(6):
                        acc += A[k, a, b] * dx[k, b]
                    for b in range(3):
                        acc += B[k, a, b] * du[k, b]
                    dx[k + 1, a] = acc
            for k in range(1, N + 1):  # the dynamics' multipliers' steps: ∇V_k at Δx_k
                for a in range(6):
                    acc = p[k, a]
                    for b in range(6):
                        acc += P[k, a, b] * dx[k, b]
                    dl[k, a] = -acc
            for i in range(nk):
                kk = i + 1 if i < N else N
                acc = -qs[i]
                for b in range(6):
                    acc -= hs_b[i, b] * dx[kk, b]
                ds[i] = acc / hs_a[i]
            # the constraints' steps: Δu = J Δw + r_p, Δz = t − W⁻² J Δw
            for k in range(N):
                for a in range(3):
                    acc = Mt[a] * du[k, a]
                    for b in range(6):
                        acc += Jt[k, a, b] * dx[k, b]
                    Jd[6 * k + a] = acc
                    Jd[6 * k + 3 + a] = -acc
            for j in range(nk):
                Jd[6 * N + j] = ds[j]
            for i in range(nk):
                o = nL + _C * i
                kk = i + 1 if i < N else N
                Jd[o] = ds[i] / kappa
                for b in range(6):
                    Jd[o + 1 + b] = dx[kk, b]
            _constraint_steps(Jd, rp, tt, u, z, Mc, m, nL, nk, duc, dzc)
            if phase == 0:
                sig = _centering(u, z, duc, dzc, mu, m, nL, nk, nu, duc_a, dzc_a)
        alpha = min(1.0, 0.99 * _max_step(u, z, duc, dzc, nL, nk))
        if not alpha > 1e-10:  # (no progress left, or NaN)
            status = 0 if best <= 1e2 * tol else 2
            break
        for k in range(N + 1):
            for a in range(6):
                x[k, a] += alpha * dx[k, a]
                lam[k, a] += alpha * dl[k, a]
        for k in range(N):
            for a in range(3):
                uu[k, a] += alpha * du[k, a]
        for j in range(nk):
            s[j] += alpha * ds[j]
        for i in range(m):
            u[i] += alpha * duc[i]
            z[i] += alpha * dzc[i]
        it += 1
    if status != 0 or not max(rpn, rdn, mu) <= best:  # (the best iterate, not the last or a NaN one)
        _copy_iterate(bx, bu, bs, bU, bZ, bl, x, uu, s, u, z, lam)
        mu, rpn, rdn = binfo[0], binfo[1], binfo[2]
    f = _objective(Z, V, x, uu, s, Q, R, Qf, dt, l2k)
    info[0] = status
    info[1] = it
    info[2] = mu
    info[3] = rpn
    info[4] = rdn
    info[5] = f
    return status
