"""Reference trajectories from planar paths (design §2, paper §II-B).

A path gives ``p_m(t) = [x_m, y_m]`` and its first three time derivatives; the
:class:`Reference` of the vehicle follows from them (:mod:`sqp_tube.paths.base`).
The package holds the base classes (:class:`Path`, :class:`FromFunction`,
:class:`Reference`; :mod:`~sqp_tube.paths.base`), the analytic paths
(:class:`Sinusoid`, :class:`Circle`, :class:`Lemniscate`, :class:`Line`;
:mod:`~sqp_tube.paths.analytic`) and the spline through waypoints
(:class:`Waypoints`; :mod:`~sqp_tube.paths.waypoints`).
"""

from sqp_tube.paths.analytic import Circle, Lemniscate, Line, Sinusoid
from sqp_tube.paths.base import (
    _REF_FIELDS,
    MIN_SPEED,
    Derivatives,
    FromFunction,
    Path,
    Reference,
    reference_from_derivatives,
)
from sqp_tube.paths.waypoints import Waypoints

__all__ = [
    "Reference",
    "Path",
    "FromFunction",
    "Sinusoid",
    "Circle",
    "Lemniscate",
    "Line",
    "Waypoints",
    "Derivatives",
    "MIN_SPEED",
    "reference_from_derivatives",
    "_REF_FIELDS",
]
