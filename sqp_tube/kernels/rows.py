"""The QP rows of one shooting problem, written by one compiled call (design §5, §7, §9).

:func:`linearize` evaluates, at an iterate ``w``, the RK4 prediction and its
sensitivities, the thrust map and its Jacobian, the norm rows (cut + box, or the
cone offsets) and, given multiplier estimates, the norms' curvature, and writes
them straight into the frozen CSC data (``A_data``, ``P_data``), ``q``, ``l``,
``u`` and the cone offsets ``g``. Where the entries go is an *index pack*
(:class:`IndexPack`): one int64 array holding the slot and row indices of every
block, with the segment offsets; the segment numbers are the constants below.

The formulas (multiple shooting and thrust rows: :mod:`sqp_tube.ocp.shooting`;
norm rows: :mod:`sqp_tube.ocp.norms`):

* dynamics ``X_{k+1} − Ad_k X_k − Bd_k U_k = Φ_k(X̂_k, Û_k) − Ad_k X̂_k − Bd_k Û_k``;
* thrust ``M⁻¹J_k X_k + U_k ∈ M⁻¹([F_min, F_max] − F0_k) + M⁻¹J_k X̂_k`` on the
  columns ψ_e … r_e of ``J_k = ∂F0/∂X(X̂_k, t_k)``;
* norm cut ``n̂ᵀ x ≤ β + n̂ᵀ c`` with ``n̂ = Q̄ d̂ / ‖d̂‖_Q̄``, box
  ``±(x − c)_i ≤ w_i β`` (+ their right-hand-side variables, constant), or the
  cone offset ``[β; −L c]``;
* curvature ``λ (Q̄ − Q̄d̂ d̂ᵀQ̄ / ‖d̂‖²_Q̄) / ‖d̂‖_Q̄`` added to ``P_data``, ``−H x̂`` to
  ``q_curv``.
"""

from __future__ import annotations

import math

import numpy as np

from sqp_tube.kernels._jit import jit
from sqp_tube.kernels.model import R_M, thrust_offset_jacobian_row, thrust_offset_row
from sqp_tube.kernels.rk4 import rk4_error_input_into, rk4_thrust_hold_into
from sqp_tube.kernels.step import bound_excess_l1

__all__ = [
    "IndexPack",
    "linearize",
    "insert_measurement",
    "dynamics_rows",
    "thrust_rows",
    "norm_rows",
    "nominal_nlp_rows",
    "nominal_violation",
    "norm_curvature",
    "first_thrust_row",
    "SEGMENTS",
    "FAMILY_SEGMENTS",
]

# problem-level segments of an index pack
INIT, DYN_HX, DYN_HU, DYN_ROWS, THR_HX, THR_ROWS, VAR_X, VAR_U, TRACK_Q, TERM_ROWS = range(10)
SEGMENTS = ("init", "dyn_hx", "dyn_hu", "dyn_rows", "thr_hx", "thr_rows", "var_x", "var_u", "track_q", "term_rows")
# per norm family (two families per problem), at FAMILY0 + 6 f + s
FAMILY0 = 10
F_X, F_CUT_X, F_CUT_ROWS, F_BOX_ROWS, F_CURV, F_CONE_ROWS = range(6)
FAMILY_SEGMENTS = ("x", "cut_x", "cut_rows", "box_rows", "curv", "cone_rows")
#: columns of ∂F0/∂X that can be nonzero (ψ_e, u_e, v_e, r_e)
THRUST_COLS = np.array([2, 3, 4, 5])
_TINY = 1e-12


class IndexPack:
    """Index arrays of a problem's QP blocks, concatenated for one kernel argument.

    Parameters
    ----------
    problem : dict of str to ndarray
        The problem-level blocks by :data:`SEGMENTS` name (missing: empty).
    families : sequence of two dicts
        Each norm family's blocks by :data:`FAMILY_SEGMENTS` name.
    """

    def __init__(self, problem: dict, families) -> None:
        segs = [np.asarray(problem.get(name, ()), dtype=np.int64).ravel() for name in SEGMENTS]
        for fam in families:
            segs += [np.asarray(fam.get(name, ()), dtype=np.int64).ravel() for name in FAMILY_SEGMENTS]
        self.offsets = np.zeros(len(segs) + 1, dtype=np.int64)
        self.offsets[1:] = np.cumsum([s.size for s in segs])
        self.data = np.concatenate(segs) if segs else np.zeros(0, dtype=np.int64)


