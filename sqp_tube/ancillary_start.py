"""The first instant's Problem 2 converged by the Riccati solve alone (design §10.4).

The cold start's plan is bang-bang, and the first Problem 2 around it takes several SQP
iterations. With the norms linearised (cut + box) every QP of it is an LQ problem with a
small active set, which the active-set Riccati solve
(:class:`~sqp_tube.ocp.active_lq.ActiveSetLQ`) solves without a back-end. Measured on the
first instants of the six scenarios under both prediction holds
(``docs/results/cold-start.md``, twenty-fourth session): it converged in 7–16 SQP
iterations (1.2–6.2 ms) on 8 of 12, the first thrust within 2.7e-5 of the actuator range
of the exact-cone solve's, where the exact cones took 6–20 ms (4–11 SQP iterations of
1–2 ms interior-point QPs). On the other 4 (all under the thrust hold) the first QP holds
dependent rows or its active set does not settle, and the solve declines after about 1 ms.

:func:`converge_by_lq` runs that solve on a problem with an lq solver;
:class:`AncillaryRiccatiStart` is such a problem for a controller whose own Problem 2 has
exact cones, its solution taken up by the controller's (which goes on from it, as from
:class:`~sqp_tube.cold_start.AncillaryColdStart`'s for a controller with the linearised
norms).
"""

from __future__ import annotations

import time

import numpy as np

from sqp_tube.ancillary import AncillaryProblem
from sqp_tube.ocp.norms import NormMode
from sqp_tube.steptime import HorizonReference

__all__ = ["P2_LQ_FIRST_ITERATIONS", "AncillaryRiccatiStart", "OwnProblem2", "converge_by_lq"]

#: The most SQP iterations of the Riccati solve's attempt; converged means it ended before
#: them (measured: 7–16 where it converged).
P2_LQ_FIRST_ITERATIONS = 20
#: The backend of :class:`AncillaryRiccatiStart`'s problem: set up, never sent a QP
#: (``lq_only``).
RICCATI_START_BACKEND = "osqp"


def converge_by_lq(
    prob: AncillaryProblem, w: np.ndarray, y: np.ndarray | None, deadline_ns: int | None = None,
    reserve_s: float = 0.0, min_iterations: int | None = None,
) -> bool:  # fmt: skip
    """Problem 2, prepared with its measurement, solved by its lq solver alone
    (:meth:`~sqp_tube.ocp.problem.ShootingProblem.solve_from` with ``lq_only``).

    Parameters
    ----------
    prob : AncillaryProblem
        A Problem 2 with an :attr:`~sqp_tube.ocp.problem.ShootingProblem.lq` solver
        (linearised norms, ``p2_lq_solve``), prepared at ``(w, y)``.
    w, y : ndarray
        The prepared iterate and multipliers (``y`` may be None).
    deadline_ns : int, optional
        ``perf_counter_ns`` time by which the solve ends (none by default) …
    reserve_s : float, optional
        … this long before it.
    min_iterations : int, optional
        With a deadline: a solve that the deadline cut short after at least this many SQP
        iterations counts as well, with its last accepted iterate (``timing.cut_short``
        says so). None (default): only a converged solve counts.

    Returns
    -------
    bool
        Whether it converged (usable, fewer than :data:`P2_LQ_FIRST_ITERATIONS` SQP
        iterations, none cut short by the deadline), or was cut short after
        ``min_iterations``. ``prob.timing`` holds the solve's outcome either way (``lq_s``:
        the Riccati solves' time).
    """
    info = prob.solve_from(
        w, y, linearized=True, iterations=P2_LQ_FIRST_ITERATIONS, deadline_ns=deadline_ns, reserve_s=reserve_s,
        lq_only=True,
    )  # fmt: skip
    timing = prob.timing
    if not info.usable or timing.sqp_iterations >= P2_LQ_FIRST_ITERATIONS:
        return False
    if timing.cut_short:
        return min_iterations is not None and timing.sqp_iterations >= min_iterations
    return True


