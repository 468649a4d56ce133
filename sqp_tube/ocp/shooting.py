"""Multiple-shooting dynamics rows and linearised thrust rows (design §5, §7).

*Dynamics*: ``X_{k+1} = Φ_k(X_k, U_k)`` linearised at the iterate
``(X̂_k, Û_k)`` in full-variable form,

    X_{k+1} − Ad_k X_k − Bd_k U_k = Φ_k(X̂_k, Û_k) − Ad_k X̂_k − Bd_k Û_k.

*Thrust*: ``F_min ≤ F0(X_k, t_k) + M U_k ≤ F_max`` linearised at ``X̂_k`` and
scaled by ``M⁻¹`` (rows in units of acceleration, so that the ``U`` columns are
the identity and the QP stays well conditioned):

    M⁻¹J_k X_k + U_k ∈ [M⁻¹(F_min − F0_k) + M⁻¹J_k X̂_k, M⁻¹(F_max − F0_k) + M⁻¹J_k X̂_k]

with ``J_k = ∂F0/∂X`` at ``X̂_k``; its ``x_e, y_e`` columns are zero and not stored.

The rows are written by the compiled kernels of :mod:`sqp_tube.kernels.rows`
(the tube MPC's problems call them fused, through
:class:`~sqp_tube.ocp.linearization.Linearization`; the methods here serve the
comparison controllers and the tests).
"""

from __future__ import annotations

import numpy as np

from sqp_tube.kernels import model as _km
from sqp_tube.kernels import rows as _rows
from sqp_tube.ocp.structure import SparsityBuilder

__all__ = ["ShootingDynamics", "ThrustRows"]