@jit
def _seg(ip, io, s):
    return ip[io[s] : io[s + 1]]


@jit
def dynamics_rows(hx, hu, rows, Xh, Uh, Xn, Ad, Bd, A_data, l, u):
    """``−Ad_k``, ``−Bd_k`` into ``A_data`` and ``Φ_k − Ad_k X̂_k − Bd_k Û_k`` into both bounds
    (``hx``, ``hu``, ``rows``: the flattened (N, nx, nx), (N, nx, nu), (N, nx) index blocks)."""
    N, nx, nu = Ad.shape[0], Ad.shape[1], Bd.shape[2]
    for k in range(N):
        for i in range(nx):
            acc_x = 0.0
            for j in range(nx):
                A_data[hx[(k * nx + i) * nx + j]] = -Ad[k, i, j]
                acc_x += Ad[k, i, j] * Xh[k, j]
            acc_u = 0.0
            for j in range(nu):
                A_data[hu[(k * nx + i) * nu + j]] = -Bd[k, i, j]
                acc_u += Bd[k, i, j] * Uh[k, j]
            rhs = Xn[k, i] - acc_x - acc_u
            r = rows[k * nx + i]
            l[r] = rhs
            u[r] = rhs


@jit
def thrust_rows(thx, trows, Xh, F0, J, m_inv, f_min, f_max, A_data, l, u):
    """The ``M⁻¹``-scaled, linearised thrust rows of N stages (columns ψ_e … r_e of ``J``)."""
    for k in range(F0.shape[0]):
        for a in range(3):
            off = 0.0
            for c in range(4):
                js = J[k, a, 2 + c] * m_inv[a]
                A_data[thx[12 * k + 4 * a + c]] = js
                off += js * Xh[k, 2 + c]
            off -= F0[k, a] * m_inv[a]
            r = trows[3 * k + a]
            l[r] = f_min[a] * m_inv[a] + off
            u[r] = f_max[a] * m_inv[a] + off


@jit
def _q_form(x_hat, center, k, Qbar, d, Qd):
    """``d = x̂_k − c_k``, ``Qd = dᵀQ̄`` (into the work arrays) and ``dᵀQ̄d``."""
    for i in range(6):
        d[i] = x_hat[k, i] - center[k, i]
    sq = 0.0
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += d[j] * Qbar[j, i]
        Qd[i] = acc
        sq += d[i] * acc
    return sq


@jit
def norm_rows(x_hat, center, beta, Qbar, box_w, L, soc, cut_x, cut_rows, box, cone, A_data, u, g):
    """A norm family's per-step data at ``x_hat`` (K, 6): the cut and box rows, or the cone
    offsets ``[β; −L c]``."""
    K = center.shape[0]
    if soc:
        for k in range(K):
            g[cone[7 * k]] = beta[k]
            for i in range(6):
                acc = 0.0
                for j in range(6):
                    acc += center[k, j] * L[i, j]
                g[cone[7 * k + 1 + i]] = -acc
        return
    d = np.empty(6)
    Qd = np.empty(6)
    for k in range(K):
        sq = _q_form(x_hat, center, k, Qbar, d, Qd)
        nrm = math.sqrt(max(sq, 0.0))
        scale = 1.0 / max(nrm, _TINY) if nrm > _TINY else 0.0
        nc = 0.0
        for i in range(6):
            n_hat = Qd[i] * scale
            A_data[cut_x[6 * k + i]] = n_hat
            nc += n_hat * center[k, i]
        u[cut_rows[k]] = beta[k] + nc
        for i in range(6):
            wb = box_w[i] * beta[k]
            u[box[12 * k + i]] = center[k, i] + wb
            u[box[12 * k + 6 + i]] = wb - center[k, i]


