"""Problem 2's QP with exact cones in the stage form of :mod:`sqp_tube.kernels.stage_ipm`.

The QP of a real-time iteration of Problem 2 (design §9, ``norm_mode="soc"``, ``Q̄ = I``)
around its linearisation point ``ŵ``, in steps ``v_k = [x_k, u_k, s_k]``:

* ``x_k`` (7): the steps of ``X_k`` (slots 0–5) and ``S_k`` (6); ``x_0 = 0`` at the measured
  ``X̃_e(t0)`` and ``S(t0)``;
* ``u_k`` (4, k < N): of ``U_k`` (7–9) and ``γ_k`` (10);
* ``s_k``: the scaled slacks of the tube's and the set's cones (11, 12; k ≥ 1) and, at
  ``k = N``, the terminal equality's ``t = p + n`` (13–18). The QP's ``X_N − Z̄_N = (p − n)/κ``
  with ``p, n ≥ 0`` and the cost ``p + n + l2 (p² + n²)/κ²`` is, at its optimum (one of each
  pair at zero), ``|X_N − Z̄_N| ≤ t/κ`` with the cost ``t + l2 t²/κ²``: two rows a component.

Rows of a stage (``≥ 0``; thrust rows over their half-range ``ρ``, as Problem 1's):

* k < N: the thrust rows' lower and upper sides (0–5), ``γ̄ − γ`` (6);
* 1 ≤ k < N then: ``S ≥ 0``, ``S̄ − S ≥ 0`` (7, 8), the two slacks ``≥ 0`` (9, 10);
* k = N: ``S ≥ 0``, ``S̄ − S`` (0, 1), the slacks (2, 3), the terminal rows ``t/κ − e``
  (4–9) and ``t/κ + e`` (10–15), ``e = X_N − Z̄_N``, and ``t ≥ 0`` (16–21): implied by the
  two before, but the scaled ``t`` needs a row of its own scale (without it the first
  Newton step moves ``t`` by ``1/(2 l2/κ²)``, and the iteration does not recover).

Cones of a stage (k ≥ 1): ``(S_k − μ_k + s_tube/κ, X_k − Z̄_k)`` and
``(c + s_set/κ, X_k − Z̄_N)``.
"""

from __future__ import annotations

from sqp_tube.kernels._jit import jit
from sqp_tube.kernels.stage_ipm import NS, NU, NX

__all__ = ["NX", "NU", "NV", "NR", "NC", "X_SLOT", "S_SLOT", "U_SLOT", "G_SLOT", "TUBE_SLOT", "SET_SLOT", "T_SLOT",
           "tube_qp_data", "tube_qp_constant"]  # fmt: skip

NV = NX + NU + NS
#: The most scalar rows (stage N2's) and cones (stages 1 … N2) of a stage.
NR, NC = 22, 2
X_SLOT, S_SLOT, U_SLOT, G_SLOT = 0, 6, 7, 10
TUBE_SLOT, SET_SLOT, T_SLOT = 11, 12, 13


@jit
def tube_qp_constant(N, md, rho, kappa, nr, ns, nc, R, C):
    """The stages' counts and the coefficients that do not change (``R``'s thrust rows on
    the states excepted: :func:`tube_qp_data` writes them)."""
    R[:] = 0.0
    C[:] = 0.0
    for k in range(N + 1):
        if k < N:
            for a in range(3):
                R[k, a, U_SLOT + a] = md[a] / rho[a]
                R[k, 3 + a, U_SLOT + a] = -md[a] / rho[a]
            R[k, 6, G_SLOT] = -1.0
        o = 0 if k == N else 7
        if k == 0:
            nr[k], ns[k], nc[k] = 7, 0, 0
            continue
        R[k, o, S_SLOT] = 1.0
        R[k, o + 1, S_SLOT] = -1.0
        R[k, o + 2, TUBE_SLOT] = 1.0
        R[k, o + 3, SET_SLOT] = 1.0
        nr[k], ns[k], nc[k] = o + 4, 2, 2
        C[k, 0, 0, S_SLOT] = 1.0
        C[k, 0, 0, TUBE_SLOT] = 1.0 / kappa
        C[k, 1, 0, SET_SLOT] = 1.0 / kappa
        for i in range(6):
            C[k, 0, 1 + i, X_SLOT + i] = 1.0
            C[k, 1, 1 + i, X_SLOT + i] = 1.0
        if k == N:
            for i in range(6):
                R[k, 4 + i, T_SLOT + i] = 1.0 / kappa
                R[k, 4 + i, X_SLOT + i] = -1.0
                R[k, 10 + i, T_SLOT + i] = 1.0 / kappa
                R[k, 10 + i, X_SLOT + i] = 1.0
                R[k, 16 + i, T_SLOT + i] = 1.0
            nr[k] = 22
            ns[k] = 8


