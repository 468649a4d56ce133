"""Compiled numerics of the hot path (numba ``@njit``, cached on disk).

Every formula of the model, the discretisation and the QP rows exists once,
here; the public numpy functions (:mod:`sqp_tube.model`,
:mod:`sqp_tube.discretization`) and the problems' per-step linearisations call
these kernels. Submodules:

* :mod:`~sqp_tube.kernels.model` — thrust map ``F0`` and ``∂F0/∂Z``, the error
  dynamics' right-hand side, error coordinates (scalar loops, one stage at a time);
* :mod:`~sqp_tube.kernels.rk4` — RK4 of the error dynamics with exact
  sensitivities, with the error input or the thrust held;
* :mod:`~sqp_tube.kernels.rows` — the QP rows written straight into the frozen
  CSC data and bound arrays (dynamics, thrust, norm cut + box or cone data, the
  norms' curvature), and the fused per-problem linearisation and feedback calls.

The kernels are compiled on first use and cached next to their sources
(``__pycache__``), so later processes load them (see the README for the
measured compile and load times). They use IEEE arithmetic (no ``fastmath``),
in the same operation order as the formulas' docstrings.
"""

from sqp_tube.kernels._jit import jit

__all__ = ["jit"]
