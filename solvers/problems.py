"""Test and benchmark QPs in the back-end form (seeded, small, well scaled).

Each generator returns a :class:`QPProblem`; :func:`catalogue` lists the
feasible, bounded ones with a unique primal optimum (used by the solver tests
and, via :func:`mpc_qp`, by ``bench/bench_qp.py``).  Matrices are canonical
CSC built from dense arrays with their pattern chosen explicitly, so stored
zeros are deliberate (:func:`csc_with_pattern`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from solvers.base import SOCBlocks

__all__ = [
    "QPProblem",
    "catalogue",
    "csc_with_pattern",
    "infeasible_problems",
    "mpc_qp",
    "unbounded_problems",
]

INF = np.inf


@dataclass
class QPProblem:
    """A QP ``min 0.5 z'Pz + q'z, l <= Az <= u, Gz + g in SOC`` with a name."""

    name: str
    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray
    cones: SOCBlocks | None = None
    tags: frozenset[str] = field(default_factory=frozenset)

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.P.shape[0])

    @property
    def m(self) -> int:
        """Number of rows."""
        return int(self.A.shape[0])

    def data(self) -> tuple:
        """``(P, q, A, l, u, cones)`` for ``QPBackend.setup``."""
        return self.P, self.q, self.A, self.l, self.u, self.cones


def csc_with_pattern(dense: np.ndarray, pattern: np.ndarray | None = None) -> sp.csc_matrix:
    """Canonical CSC of ``dense`` storing exactly the entries where ``pattern`` is True.

    Entries in ``pattern`` whose value is 0 are kept as explicit zeros.
    """
    dense = np.asarray(dense, dtype=float)
    if pattern is None:
        pattern = dense != 0
    rows, cols = np.nonzero(pattern.T)  # column-major order
    rows, cols = cols, rows
    indptr = np.zeros(dense.shape[1] + 1, dtype=np.int64)
    np.cumsum(np.bincount(cols, minlength=dense.shape[1]), out=indptr[1:])
    return sp.csc_matrix((dense[rows, cols], rows.astype(np.int64), indptr), shape=dense.shape)


def _upper(H: np.ndarray, pattern: np.ndarray | None = None) -> sp.csc_matrix:
    mask = np.triu(np.ones(H.shape, dtype=bool))
    pat = (H != 0) if pattern is None else pattern
    return csc_with_pattern(np.triu(H), pat & mask)


def random_qp(seed: int, n: int = 20, m: int = 30, density: float = 0.3) -> QPProblem:
    """Random strictly convex sparse QP, feasible by construction, with every row class.

    Rows cycle through equality, two-sided, upper-only, lower-only and free
    (infinite bounds written as ``inf``, ``1e20`` and ``1e30``), and a few
    stored zeros are added to ``P`` and ``A``.
    """
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((n, n)) * (rng.random((n, n)) < density)
    H = M @ M.T + 0.5 * np.eye(n)
    A = rng.standard_normal((m, n)) * (rng.random((m, n)) < density)
    A[np.arange(m), rng.integers(n, size=m)] += 1.0  # no empty row
    z0 = rng.standard_normal(n)
    Az0 = A @ z0
    lo = Az0 - rng.random(m) * 0.5
    hi = Az0 + rng.random(m) * 0.5
    kind = np.arange(m) % 6
    lo[kind == 0] = hi[kind == 0] = Az0[kind == 0]
    lo[kind == 2] = -INF
    hi[kind == 3] = 1e20
    lo[kind == 4] = -1e30
    hi[kind == 4] = INF
    q = rng.standard_normal(n) * 3.0
    P_pat = np.triu(H != 0)
    P_pat[0, n - 1] = True  # stored zero unless already nonzero
    A_pat = A != 0
    A_pat[rng.integers(m, size=3), rng.integers(n, size=3)] = True
    return QPProblem(f"random_qp[{seed}]", _upper(H, P_pat), q, csc_with_pattern(A, A_pat),
                     lo, hi, tags=frozenset({"random"}))


def _dynamics(nx: int, nu: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Damped double integrator: positions and velocities, forces as inputs."""
    half = nx // 2
    Ad = np.eye(nx)
    Ad[:half, half:] = dt * np.eye(half)
    Ad[half:, half:] -= dt * 0.2 * np.eye(half)
    Bd = np.zeros((nx, nu))
    Bd[half:half + min(nu, half), :min(nu, half)] = dt * np.eye(min(nu, half))
    return Ad, Bd


