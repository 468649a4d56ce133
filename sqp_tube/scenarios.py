"""Simulation scenarios: a path, a disturbance, an initial error and the run's timing.

The two paper scenarios are design §11 exactly (paper §V): the sinusoid
``x_m = t, y_m = sin t``, ``X_e(0) = [0.8, 0.8, 0, 0, 0, 0]``, 20 s at δ = 0.1 s,

* ``paper-w1``: disturbance ω1, α = 0.95, declared bound ω̄1 = [90, 250, 10];
* ``paper-w2``: disturbance ω2, α = 0.8, declared bound ω̄2 = [180, 700, 40].

The other scenarios put the paper's controller on the other paths of
:mod:`sqp_tube.paths` under the modest disturbance ω1. Scenarios are built
fresh by :func:`get` (paths cache their heading tables, so each run gets its own).

>>> from sqp_tube import scenarios
>>> scenarios.get("paper-w1").alpha
0.95
>>> scenarios.names()[:2]
['paper-w1', 'paper-w2']
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sqp_tube import model
from sqp_tube.config import TubeMPCConfig
from sqp_tube.disturbances import Disturbance, Omega1, Omega2
from sqp_tube.paths import Circle, Lemniscate, Line, Path, Sinusoid, Waypoints

__all__ = [
    "Scenario",
    "PAPER_INITIAL_ERROR",
    "paper_w1",
    "paper_w2",
    "circle_w1",
    "lemniscate_w1",
    "line_w1",
    "waypoints_w1",
    "get",
    "names",
]

#: ``X_e(0)`` of the paper's scenario (design §11).
PAPER_INITIAL_ERROR = (0.8, 0.8, 0.0, 0.0, 0.0, 0.0)


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Scenario:
    """One closed-loop experiment: what to track, what disturbs it, from where, how long.

    Parameters
    ----------
    name : str
        Identifier used on the command line and in reports (``"paper-w1"``).
    path : sqp_tube.paths.Path
        The path ``p_m(t)`` to track.
    disturbance : Disturbance or None
        The disturbance the *plant* feels (``None``: undisturbed).
    initial_error : array_like, shape (6,)
        Error state ``X_e(0) = [x_e, y_e, ψ_e, u_e, v_e, r_e]`` at ``t = 0``.
    duration : float
        Simulated time (s), positive; ``round(duration / dt)`` steps are run.
    dt : float
        Sampling interval δ (s), positive.
    alpha : float
        Scaling α ∈ (0, 1] of the nominal thrust limits (paper Remark 1).
    omega_bar : array_like, shape (3,), optional
        Bound ω̄ declared to the controller (force units); default: the
        disturbance's own declared bound (zeros without a disturbance).
    plant_substeps : int
        RK4 substeps of the plant per interval (design §1 default 10).
    description : str
        One line for reports.

    Raises
    ------
    TypeError, ValueError
        On a field of the wrong type or value (the message names the field).
    """

    name: str
    path: Path
    disturbance: Disturbance | None
    initial_error: np.ndarray
    duration: float = 20.0
    dt: float = 0.1
    alpha: float = 0.95
    omega_bar: np.ndarray | None = None
    plant_substeps: int = 10
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Scenario.name must be a non-empty str, got {self.name!r}")
        if not isinstance(self.path, Path):
            raise TypeError(f"Scenario.path must be a sqp_tube.paths.Path, got {type(self.path).__name__}")
        if self.disturbance is not None and not isinstance(self.disturbance, Disturbance):
            raise TypeError(
                "Scenario.disturbance must be a sqp_tube.disturbances.Disturbance or None, "
                f"got {type(self.disturbance).__name__}"
            )
        x0 = model.check_state(self.initial_error, "Scenario.initial_error")
        if x0.shape != (6,):
            raise ValueError(f"Scenario.initial_error must have shape (6,), got {x0.shape}")
        object.__setattr__(self, "initial_error", _readonly(x0.copy()))
        for fname in ("duration", "dt"):
            v = getattr(self, fname)
            if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
                raise TypeError(f"Scenario.{fname} must be a real number (s), got {v!r}")
            if not math.isfinite(float(v)) or float(v) <= 0.0:
                raise ValueError(f"Scenario.{fname} must be positive and finite, got {v!r}")
            object.__setattr__(self, fname, float(v))
        if self.duration < self.dt:
            raise ValueError(f"Scenario.duration ({self.duration}) must be at least dt ({self.dt})")
        if not (0.0 < float(self.alpha) <= 1.0):
            raise ValueError(f"Scenario.alpha must lie in (0, 1], got {self.alpha!r}")
        object.__setattr__(self, "alpha", float(self.alpha))
        if self.omega_bar is None:
            wb = np.zeros(3) if self.disturbance is None else np.array(self.disturbance.bound, dtype=float)
        else:
            wb = np.array(self.omega_bar, dtype=float)
        if wb.shape != (3,) or not np.all(np.isfinite(wb)) or np.any(wb < 0.0):
            raise ValueError(f"Scenario.omega_bar must be 3 finite non-negative numbers, got {self.omega_bar!r}")
        object.__setattr__(self, "omega_bar", _readonly(wb))
        n = self.plant_substeps
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"Scenario.plant_substeps must be an integer >= 1, got {n!r}")

    @property
    def n_steps(self) -> int:
        """Number of sampling instants simulated, ``round(duration / dt)``."""
        return int(round(self.duration / self.dt))

    def controller_config(self, base: TubeMPCConfig | None = None) -> TubeMPCConfig:
        """``base`` (default :class:`TubeMPCConfig`) with this scenario's ``dt``, ``alpha``
        and ``omega_bar``.

        Parameters
        ----------
        base : TubeMPCConfig, optional
            The settings to start from.
        """
        base = TubeMPCConfig() if base is None else base
        if not isinstance(base, TubeMPCConfig):
            raise TypeError(f"base must be a TubeMPCConfig or None, got {type(base).__name__}")
        return base.replace(dt=self.dt, alpha=self.alpha, omega_bar=self.omega_bar.copy())

    def initial_state(self) -> np.ndarray:
        """Vehicle state ``[x, y, ψ, u, v, r]`` at ``t = 0`` whose error state is
        :attr:`initial_error` (:func:`sqp_tube.model.vehicle_state`)."""
        return model.vehicle_state(self.initial_error, self.path.reference(0.0))

    def replace(self, **changes) -> Scenario:
        """A copy with some fields changed (validated), e.g. ``duration=5.0``.

        Parameters
        ----------
        **changes
            Field values to change, by name.
        """
        return dataclasses.replace(self, **changes)


# ------------------------------------------------------------------------- scenarios
def paper_w1() -> Scenario:
    """design §11 under ω1: sinusoid, X_e(0) = [0.8, 0.8, 0, 0, 0, 0], 20 s, α = 0.95, ω̄1."""
    return Scenario(
        name="paper-w1",
        path=Sinusoid(),
        disturbance=Omega1(),
        initial_error=np.array(PAPER_INITIAL_ERROR),
        alpha=0.95,
        omega_bar=np.array([90.0, 250.0, 10.0]),
        description="paper §V-B.1 (Figs. 3-6): sinusoid x_m = t, y_m = sin t under omega1, alpha 0.95",
    )


def paper_w2() -> Scenario:
    """design §11 under ω2: sinusoid, X_e(0) = [0.8, 0.8, 0, 0, 0, 0], 20 s, α = 0.8, ω̄2."""
    return Scenario(
        name="paper-w2",
        path=Sinusoid(),
        disturbance=Omega2(),
        initial_error=np.array(PAPER_INITIAL_ERROR),
        alpha=0.8,
        omega_bar=np.array([180.0, 700.0, 40.0]),
        description="paper §V-B.2 (Figs. 7-10): sinusoid x_m = t, y_m = sin t under omega2, alpha 0.8",
    )


def circle_w1() -> Scenario:
    """A circle of radius 10 m at 1 m/s (r_m = 0.1 rad/s) under ω1, from the paper's X_e(0)."""
    return Scenario(
        name="circle-w1",
        path=Circle(radius=10.0, speed=1.0),
        disturbance=Omega1(),
        initial_error=np.array(PAPER_INITIAL_ERROR),
        description="circle, radius 10 m at 1 m/s, under omega1, alpha 0.95",
    )


