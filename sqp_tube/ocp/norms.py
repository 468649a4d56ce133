"""Soft norm constraints ``‖x_k − c_k‖_Q̄ ≤ Σ_j a_j v_kj + β_k`` (design §9.3).

Used for Problem 1's state and terminal sets and Problem 2's tube and 𝕏_e sets.
``x_k`` is a block of 6 state variables, ``c_k`` a data vector (the set's
centre), ``v_kj`` variables on the right-hand side (a slack; the tube size
``S_k``) with constant coefficients ``a_j``, and ``β_k`` data (``ς``, ``σ``,
``c`` or ``−μ_k``).

Two treatments (:class:`NormMode`):

*linearized* — any QP back-end. A first-order cut along the iterate's
direction, ``n̂ᵀ(x − c) ≤ rhs`` with ``n̂ = Q̄ d̂ / ‖d̂‖_Q̄`` and ``d̂ = x̂ − c``
(exact where ``x = x̂``: ``n̂ᵀd̂ = ‖d̂‖_Q̄``; an outer approximation elsewhere),
plus a box ``|(x − c)_i| ≤ w_i rhs`` with ``w_i = sqrt((Q̄⁻¹)_ii)`` (``w_i = 1``
for ``Q̄ = I``), implied by the norm constraint, so that it still bites where
``d̂ ≈ 0`` and the cut vanishes. The cut alone leaves the QP free to slide
along the cut's face, away from the ball, and an SQP zigzags along it (the
box is then the only limit). The norm's curvature goes into the Hessian:
``λ ∇²‖d‖_Q̄ = λ (Q̄ − Q̄d̂ d̂ᵀQ̄ / ‖d̂‖²_Q̄) / ‖d̂‖_Q̄`` with ``λ ≥ 0`` the cut's
multiplier estimate — the exact Lagrangian Hessian of the norm term. It is
positive semi-definite (the norm is convex), so the QP stays convex.

*soc* — the exact second-order cone ``w = [rhs; L(x − c)]``, ``w₀ ≥ ‖w₁:‖``
with ``Q̄ = LᵀL`` (Clarabel).
"""

from __future__ import annotations

from enum import Enum

import numpy as np

from sqp_tube.kernels import rows as _rows
from sqp_tube.kernels import step as _kstep
from sqp_tube.ocp.structure import SparsityBuilder

__all__ = ["NormMode", "SoftNormConstraints", "resolve_norm_mode", "with_resolved_norm_mode"]

_NO_INDEX = np.zeros(0, dtype=np.int64)
_NO_FLOAT = np.zeros(0)