def mpc_qp(
    seed: int = 0,
    nx: int = 6,
    nu: int = 3,
    horizon: int = 7,
    n_soft: int = 15,
    u_max: float = 1.0,
    slack_l1: float = 100.0,
    terminal_weight: float = 1.0,
) -> QPProblem:
    """A linear MPC QP: dynamics equalities, input boxes and rates, state boxes, soft rows.

    Variables ``[x_0..x_N, u_0..u_{N-1}, s]``; with the defaults 84 variables and
    159 rows (48 dynamics incl. ``x_0 = x_init``, 21 input boxes, 12 input-rate
    rows, 48 state boxes, 15 soft rows ``c'x_k - s_j <= d_j``, 15 ``s >= 0``).
    ``terminal_weight`` scales the Hessian of ``x_N``; 0 gives the positive
    *semi*definite Hessian of the tube MPC's Problem 2 (its terminal state is held
    by constraints only).
    """
    rng = np.random.default_rng(seed)
    N = horizon
    Ad, Bd = _dynamics(nx, nu, 0.1)
    nX, nU = (N + 1) * nx, N * nu
    n = nX + nU + n_soft
    ix = lambda k: slice(k * nx, (k + 1) * nx)  # noqa: E731
    iu = lambda k: slice(nX + k * nu, nX + (k + 1) * nu)  # noqa: E731
    rows: list[np.ndarray] = []
    lo: list[float] = []
    hi: list[float] = []

    def add(row: np.ndarray, a: float, b: float) -> None:
        rows.append(row)
        lo.append(a)
        hi.append(b)

    x_init = rng.uniform(-1.0, 1.0, nx)
    for i in range(nx):  # x_0 = x_init
        r = np.zeros(n)
        r[ix(0).start + i] = 1.0
        add(r, x_init[i], x_init[i])
    for k in range(N):  # x_{k+1} - Ad x_k - Bd u_k = 0 (stored zeros kept by the pattern)
        for i in range(nx):
            r = np.zeros(n)
            r[ix(k + 1).start + i] = 1.0
            r[ix(k)] = -Ad[i]
            r[iu(k)] = -Bd[i]
            add(r, 0.0, 0.0)
    n_dyn = len(rows)
    for k in range(N):
        for j in range(nu):
            r = np.zeros(n)
            r[iu(k).start + j] = 1.0
            add(r, -u_max, u_max)
    for k in range(min(4, N - 1)):
        for j in range(nu):
            r = np.zeros(n)
            r[iu(k + 1).start + j] = 1.0
            r[iu(k).start + j] = -1.0
            add(r, -0.5 * u_max, 0.5 * u_max)
    for k in range(N + 1):
        for i in range(nx):
            r = np.zeros(n)
            r[ix(k).start + i] = 1.0
            add(r, -5.0, 5.0)
    for j in range(n_soft):
        k = 1 + j % N
        r = np.zeros(n)
        r[ix(k)] = rng.standard_normal(nx) * 0.5
        r[nX + nU + j] = -1.0
        add(r, -INF, float(rng.uniform(0.0, 0.5)))
    for j in range(n_soft):
        r = np.zeros(n)
        r[nX + nU + j] = 1.0
        add(r, 0.0, INF)
    A = np.array(rows)
    pattern = A != 0
    dyn_rows = np.arange(nx, n_dyn)  # the dynamics' Jacobian blocks are stored whole
    for r_i in dyn_rows:
        k = (r_i - nx) // nx
        pattern[r_i, ix(k)] = True
        pattern[r_i, iu(k)] = True
    Hd = np.concatenate([np.ones(nX), 0.1 * np.ones(nU), np.ones(n_soft)])
    Hd[N * nx : nX] *= terminal_weight
    ref = np.zeros(nX)
    for k in range(N + 1):
        ref[ix(k)][: nx // 2] = 0.3 * k
    q = np.concatenate([-Hd[:nX] * ref, np.zeros(nU), slack_l1 * np.ones(n_soft)])
    H = np.diag(Hd)
    return QPProblem(f"mpc_qp[{seed},umax={u_max}]", _upper(H), q, csc_with_pattern(A, pattern),
                     np.array(lo), np.array(hi), tags=frozenset({"mpc"}))


def _degenerate() -> list[QPProblem]:
    out = []
    rng = np.random.default_rng(7)
    n = 10
    M = rng.standard_normal((n, n))
    H = M @ M.T + np.eye(n)
    q = rng.standard_normal(n) * 5
    # redundant rows: each box row twice, an equality row twice, a row implied by others
    A = np.vstack([np.eye(n), np.eye(n), np.ones((2, n)), np.ones((1, n)) * 0.5])
    lo = np.concatenate([-np.ones(n), -np.ones(n) * 2, [1.0, 1.0], [-INF]])
    hi = np.concatenate([np.ones(n), np.ones(n) * 2, [1.0, 1.0], [n * 0.5]])
    out.append(QPProblem("redundant_rows", _upper(H), q, csc_with_pattern(A), lo, hi,
                         tags=frozenset({"degenerate"})))
    # bounds active at the optimum: the unconstrained minimiser far outside the box
    q2 = np.sign(rng.standard_normal(n)) * 50.0
    out.append(QPProblem("active_box", _upper(np.eye(n) * 2.0), q2,
                         csc_with_pattern(np.eye(n)), -np.ones(n), np.ones(n),
                         tags=frozenset({"degenerate"})))
    # weakly active: the unconstrained minimiser exactly on a bound (zero multiplier)
    q3 = -2.0 * np.concatenate([np.ones(3), np.zeros(n - 3)])
    out.append(QPProblem("weakly_active", _upper(np.eye(n) * 2.0), q3,
                         csc_with_pattern(np.eye(n)), -np.ones(n), np.ones(n),
                         tags=frozenset({"degenerate"})))
    # zero Hessian block (LP-like directions) bounded by the box, stored zeros in P
    Hz = np.zeros((n, n))
    Hz[:5, :5] = H[:5, :5]
    P_pat = np.triu(np.ones((n, n), dtype=bool))  # dense pattern, half of it zeros
    qz = np.concatenate([q[:5], np.sign(q[5:]) * (1.0 + np.abs(q[5:]))])
    Az = np.vstack([np.eye(n), rng.standard_normal((3, n)) * 0.1])
    out.append(QPProblem("zero_hessian_block", _upper(Hz, P_pat), qz, csc_with_pattern(Az),
                         np.concatenate([-np.ones(n), -np.ones(3) * 10]),
                         np.concatenate([np.ones(n), np.ones(3) * 10]),
                         tags=frozenset({"degenerate", "psd"})))
    # pure LP with an all-zero stored diagonal, unique vertex
    c = np.array([-1.0, -2.0, 0.5, -0.3, 1.5])
    Alp = np.array([[1.0, 1, 1, 1, 1], [1, -1, 0, 0, 0], [0, 1, 2, 0, 0]])
    Alp = np.vstack([Alp, np.eye(5)])
    out.append(QPProblem(
        "lp_vertex", csc_with_pattern(np.zeros((5, 5)), np.eye(5, dtype=bool)), c,
        csc_with_pattern(Alp), np.concatenate([[-INF, -1.0, -INF], np.zeros(5)]),
        np.concatenate([[4.0, 1.0, 3.0], np.full(5, 3.0)]),
        tags=frozenset({"degenerate", "psd", "lp"})))
    # degenerate vertex: more active rows than variables (duals not unique, z unique)
    Adv = np.array([[1.0, 0], [0, 1], [1, 1], [1, -1]])
    out.append(QPProblem("degenerate_vertex", _upper(np.eye(2) * 0.1), np.array([-1.0, -1.0]),
                         csc_with_pattern(Adv), np.array([-INF, -INF, -INF, -INF]),
                         np.array([1.0, 1.0, 2.0, 0.0]), tags=frozenset({"degenerate"})))
    return out


def _soc_cases() -> list[QPProblem]:
    out = []
    rng = np.random.default_rng(11)
    n = 8
    M = rng.standard_normal((n, n))
    H = M @ M.T / n + np.eye(n)
    q = rng.standard_normal(n) * 4
    # ||z[0:3] - c|| <= r, active (the unconstrained minimiser is outside)
    c = np.array([0.2, -0.1, 0.3])
    G = np.zeros((4, n))
    G[1:, :3] = np.eye(3)
    g = np.concatenate([[0.5], -c])
    box = csc_with_pattern(np.eye(n))
    cones = SOCBlocks(csc_with_pattern(G), g, (4,))
    out.append(QPProblem("soc_ball_active", _upper(H), q, box, -np.full(n, 3.0),
                         np.full(n, 3.0), cones, tags=frozenset({"soc"})))
    cones_big = SOCBlocks(csc_with_pattern(G), np.concatenate([[50.0], -c]), (4,))
    out.append(QPProblem("soc_ball_inactive", _upper(H), q * 0.1, box, -np.full(n, 3.0),
                         np.full(n, 3.0), cones_big, tags=frozenset({"soc"})))
    # two blocks, one with a variable radius (w0 = z[7] + 1), plus equality rows
    G2 = np.zeros((7, n))
    G2[0, 7] = 1.0
    G2[1:3, 3:5] = np.eye(2)
    G2[4:7, 0:3] = np.eye(3) * 2.0
    g2 = np.array([1.0, 0, 0, 1.0, 0, 0, 0])
    Aeq = np.vstack([np.ones((1, n)), np.eye(n)])
    out.append(QPProblem(
        "soc_two_blocks", _upper(H), q, csc_with_pattern(Aeq),
        np.concatenate([[0.5], -np.full(n, 2.0)]), np.concatenate([[0.5], np.full(n, 2.0)]),
        SOCBlocks(csc_with_pattern(G2), g2, (3, 4)), tags=frozenset({"soc"})))
    # SOC with a general (dense) G block and a stored zero in it
    G3 = rng.standard_normal((5, n)) * 0.3
    G3[0] = 0.0
    pat = np.ones((5, n), dtype=bool)
    pat[0] = False
    pat[0, 0] = True  # stored zero
    out.append(QPProblem("soc_dense_block", _upper(H), q, box, -np.full(n, 3.0),
                         np.full(n, 3.0),
                         SOCBlocks(csc_with_pattern(G3, pat), np.array([0.4, 0, 0, 0, 0]), (5,)),
                         tags=frozenset({"soc"})))
    return out


def catalogue() -> list[QPProblem]:
    """Feasible, bounded QPs with a unique primal optimum (>= 20 without cones)."""
    cases = [random_qp(s, n=n, m=m) for s, n, m in
             [(0, 10, 15), (1, 20, 30), (2, 30, 40), (3, 15, 10), (4, 25, 50), (5, 12, 24),
              (6, 40, 30), (7, 8, 20), (8, 30, 60), (9, 5, 5)]]
    cases += [mpc_qp(0), mpc_qp(1, u_max=0.2), mpc_qp(2, horizon=4, n_soft=6, u_max=0.1),
              mpc_qp(3, nx=4, nu=2, horizon=5, n_soft=5),
              mpc_qp(4, u_max=0.3, slack_l1=10.0)]
    cases += _degenerate()
    cases += _soc_cases()
    return cases


def infeasible_problems() -> list[QPProblem]:
    """Primal infeasible QPs (the last one through a cone)."""
    n = 4
    P = _upper(np.eye(n))
    q = np.ones(n)
    A1 = csc_with_pattern(np.vstack([np.ones((1, n)), np.eye(n)]))
    out = [QPProblem("infeasible_sum_vs_box", P, q, A1,
                     np.concatenate([[10.0], -np.ones(n)]), np.concatenate([[10.0], np.ones(n)]))]
    A2 = csc_with_pattern(np.array([[1.0, 0, 0, 0], [1.0, 0, 0, 0]]))
    out.append(QPProblem("infeasible_one_sided", P, q, A2, np.array([1.0, -INF]),
                         np.array([INF, 0.0])))
    G = np.zeros((3, n))
    G[1:, :2] = np.eye(2)
    out.append(QPProblem("infeasible_soc", P, q, csc_with_pattern(np.eye(n)),
                         np.full(n, 1.0), np.full(n, 2.0),
                         SOCBlocks(csc_with_pattern(G), np.array([0.5, 0, 0]), (3,)),
                         tags=frozenset({"soc"})))
    return out


def unbounded_problems() -> list[QPProblem]:
    """Dual infeasible (unbounded below) QPs."""
    n = 3
    Pz = csc_with_pattern(np.diag([1.0, 0.0, 1.0]), np.eye(n, dtype=bool))
    out = [QPProblem("unbounded_free_direction", Pz, np.array([0.0, -1.0, 0.0]),
                     csc_with_pattern(np.array([[1.0, 0, 0], [0, 0, 1.0]])),
                     np.array([-1.0, -1.0]), np.array([1.0, 1.0]))]
    out.append(QPProblem("unbounded_lp_ray", csc_with_pattern(np.zeros((2, 2)),
                                                              np.eye(2, dtype=bool)),
                         np.array([-1.0, -1.0]), csc_with_pattern(np.array([[1.0, -1.0]])),
                         np.array([-1.0]), np.array([1.0])))
    return out