def lemniscate_w1() -> Scenario:
    """A figure eight 10 m × 5 m (speed 1 to 1.41 m/s) under ω1, from the paper's X_e(0)."""
    return Scenario(
        name="lemniscate-w1",
        path=Lemniscate(size=10.0, frequency=0.1),
        disturbance=Omega1(),
        initial_error=np.array(PAPER_INITIAL_ERROR),
        description="lemniscate of Gerono 10 m x 5 m (1-1.41 m/s) under omega1, alpha 0.95",
    )


def line_w1() -> Scenario:
    """A straight line at 1 m/s, heading 30°, under ω1, with an extra heading error of 0.3 rad."""
    return Scenario(
        name="line-w1",
        path=Line(heading=math.radians(30.0), speed=1.0),
        disturbance=Omega1(),
        initial_error=np.array([0.8, 0.8, 0.3, 0.0, 0.0, 0.0]),
        description="straight line at 1 m/s heading 30 deg under omega1, psi_e(0) = 0.3 rad",
    )


#: Waypoints of :func:`waypoints_w1` (m): about 28 s of travel at 1 m/s.
WAYPOINTS = ((0.0, 0.0), (5.0, 2.0), (10.0, -1.0), (15.0, 2.0), (20.0, 0.0), (25.0, 1.0))


def waypoints_w1() -> Scenario:
    """A quintic spline through six waypoints at 1 m/s under ω1, from the paper's X_e(0)."""
    return Scenario(
        name="waypoints-w1",
        path=Waypoints(np.array(WAYPOINTS), speed=1.0),
        disturbance=Omega1(),
        initial_error=np.array(PAPER_INITIAL_ERROR),
        description="quintic spline through 6 waypoints at 1 m/s under omega1, alpha 0.95",
    )


_REGISTRY: dict[str, Callable[[], Scenario]] = {
    "paper-w1": paper_w1,
    "paper-w2": paper_w2,
    "circle-w1": circle_w1,
    "lemniscate-w1": lemniscate_w1,
    "line-w1": line_w1,
    "waypoints-w1": waypoints_w1,
}


def names() -> list[str]:
    """Names accepted by :func:`get`, the paper's first."""
    return list(_REGISTRY)


def get(name: str) -> Scenario:
    """A fresh :class:`Scenario` by name.

    Parameters
    ----------
    name : str
        A scenario name (:func:`names`), e.g. ``"paper-w1"``.

    Raises
    ------
    ValueError
        For an unknown name; the message lists the known ones.
    """
    factory = _REGISTRY.get(name) if isinstance(name, str) else None
    if factory is None:
        raise ValueError(f"unknown scenario {name!r}; known scenarios: {', '.join(names())}")
    return factory()