def _c(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


class NormMode(str, Enum):
    """How norm constraints enter the QP."""

    LINEARIZED = "linearized"
    SOC = "soc"


def resolve_norm_mode(mode: str, backends) -> str:
    """A configured ``norm_mode`` for these back-ends: ``"auto"`` becomes ``"soc"`` (exact
    cones) if every back-end takes second-order cones, else ``"linearized"``; the other
    values are returned as they are.

    ``backends`` holds back-end instances or :func:`solvers.get` names; a name is looked
    up in the registry's capabilities (:func:`solvers.supports_cones`), not constructed.
    """
    if mode != "auto":
        return mode
    import solvers  # the registry; only needed to look names up

    def cones(b) -> bool:
        return bool(solvers.supports_cones(b) if isinstance(b, str) else b.supports_cones)

    return NormMode.SOC.value if all(cones(b) for b in backends) else NormMode.LINEARIZED.value


def with_resolved_norm_mode(config, backends):
    """``config`` with its ``norm_mode`` resolved for ``backends`` (itself if unchanged)."""
    mode = resolve_norm_mode(config.norm_mode, backends)
    return config if mode == config.norm_mode else config.replace(norm_mode=mode)


class SoftNormConstraints:
    """A family of K norm constraints laid out in a :class:`SparsityBuilder`.

    Parameters
    ----------
    builder : SparsityBuilder
    name : str
        Prefix of the row block names.
    x : ndarray of int, shape (K, 6)
        Variable indices of the constrained state blocks.
    rhs_vars : ndarray of int, shape (K, r)
        Variables on the right-hand side (for example ``[S_k, s_k]``).
    rhs_coef : ndarray, shape (r,)
        Their constant coefficients ``a``.
    shape : ndarray, shape (6, 6)
        Symmetric positive-definite ``Q̄``.
    mode : NormMode
    """

    def __init__(
        self,
        builder: SparsityBuilder,
        name: str,
        x: np.ndarray,
        rhs_vars: np.ndarray,
        rhs_coef: np.ndarray,
        shape: np.ndarray,
        mode: NormMode,
    ) -> None:
        self.mode = NormMode(mode)
        self.K, dim = x.shape
        self.rhs_coef = np.asarray(rhs_coef, dtype=float)
        self.Qbar = np.array(shape, dtype=float, order="C")  # (writable: one kernel signature, not two)
        self.L = np.ascontiguousarray(np.linalg.cholesky(self.Qbar).T)  # Q̄ = LᵀL, L upper triangular
        self.box_w = np.ascontiguousarray(np.sqrt(np.diag(np.linalg.inv(self.Qbar))))
        self.x_idx = x
        if self.mode is NormMode.LINEARIZED:
            self.cut_rows = builder.rows(f"{name}.cut", self.K)
            self.box_rows = builder.rows(f"{name}.box", (self.K, 2, dim))  # [+, −] × components
            self.h_cut_x = builder.a_entries(self.cut_rows[:, None], x)
            self.h_cut_v = builder.a_entries(self.cut_rows[:, None], rhs_vars)
            self.h_box_x = builder.a_entries(self.box_rows, x[:, None, :])
            self.h_box_v = builder.a_entries(self.box_rows[..., None], rhs_vars[:, None, None, :])
            iu, ju = np.triu_indices(dim)
            self._iu, self._ju = iu, ju
            self.h_curv = builder.p_entries(x[:, iu], x[:, ju], shared=True)
        else:
            rows_L, cols_L = np.nonzero(np.abs(self.L) > 0.0)
            self._L_vals = self.L[rows_L, cols_L]
            self.cone_rows = np.stack([builder.cone_block(1 + dim) for _ in range(self.K)])
            self.h_soc_v = builder.g_entries(self.cone_rows[:, :1], rhs_vars)
            self.h_soc_x = builder.g_entries(self.cone_rows[:, 1 + rows_L], x[:, cols_L])
        self._dim = dim

    def index_blocks(self, slots) -> dict[str, np.ndarray]:
        """Where this family's per-step numbers go, for the compiled linearisation
        (:class:`sqp_tube.kernels.rows.IndexPack` family segments)."""
        if self.mode is NormMode.LINEARIZED:
            return {
                "x": self.x_idx,
                "cut_x": slots[self.h_cut_x].index,
                "cut_rows": self.cut_rows,
                "box_rows": self.box_rows,
                "curv": slots[self.h_curv].index,
            }
        return {"x": self.x_idx, "cone_rows": self.cone_rows}

    def write_constant(
        self, slots, A_data: np.ndarray, l: np.ndarray, G_data: np.ndarray | None
    ) -> None:
        """Write the coefficients that never change (once, at construction)."""
        a = self.rhs_coef
        if self.mode is NormMode.LINEARIZED:
            A_data[slots[self.h_cut_v].index] = -a
            sign = np.array([1.0, -1.0])[None, :, None]
            A_data[slots[self.h_box_x].index] = np.broadcast_to(sign, (self.K, 2, self._dim))
            A_data[slots[self.h_box_v].index] = -(
                self.box_w[None, None, :, None] * a[None, None, None, :]
            )
            l[self.cut_rows] = -np.inf
            l[self.box_rows] = -np.inf
        else:
            G_data[slots[self.h_soc_v].index] = a
            G_data[slots[self.h_soc_x].index] = self._L_vals

    def write(
        self,
        slots,
        A_data: np.ndarray,
        u: np.ndarray,
        g: np.ndarray | None,
        x_hat: np.ndarray,
        center: np.ndarray,
        beta: np.ndarray,
    ) -> None:
        """Write this step's data: linearisation point ``x_hat`` (K, 6), centres (K, 6),
        constants ``beta`` (K,)."""
        lin = self.mode is NormMode.LINEARIZED
        _rows.norm_rows(
            _c(x_hat), _c(center), _c(beta), self.Qbar, self.box_w, self.L, not lin,
            slots[self.h_cut_x].index.ravel() if lin else _NO_INDEX,
            self.cut_rows if lin else _NO_INDEX,
            self.box_rows.ravel() if lin else _NO_INDEX,
            _NO_INDEX if lin else self.cone_rows.ravel(),
            A_data, u, _NO_FLOAT if g is None else g,
        )  # fmt: skip

    def add_curvature(
        self, slots, P_data: np.ndarray, x_hat: np.ndarray, center: np.ndarray, lam: np.ndarray
    ) -> np.ndarray | None:
        """Add ``λ_k ∇²‖x − c_k‖_Q̄`` at ``x_hat`` to ``P_data`` (linearised mode only).

        ``lam`` (K,) are the cut rows' multiplier estimates (negative values are
        clipped). ``‖d̂‖_Q̄`` is floored at ``curvature_floor`` so that a constraint
        active near its centre cannot make the Hessian blow up. Returns the
        blocks ``H_k`` (K, 6, 6), or None if no multiplier is positive. The
        model term is ``½ (x − x̂)ᵀ H (x − x̂)``: the caller adds ``−H x̂`` to ``q``.
        """
        x_hat, center = _c(x_hat), _c(center)
        H = np.empty((self.K, 6, 6))
        q_unused = np.zeros(int(self.x_idx.max()) + 1)
        added = _rows.norm_curvature(
            x_hat, center, self.Qbar, _c(lam), self.curvature_floor,
            slots[self.h_curv].index.ravel(), self.x_idx.ravel(), P_data, q_unused, H,
        )  # fmt: skip
        return H if added else None

    #: floor of ``‖d̂‖_Q̄`` in the curvature term (state units)
    curvature_floor: float = 1e-3

    def violation(
        self, x: np.ndarray, v: np.ndarray, center: np.ndarray, beta: np.ndarray
    ) -> np.ndarray:
        """Nonlinear violation ``‖x − c‖_Q̄ − (a·v + β)`` per constraint, shape (K,)."""
        out = np.empty(x.shape[0])
        _kstep.norm_excess(_c(x), _c(v), _c(center), _c(beta), self.L, self.rhs_coef, out)
        return out