@jit
def norm_curvature(x_hat, center, Qbar, lam, floor, curv, x_idx, P_data, q_curv, H):
    """Add ``λ_k ∇²‖x − c_k‖_Q̄`` at ``x_hat`` to ``P_data`` (upper triangles at ``curv``)
    and ``−H_k x̂_k`` to ``q_curv`` (at ``x_idx``); the blocks go to ``H`` (K, 6, 6).
    Negative multipliers count as zero; False (nothing added) if none is positive."""
    K = center.shape[0]
    any_pos = False
    for k in range(K):
        if lam[k] > 0.0:
            any_pos = True
    if not any_pos:
        return False
    d = np.empty(6)
    Qd = np.empty(6)
    for k in range(K):
        lk = max(lam[k], 0.0)
        sq = _q_form(x_hat, center, k, Qbar, d, Qd)
        nrm = max(math.sqrt(max(sq, 0.0)), floor)
        nrm2 = nrm**2
        s = lk / nrm
        for i in range(6):
            for j in range(6):
                H[k, i, j] = (Qbar[i, j] - Qd[i] * Qd[j] / nrm2) * s
        t = 0
        for i in range(6):
            for j in range(i, 6):
                P_data[curv[21 * k + t]] += H[k, i, j]
                t += 1
        for i in range(6):
            acc = 0.0
            for j in range(6):
                acc += H[k, i, j] * x_hat[k, j]
            q_curv[x_idx[6 * k + i]] += -acc
    return True


@jit
def _family(ip, io, f, w, center, beta, Qbar, box_w, L, soc, curvature, y_lin, floor, A_data, u, g,
            P_data, q_curv, xh, lam, H):  # fmt: skip
    """Rows (and curvature) of norm family ``f`` of an index pack at the iterate ``w``."""
    base = FAMILY0 + 6 * f
    xi = _seg(ip, io, base + F_X)
    cut_rows = _seg(ip, io, base + F_CUT_ROWS)
    K = center.shape[0]
    for k in range(K):
        for i in range(6):
            xh[k, i] = w[xi[6 * k + i]]
    norm_rows(xh, center, beta, Qbar, box_w, L, soc, _seg(ip, io, base + F_CUT_X), cut_rows,
              _seg(ip, io, base + F_BOX_ROWS), _seg(ip, io, base + F_CONE_ROWS), A_data, u, g)  # fmt: skip
    if not curvature or soc:
        return False
    for k in range(K):
        lam[k] = y_lin[cut_rows[k]]
    return norm_curvature(xh, center, Qbar, lam, floor, _seg(ip, io, base + F_CURV), xi, P_data, q_curv, H)