def _c(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


def _stage_columns(table: np.ndarray, n: int) -> np.ndarray:
    """The sampling-instant columns ``0, 2, …, 2n − 2`` of a half-step reference table, as
    the kernels take them (C-contiguous)."""
    return _c(table[:, 0 : 2 * n : 2])


class ShootingDynamics:
    """Equality rows of the discrete dynamics for N stages.

    Parameters
    ----------
    builder : SparsityBuilder
    x : ndarray of int, shape (N+1, nx)
    u : ndarray of int, shape (N, nu)
    """

    def __init__(self, builder: SparsityBuilder, name: str, x: np.ndarray, u: np.ndarray) -> None:
        self.N, nx = x.shape[0] - 1, x.shape[1]
        self.rows = builder.rows(name, (self.N, nx))
        self.h_next = builder.a_entries(self.rows, x[1:])
        self.h_x = builder.a_entries(self.rows[:, :, None], x[:-1, None, :])
        self.h_u = builder.a_entries(self.rows[:, :, None], u[:, None, :])

    def index_blocks(self, slots) -> dict[str, np.ndarray]:
        """Where the per-step numbers go (:class:`sqp_tube.kernels.rows.IndexPack`)."""
        return {"dyn_hx": slots[self.h_x].index, "dyn_hu": slots[self.h_u].index, "dyn_rows": self.rows}

    def write_constant(self, slots, A_data: np.ndarray) -> None:
        A_data[slots[self.h_next].index] = 1.0

    def write(
        self,
        slots,
        A_data: np.ndarray,
        l: np.ndarray,
        u: np.ndarray,
        x_hat: np.ndarray,
        u_hat: np.ndarray,
        x_next: np.ndarray,
        Ad: np.ndarray,
        Bd: np.ndarray,
    ) -> None:
        """Write ``−Ad``, ``−Bd`` and the right-hand side for linearisation point
        ``x_hat`` (N, nx), ``u_hat`` (N, nu) with ``x_next = Φ(x_hat, u_hat)``."""
        _rows.dynamics_rows(
            slots[self.h_x].index.ravel(), slots[self.h_u].index.ravel(), self.rows.ravel(),
            _c(x_hat), _c(u_hat), _c(x_next), _c(Ad), _c(Bd), A_data, l, u,
        )  # fmt: skip


class ThrustRows:
    """Linearised, ``M⁻¹``-scaled thrust constraint rows for N stages.

    Parameters
    ----------
    x : ndarray of int, shape (N(+1), 6)
        State variables (only the first N stages are constrained).
    u : ndarray of int, shape (N, 3)
    """

    #: Columns of ``∂F0/∂X`` that can be nonzero (ψ_e, u_e, v_e, r_e).
    COLS = _rows.THRUST_COLS

    def __init__(self, builder: SparsityBuilder, name: str, x: np.ndarray, u: np.ndarray) -> None:
        self.N = u.shape[0]
        self.rows = builder.rows(name, (self.N, 3))
        self.h_x = builder.a_entries(self.rows[:, :, None], x[: self.N, None, self.COLS])
        self.h_u = builder.a_entries(self.rows, u)

    def index_blocks(self, slots) -> dict[str, np.ndarray]:
        """Where the per-step numbers go (:class:`sqp_tube.kernels.rows.IndexPack`)."""
        return {"thr_hx": slots[self.h_x].index, "thr_rows": self.rows}

    @staticmethod
    def offsets(Z: np.ndarray, table: np.ndarray, kernel_params: np.ndarray) -> np.ndarray:
        """``F0(Z_k, t_k)`` at the stages ``k < len(Z)``, shape (len(Z), 3): the compiled
        kernel on the sampling-instant columns ``0, 2, 4, …`` of the horizon's half-step
        reference table (:attr:`sqp_tube.steptime.HorizonReference.table`) — the values of
        :func:`sqp_tube.model.thrust_offset` without building a reference table of its own
        (that took about 0.2 ms a call in the SQP line search).

        Parameters
        ----------
        Z : ndarray, shape (n, 6)
            Error states of the stages.
        table : ndarray, shape (9, ≥ 2n − 1)
            The horizon's reference table.
        kernel_params : ndarray
            :attr:`sqp_tube.params.AUVParams.kernel_vector`.
        """
        F0 = np.empty((Z.shape[0], 3))
        _km.thrust_offset_rows(_c(Z), _stage_columns(table, Z.shape[0]), kernel_params, F0)
        return F0

    @staticmethod
    def offset_jacobians(Z: np.ndarray, table: np.ndarray, kernel_params: np.ndarray) -> np.ndarray:
        """``∂F0/∂Z`` at the stages ``k < len(Z)``, shape (len(Z), 3, 6), from the horizon's
        reference table as :meth:`offsets` (the values of
        :func:`sqp_tube.model.thrust_offset_jacobian` at the sampling instants)."""
        J = np.empty((Z.shape[0], 3, 6))
        _km.thrust_offset_jacobian_rows(_c(Z), _stage_columns(table, Z.shape[0]), kernel_params, J)
        return J

    def write_constant(self, slots, A_data: np.ndarray) -> None:
        A_data[slots[self.h_u].index] = 1.0

    def write(
        self,
        slots,
        A_data: np.ndarray,
        l: np.ndarray,
        u: np.ndarray,
        x_hat: np.ndarray,
        F0: np.ndarray,
        J: np.ndarray,
        m_inv: np.ndarray,
        f_min: np.ndarray,
        f_max: np.ndarray,
    ) -> None:
        """Write rows for linearisation points ``x_hat`` (N, 6), ``F0`` (N, 3), ``J`` (N, 3, 6)."""
        _rows.thrust_rows(
            slots[self.h_x].index.ravel(), self.rows.ravel(), _c(x_hat), _c(F0), _c(J),
            _c(m_inv), _c(f_min), _c(f_max), A_data, l, u,
        )  # fmt: skip

    def set_first_exact(
        self,
        l: np.ndarray,
        u: np.ndarray,
        x0: np.ndarray,
        F0_x0: np.ndarray,
        A_data: np.ndarray,
        slots,
        m_inv: np.ndarray,
        f_min: np.ndarray,
        f_max: np.ndarray,
    ) -> None:
        """Make stage 0 exact for a fixed initial state ``x0`` with ``F0(x0) = F0_x0``:
        with ``X_0 = x0`` the row reduces to ``U_0 ∈ M⁻¹([F_min, F_max] − F0(x0))``."""
        _rows.first_thrust_row(
            slots[self.h_x].index[0].ravel(), self.rows[0].ravel(), _c(x0), _c(F0_x0),
            _c(m_inv), _c(f_min), _c(f_max), A_data, l, u,
        )  # fmt: skip
