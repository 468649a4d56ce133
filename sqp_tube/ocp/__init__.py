"""A small multiple-shooting OCP layer: fixed QP sparsity, data written in place.

Shared by Problem 1, Problem 2 and the comparison controllers:

- :mod:`.structure` — variables, rows and sparse "slots" whose values are
  written each step into the frozen CSC data arrays;
- :mod:`.norms` — soft norm constraints, linearised (cut + box) or exact SOC;
- :mod:`.qp` — the QP data arrays, the back-end call with timing, warm starts.
"""

from sqp_tube.ocp.norms import NormMode, SoftNormConstraints
from sqp_tube.ocp.qp import QPWorkspace, SolveInfo
from sqp_tube.ocp.structure import Slot, SparsityBuilder

__all__ = ["NormMode", "QPWorkspace", "Slot", "SoftNormConstraints", "SolveInfo", "SparsityBuilder"]