@jit
def linearize(
    w, R, P, m_inv, f_min, f_max, dt, substeps, thrust_hold, ip, io, init_vals,
    center0, beta0, center1, beta1, Qbar, box_w, L, soc, curvature, y_lin, floor,
    z_track, W_track, A_data, l, u, q, g, P_data, q_curv, Xh, Uh, Xn, Ad, Bd, F0, J,
):  # fmt: skip
    """Write one linearisation of a shooting problem at the iterate ``w`` (see the module
    docstring); returns True if norm curvature was added to ``P_data`` / ``q_curv``.

    ``R`` is the reference on the RK4 grid (``2 N substeps + 1`` columns; the stage
    start ``t_k`` at column ``2 substeps k``). ``Xh, Uh, Xn, Ad, Bd, F0, J`` are
    work arrays of the horizon's shape.
    """
    N = Uh.shape[0]
    vx = _seg(ip, io, VAR_X)
    vu = _seg(ip, io, VAR_U)
    for k in range(N):
        for i in range(6):
            Xh[k, i] = w[vx[6 * k + i]]
        for i in range(3):
            Uh[k, i] = w[vu[3 * k + i]]
    if thrust_hold:
        rk4_thrust_hold_into(Xh, Uh, R, dt, P, m_inv, substeps, Xn, Ad, Bd, True)
    else:
        rk4_error_input_into(Xh, Uh, R[R_M], dt, Xn, Ad, Bd, True)
    dynamics_rows(_seg(ip, io, DYN_HX), _seg(ip, io, DYN_HU), _seg(ip, io, DYN_ROWS), Xh, Uh, Xn, Ad, Bd,
                  A_data, l, u)  # fmt: skip
    for k in range(N):
        thrust_offset_row(Xh, k, R, 2 * substeps * k, P, F0, k)
        thrust_offset_jacobian_row(Xh, k, R, 2 * substeps * k, P, J, k)
    thrust_rows(_seg(ip, io, THR_HX), _seg(ip, io, THR_ROWS), Xh, F0, J, m_inv, f_min, f_max, A_data, l, u)
    if curvature and not soc:
        for i in range(q_curv.shape[0]):
            q_curv[i] = 0.0
    K = max(center0.shape[0], center1.shape[0])
    xh = np.empty((K, 6))
    lam = np.empty(K)
    H = np.empty((K, 6, 6))
    c0 = _family(ip, io, 0, w, center0, beta0, Qbar, box_w, L, soc, curvature, y_lin, floor, A_data, u, g,
                 P_data, q_curv, xh, lam, H)  # fmt: skip
    c1 = _family(ip, io, 1, w, center1, beta1, Qbar, box_w, L, soc, curvature, y_lin, floor, A_data, u, g,
                 P_data, q_curv, xh, lam, H)  # fmt: skip
    # tracking cost q = −δ (Q' + Q'ᵀ) z̄_k, terminal rows, initial-state rows
    tq = _seg(ip, io, TRACK_Q)
    for k in range(tq.shape[0] // 6):
        for i in range(6):
            acc = 0.0
            for j in range(6):
                acc += z_track[k, j] * W_track[j, i]
            q[tq[6 * k + i]] = -dt * acc
    term = _seg(ip, io, TERM_ROWS)
    for i in range(term.shape[0]):
        l[term[i]] = center1[0, i]
        u[term[i]] = center1[0, i]
    init = _seg(ip, io, INIT)
    for i in range(init.shape[0]):
        l[init[i]] = init_vals[i]
        u[init[i]] = init_vals[i]
    return c0 or c1


@jit
def first_thrust_row(thx, trows, x0, F0_x0, m_inv, f_min, f_max, A_data, l, u):
    """Stage 0's thrust row exact for a fixed initial state ``x0`` with ``F0(x0) = F0_x0``:
    with ``X_0 = x0`` it reduces to ``U_0 ∈ M⁻¹([F_min, F_max] − F0(x0))``."""
    for a in range(3):
        off = 0.0
        for c in range(4):
            off += A_data[thx[4 * a + c]] * x0[2 + c]
        off -= F0_x0[a] * m_inv[a]
        l[trows[a]] = f_min[a] * m_inv[a] + off
        u[trows[a]] = f_max[a] * m_inv[a] + off


@jit
def insert_measurement(x0, s0, R, j, P, m_inv, f_min, f_max, ip, io, A_data, l, u, w, F0_out):
    """Feedback phase of Problem 2 (design §10): fix ``X_0`` (and ``S_0``) to data, make the
    stage-0 thrust row exact at the measured state (:func:`first_thrust_row`), put ``x0``
    into ``w``'s ``X_0``; ``F0_out`` (1, 3) receives ``F0(x0, t0)``."""
    init = _seg(ip, io, INIT)
    for i in range(6):
        l[init[i]] = x0[i]
        u[init[i]] = x0[i]
    if init.shape[0] > 6:
        l[init[6]] = s0
        u[init[6]] = s0
    thrust_offset_row(x0.reshape((1, 6)), 0, R, j, P, F0_out, 0)
    first_thrust_row(_seg(ip, io, THR_HX), _seg(ip, io, THR_ROWS), x0, F0_out[0], m_inv, f_min, f_max,
                     A_data, l, u)  # fmt: skip
    vx = _seg(ip, io, VAR_X)
    for i in range(6):
        w[vx[i]] = x0[i]


@jit
def _norm_family(w, x_idx, s_idx, beta, kappa, k):
    """``‖Z‖ − s/κ − β`` of the ``k``-th constraint of a norm family (Problem 1's sets:
    ``Q̄ = I``, centre 0; ``x_idx`` (K, 6), ``s_idx`` (K,) variable indices)."""
    sq = 0.0
    for i in range(6):
        x = w[x_idx[k, i]]
        sq += x * x
    return math.sqrt(sq) - w[s_idx[k]] / kappa - beta[k]


@jit
def nominal_nlp_rows(
    w, a_rows, a_cols, A_data, l, u, z_idx, v_idx, dyn_rows, thrust_rows, R, dt, P, m_inv, f_min, f_max,
    x0, s0, beta0, cut0, x1, s1, beta1, cut1, kappa, Zb, Vb, Zn, no6, no3, F0, c, lo, hi,
):  # fmt: skip
    """Problem 1's NLP rows at ``w`` and their bounds into ``c``, ``lo``, ``hi`` (the QP's
    rows with the nonlinear ones evaluated): ``c = A w`` with the QP's bounds; the dynamics
    rows ``Z_{k+1} − Φ_k(Z_k, V_k)`` in ``[0, 0]`` (RK4, the error input held, ``r_m`` on the
    half-step grid of ``R``); the thrust rows ``M⁻¹ F0(Z_k, t_k) + V_k`` in ``M⁻¹[F_min,
    F_max]`` (reference column ``2k``); and the cut rows of the linearised norms (``cut0``,
    ``cut1``: the state and terminal sets' rows, empty with exact cones), ``‖Z‖ − s/κ ≤ β`` with
    the families' state variables ``x0``/``x1`` (K, 6), slack variables ``s0``/``s1`` and
    bounds ``beta0``/``beta1`` (the problem's own arrays: a homotopy moves ``beta1``).
    ``Zb``, ``Vb``, ``Zn`` (N, 6 / 3), ``no6``, ``no3`` (empty sensitivities), ``F0`` (N, 3):
    work."""
    m = c.shape[0]
    for i in range(m):
        c[i] = 0.0
        lo[i] = l[i]
        hi[i] = u[i]
    for e in range(A_data.shape[0]):
        c[a_rows[e]] += A_data[e] * w[a_cols[e]]
    N = v_idx.shape[0]
    for k in range(N):
        for i in range(6):
            Zb[k, i] = w[z_idx[k, i]]
        for i in range(3):
            Vb[k, i] = w[v_idx[k, i]]
    rk4_error_input_into(Zb, Vb, R[R_M, : 2 * N + 1], dt, Zn, no6, no3, False)
    for k in range(N):
        for i in range(6):
            r = dyn_rows[k, i]
            c[r] = w[z_idx[k + 1, i]] - Zn[k, i]
            lo[r] = 0.0
            hi[r] = 0.0
        thrust_offset_row(Zb, k, R, 2 * k, P, F0, k)
        for a in range(3):
            r = thrust_rows[k, a]
            c[r] = F0[k, a] * m_inv[a] + Vb[k, a]
            lo[r] = f_min[a] * m_inv[a]
            hi[r] = f_max[a] * m_inv[a]
    for j in range(cut0.shape[0]):
        c[cut0[j]] = _norm_family(w, x0, s0, beta0, kappa, j) + beta0[j]
        hi[cut0[j]] = beta0[j]
    for j in range(cut1.shape[0]):
        c[cut1[j]] = _norm_family(w, x1, s1, beta1, kappa, j) + beta1[j]
        hi[cut1[j]] = beta1[j]


@jit
def nominal_violation(
    w, a_rows, a_cols, A_data, l, u, z_idx, v_idx, dyn_rows, thrust_rows, R, dt, P, m_inv, f_min, f_max,
    x0, s0, beta0, cut0, x1, s1, beta1, cut1, kappa, soc, Zb, Vb, Zn, no6, no3, F0, c, lo, hi,
):  # fmt: skip
    """The L1 violation of Problem 1's NLP constraints at ``w``: its rows
    (:func:`nominal_nlp_rows`, the same arguments but ``soc``) and, with ``soc``, its norms
    held as exact cones, ``Σ max(‖Z‖ − s/κ − β, 0)`` over both families. NaN if a row is NaN."""
    nominal_nlp_rows(
        w, a_rows, a_cols, A_data, l, u, z_idx, v_idx, dyn_rows, thrust_rows, R, dt, P, m_inv, f_min, f_max,
        x0, s0, beta0, cut0, x1, s1, beta1, cut1, kappa, Zb, Vb, Zn, no6, no3, F0, c, lo, hi,
    )  # fmt: skip
    total = bound_excess_l1(c, lo, hi)
    if total != total:
        return math.nan
    if soc:
        for j in range(x0.shape[0]):
            total += max(_norm_family(w, x0, s0, beta0, kappa, j), 0.0)
        for j in range(x1.shape[0]):
            total += max(_norm_family(w, x1, s1, beta1, kappa, j), 0.0)
    return total