class OwnProblem2:
    """A Problem 2 of its own, in another norm treatment than the controller's, for the
    controller's first instants: set up and its kernels loaded at construction; it poses the
    instant the controller's Problem 2 was prepared for and hands a usable solution over.
    The base of :class:`AncillaryRiccatiStart` and :class:`~sqp_tube.cold_start.AncillaryColdStart`.

    Parameters
    ----------
    p2 : AncillaryProblem
        The controller's Problem 2.
    cfg : TubeMPCConfig
        This problem's configuration (the controller's with another ``norm_mode``).
    backend : str
        This problem's back-end.
    ref0 : HorizonReference
        A reference to set the problem up with (construction only).
    z_bar, v_bar : ndarray
        A nominal plan to set it up with.
    """

    def __init__(self, p2: AncillaryProblem, cfg, backend: str, ref0: HorizonReference, z_bar: np.ndarray,
                 v_bar: np.ndarray) -> None:  # fmt: skip
        self.prob = AncillaryProblem(p2.params, cfg, backend, path=p2.path)
        self.s0 = cfg.initial_tube()
        self.prob.setup(ref0, z_bar, v_bar, self.s0)
        self.prob.warm_up(self.prob.cold_guess(self.s0))  # (numba loads its kernels here, no back-end)

    def _pose(self, p2: AncillaryProblem, guess: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """This problem prepared at ``p2``'s instant (its reference, nominal plan, tube size,
        measurement) from the cold guess, or from ``guess``; returns the prepared iterate."""
        w, y = self.prob.prepare(p2.ref, p2.z_bar, p2.v_bar, p2.s0, True, guess=guess)
        self.prob.insert_measurement(w, p2.x0)
        return w, y

    def _hand_over(self, p2: AncillaryProblem, usable: bool) -> None:
        """``p2`` takes this problem's solution up with its timing if ``usable`` (no
        multipliers: they belong to the other norm treatment's rows); this problem then
        forgets it (its next solve starts from the cold guess)."""
        if usable:
            p2.adopt(self.prob.z.copy(), None)
            p2.timing.copy_from(self.prob.timing)
        self.prob.reset_warm_start()


class AncillaryRiccatiStart(OwnProblem2):
    """The first instant's Problem 2 with the linearised norms, solved by the Riccati solve
    alone, for a controller whose own Problem 2 has exact cones (the first thrusts of the
    two converged solutions differ by 1.7e-5 of the actuator range on paper-w1's first
    instant, 1.2e-6 on paper-w2's).

    Parameters
    ----------
    p2 : AncillaryProblem
        The controller's Problem 2 (``norm_mode="soc"``).
    ref0, z_bar, v_bar : HorizonReference, ndarray
        As for :class:`OwnProblem2`; the problem is also solved once on them, so that the
        attempt's code paths are loaded at construction.
    """

    def __init__(self, p2: AncillaryProblem, ref0: HorizonReference, z_bar: np.ndarray, v_bar: np.ndarray) -> None:
        if p2.cfg.norm_mode != NormMode.SOC.value:
            raise ValueError("AncillaryRiccatiStart is for a Problem 2 with norm_mode='soc'")
        cfg = p2.cfg.replace(norm_mode=NormMode.LINEARIZED.value, p2_lq_solve=True, qp_options={})
        super().__init__(p2, cfg, RICCATI_START_BACKEND, ref0, z_bar, v_bar)
        w, y = self.prob.prepare(ref0, z_bar, v_bar, self.s0, True)
        self.prob.insert_measurement(w, z_bar[0])
        t0 = time.perf_counter_ns()
        converge_by_lq(self.prob, w, y)  # (and the attempt's own paths)
        #: One SQP iteration of the attempt from the construction data (s, its wall time over
        #: its iterations): the first estimate of a budgeted attempt's time.
        self.rti_s = (time.perf_counter_ns() - t0) * 1e-9 / max(self.prob.timing.sqp_iterations, 1)
        self.prob.reset_warm_start()

    def solve_into(
        self, p2: AncillaryProblem, deadline_ns: int | None = None, reserve_s: float = 0.0,
        min_iterations: int | None = None,
    ) -> tuple[bool, float]:  # fmt: skip
        """Solve the instant ``p2`` was prepared for from the cold guess
        (:func:`converge_by_lq`); if it converged, ``p2`` takes the solution up (without
        multipliers: they belong to the cut + box rows) with this solve's timing.

        Parameters
        ----------
        p2 : AncillaryProblem
            The controller's Problem 2, prepared (reference, nominal plan, tube size) and
            with its measurement.
        deadline_ns : int, optional
            ``perf_counter_ns`` time by which the solve ends (none by default) …
        reserve_s : float, optional
            … this long before it.
        min_iterations : int, optional
            With a deadline: a solve it cut short after this many SQP iterations is taken
            up too (:func:`converge_by_lq`).

        Returns
        -------
        converged : bool
            Whether ``p2`` took a solution up (if not, it is left as it was).
        lq_s : float
            The Riccati solves' time (s).
        """
        w, y = self._pose(p2)
        converged = converge_by_lq(self.prob, w, y, deadline_ns, reserve_s, min_iterations)
        lq_s = self.prob.timing.lq_s
        self._hand_over(p2, converged)
        return converged, lq_s
