"""One problem's per-step linearisation as one compiled call.

A :class:`Linearization` is built once per problem, after its layout: it packs
the slot and row indices of the dynamics, thrust and norm blocks
(:class:`sqp_tube.kernels.rows.IndexPack`), keeps the constant numbers the
kernel needs (parameters, limits, ``Q̄`` and its factor) and the work arrays of
the horizon's shape, and calls :func:`sqp_tube.kernels.rows.linearize`, which
writes straight into the problem's :class:`~sqp_tube.ocp.qp.QPWorkspace`
arrays. Nothing is allocated per call.
"""

from __future__ import annotations

import numpy as np

from sqp_tube.kernels import rows as _rows
from sqp_tube.ocp.norms import NormMode, SoftNormConstraints

__all__ = ["Linearization"]

_EMPTY = np.zeros(0)
_EMPTY2 = np.zeros((0, 6))


class Linearization:
    """The compiled linearisation of one shooting problem.

    Parameters
    ----------
    problem : ShootingProblem
        The laid-out problem (its ``slots``, ``ws``, ``dyn``, ``thrust``).
    N : int
        Stages.
    params : AUVParams
    f_min, f_max : ndarray, shape (3,)
        Thrust limits of the problem's thrust rows (α-scaled for Problem 1).
    dt : float
        δ.
    families : two SoftNormConstraints
        The problem's norm families, in the order of the kernel's two family slots.
    extra : dict
        Further problem-level blocks (``init``, ``var_x``, ``var_u``, ``track_q``, ``term_rows``).
    center0, beta0, center1, beta1 : ndarray
        The two norm families' centres and bounds: the problem's own arrays, which it updates
        in place and every linearisation reads (kept, not copied).
    substeps : int, optional
        RK4 steps per stage of the thrust hold.
    thrust_hold : bool, optional
        The prediction holds the thrust (else the error input).
    z_track, W_track : ndarray, optional
        The tracking reference and its weight (``q = −δ W_track z_track``, Problem 2), kept
        as the centres are.
    """

    def __init__(
        self,
        problem,
        N: int,
        params,
        f_min: np.ndarray,
        f_max: np.ndarray,
        dt: float,
        families: tuple[SoftNormConstraints, SoftNormConstraints],
        extra: dict,
        *,
        center0: np.ndarray,
        beta0: np.ndarray,
        center1: np.ndarray,
        beta1: np.ndarray,
        substeps: int = 1,
        thrust_hold: bool = False,
        z_track: np.ndarray = _EMPTY2,
        W_track: np.ndarray | None = None,
    ) -> None:
        slots = problem.slots
        blocks = {**problem.dyn.index_blocks(slots), **problem.thrust.index_blocks(slots), **extra}
        self.pack = _rows.IndexPack(blocks, [f.index_blocks(slots) for f in families])
        self.ws = problem.ws
        self.P = params.kernel_vector
        self.m_inv = 1.0 / params.mass_matrix_diag
        self.f_min = np.array(f_min, dtype=float)
        self.f_max = np.array(f_max, dtype=float)
        self.dt = float(dt)
        fam = families[0]
        self.soc = fam.mode is NormMode.SOC
        self.Qbar = np.ascontiguousarray(fam.Qbar)
        self.L = np.ascontiguousarray(fam.L)
        self.box_w = np.ascontiguousarray(fam.box_w)
        self.floor = float(fam.curvature_floor)
        self.g = self.ws.g if self.ws.g is not None else _EMPTY
        self.q_curv = problem._q_curv
        self._no_y = np.zeros(problem.m)
        self.Xh = np.empty((N, 6))
        self.Uh = np.empty((N, 3))
        self.Xn = np.empty((N, 6))
        self.Ad = np.empty((N, 6, 6))
        self.Bd = np.empty((N, 6, 3))
        self.F0 = np.empty((N, 3))
        self.J = np.empty((N, 3, 6))
        self._no_W = np.zeros((6, 6))
        self.F0_x0 = np.empty((1, 3))
        ws = self.ws
        # the kernel's arguments in its order, built once with the problem's own arrays: a
        # call replaces the four that change (:meth:`write`), so a step pays neither the
        # attribute look-ups nor the keyword arguments (2.2 µs of 14.3 a linearisation,
        # paired in one process: ``docs/results/hot-path-limits.md``, twentieth session)
        self._args: list = [
            None, None, self.P, self.m_inv, self.f_min, self.f_max, self.dt, int(substeps), bool(thrust_hold),
            self.pack.data, self.pack.offsets, None,
            center0, beta0, center1, beta1, self.Qbar, self.box_w, self.L, self.soc,
            False, self._no_y, self.floor,
            z_track, self._no_W if W_track is None else W_track,
            ws.A_data, ws.l, ws.u, ws.q, self.g, ws.P_data, self.q_curv,
            self.Xh, self.Uh, self.Xn, self.Ad, self.Bd, self.F0, self.J,
        ]  # fmt: skip

    def write(self, w: np.ndarray, R: np.ndarray, init_vals: np.ndarray, y_lin: np.ndarray | None) -> bool:
        """Linearise at ``w`` (reference table ``R``, initial-state rows' values
        ``init_vals``) and write the QP data; True if norm curvature was added (``y_lin``
        given and a multiplier positive, linearised norms only)."""
        a = self._args
        a[0], a[1], a[11] = w, R, init_vals
        if y_lin is None:
            a[20], a[21] = False, self._no_y
        else:
            a[20], a[21] = True, y_lin
        return _rows.linearize(*a)

    def insert_measurement(self, x0: np.ndarray, s0: float, R: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Feedback: ``X_0 = x0`` (and ``S_0 = s0``), the stage-0 thrust row exact at ``x0``
        (reference at column 0 of ``R``); returns ``F0(x0, t0)`` (a work array, shape (3,))."""
        ws = self.ws
        _rows.insert_measurement(
            x0, s0, R, 0, self.P, self.m_inv, self.f_min, self.f_max,
            self.pack.data, self.pack.offsets, ws.A_data, ws.l, ws.u, w, self.F0_x0,
        )  # fmt: skip
        return self.F0_x0[0]