@jit
def tube_qp_data(
    w, q, src, n_src, x0, s0, H0, Xh, Xn, Ad, Bd, F0, J, F0_x0, md, f_lo, f_hi, rho, dt, S_max, gamma_max,
    mu, c_set, kappa, z_bar, vhat, A, B, d, g0, R, c0r, c0c,
):  # fmt: skip
    """This QP's data: the point ``vhat`` (stage layout, from the problem's iterate ``w``
    through the index map ``src``, the terminal ``t`` as ``p + n`` with ``n`` at ``n_src``;
    ``x_0 = [x0, s0]``), the dynamics ``A``, ``B``, ``d`` (``d_0`` with the measured ``x0`` in
    place of the linearisation point ``Xh[0]``), the cost's gradient ``g0 = H0 vhat + q`` at
    it, the thrust rows' state coefficients in ``R`` and the rows' and cones' values there
    (``c0r``, ``c0c``)."""
    N = Ad.shape[0]
    nv = vhat.shape[1]
    for k in range(N + 1):
        for j in range(nv):
            i = src[k, j]
            vhat[k, j] = w[i] if i >= 0 else 0.0
            g0[k, j] = q[i] if i >= 0 else 0.0
    for i in range(6):
        vhat[0, X_SLOT + i] = x0[i]
        vhat[N, T_SLOT + i] += w[n_src[i]]
    vhat[0, S_SLOT] = s0
    for k in range(N + 1):
        for a in range(nv):
            acc = 0.0
            for b in range(nv):
                acc += H0[k, a, b] * vhat[k, b]
            g0[k, a] += acc
    A[:] = 0.0
    B[:] = 0.0
    for k in range(N):
        for a in range(6):
            for b in range(6):
                A[k, a, b] = Ad[k, a, b]
            for b in range(3):
                B[k, a, b] = Bd[k, a, b]
            d[k, a] = Xn[k, a] - vhat[k + 1, a]
        A[k, 6, 6] = 1.0
        B[k, 6, 3] = dt
        d[k, 6] = vhat[k, S_SLOT] + dt * vhat[k, G_SLOT] - vhat[k + 1, S_SLOT]
    for a in range(6):  # (the dynamics at the measured state: X_0 = x0, not Xh[0])
        acc = 0.0
        for b in range(6):
            acc += Ad[0, a, b] * (x0[b] - Xh[0, b])
        d[0, a] += acc
    for k in range(N):
        for a in range(3):
            Fk = F0_x0[a] if k == 0 else F0[k, a]
            phi = Fk + md[a] * vhat[k, U_SLOT + a]
            c0r[k, a] = (phi - f_lo[a]) / rho[a]
            c0r[k, 3 + a] = (f_hi[a] - phi) / rho[a]
            for b in range(6):
                jb = J[k, a, b] / rho[a] if k > 0 else 0.0
                R[k, a, X_SLOT + b] = jb
                R[k, 3 + a, X_SLOT + b] = -jb
        c0r[k, 6] = gamma_max - vhat[k, G_SLOT]
    for k in range(1, N + 1):
        o = 0 if k == N else 7
        c0r[k, o] = vhat[k, S_SLOT]
        c0r[k, o + 1] = S_max - vhat[k, S_SLOT]
        c0r[k, o + 2] = vhat[k, TUBE_SLOT]
        c0r[k, o + 3] = vhat[k, SET_SLOT]
        c0c[k, 0, 0] = vhat[k, S_SLOT] - mu[k] + vhat[k, TUBE_SLOT] / kappa
        c0c[k, 1, 0] = c_set + vhat[k, SET_SLOT] / kappa
        for i in range(6):
            c0c[k, 0, 1 + i] = vhat[k, X_SLOT + i] - z_bar[k, i]
            c0c[k, 1, 1 + i] = vhat[k, X_SLOT + i] - z_bar[N, i]
    for i in range(6):
        e = vhat[N, X_SLOT + i] - z_bar[N, i]
        t = vhat[N, T_SLOT + i] / kappa
        c0r[N, 4 + i] = t - e
        c0r[N, 10 + i] = t + e
        c0r[N, 16 + i] = vhat[N, T_SLOT + i]


@jit
def tube_qp_solution(
    w, x0, s0, vhat, v, lam, zz, roff, nL, src, n_src, x0_idx, s0_idx, slack0_idx, kappa, z_bar, md, rho,
    dyn_rows, sdyn_rows, thrust_rows, gbound_rows, sbound_rows, slack_rows, term_rows, init_rows,
    tube_cones, set_cones, p_rows, p_cols, p_vals, p_off, q, a_indptr, a_indices, a_data, g, z, y, yc,
):  # fmt: skip
    """The kernel's solution ``vhat + v`` (and its multipliers ``lam``, ``zz``) in the
    problem's layout: the iterate ``z`` (``w`` with ``X_0 = x0``, ``S_0 = s0``, the stage-0
    slacks at zero, ``p, n`` with ``p − n = κ e``, ``p + n = max(t, κ|e|)``), the rows'
    multipliers ``y`` and the cones' ``yc`` in the back-ends' convention
    (``P z + q + Aᵀ y − Gᵀ yc = 0``, ``y > 0`` at an upper bound): the slacks' rows and the
    initial-state rows' from the stationarity there (``g``: work, the cost's gradient)."""
    N = lam.shape[0] - 1
    z[:] = w
    for i in range(6):
        z[x0_idx[i]] = x0[i]
    z[s0_idx] = s0
    for k in range(N + 1):
        for j in range(src.shape[1]):
            if src[k, j] >= 0:
                z[src[k, j]] = vhat[k, j] + v[k, j]
    for i in range(slack0_idx.shape[0]):
        z[slack0_idx[i]] = 0.0
    for i in range(6):  # (src holds p at t's slots): p − n = κ e exactly, p, n ≥ 0, p + n = max(t, κ|e|)
        t = vhat[N, T_SLOT + i] + v[N, T_SLOT + i]
        e = kappa * (z[src[N, X_SLOT + i]] - z_bar[N, i])
        r = max(0.5 * (t - abs(e)), 0.0)
        z[src[N, T_SLOT + i]] = max(e, 0.0) + r
        z[n_src[i]] = max(-e, 0.0) + r
    # the cost's gradient q + P z (P: the upper triangle's entries)
    g[:] = q
    for e in range(p_vals.shape[0]):
        r, c = p_rows[e], p_cols[e]
        g[r] += p_vals[e] * z[c]
        if p_off[e] != 0.0:
            g[c] += p_vals[e] * z[r]
    y[:] = 0.0
    yc[:] = 0.0
    for k in range(N):
        for a in range(6):
            y[dyn_rows[k, a]] = lam[k + 1, a]
        y[sdyn_rows[k]] = lam[k + 1, 6]
        o = roff[k]
        for a in range(3):
            y[thrust_rows[k, a]] = (zz[o + 3 + a] - zz[o + a]) * md[a] / rho[a]
        y[gbound_rows[k]] = zz[o + 6]
    ns1 = N + 1
    for k in range(1, N + 1):
        o = roff[k] + (0 if k == N else 7)
        y[sbound_rows[k]] = zz[o + 1] - zz[o]
        y[slack_rows[k]] = -zz[o + 2]
        y[slack_rows[ns1 + k]] = -zz[o + 3]
        oc = nL + 14 * (k - 1)
        for a in range(7):
            yc[tube_cones[k - 1, a]] = zz[oc + a]
            yc[set_cones[k - 1, a]] = zz[oc + 7 + a]
    y[slack_rows[0]] = -g[slack0_idx[0]]
    y[slack_rows[ns1]] = -g[slack0_idx[1]]
    oN = roff[N]
    for i in range(6):
        yt = zz[oN + 4 + i] - zz[oN + 10 + i]
        y[term_rows[i]] = yt
        y[slack_rows[2 * ns1 + i]] = yt / kappa - g[src[N, T_SLOT + i]]
        y[slack_rows[2 * ns1 + 6 + i]] = -yt / kappa - g[n_src[i]]
    for i in range(7):  # the initial-state rows: the stationarity at X_0, S_0 (their rows are I)
        col = x0_idx[i] if i < 6 else s0_idx
        r = g[col]
        for e in range(a_indptr[col], a_indptr[col + 1]):
            r += a_data[e] * y[a_indices[e]]
        y[init_rows[i]] = -r
