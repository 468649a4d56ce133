"""Numbers too small to mean anything, set to zero before they become subnormal.

The nominal system is undisturbed and its MPC drives it to the origin: on a long run the
nominal state, Problem 1's plan and the multipliers that scale with them decay
geometrically (about 16 decades per 1000 steps on paper-w1 with a step budget), and so do
ADMM's near-zero slack values warm-started step after step. Below 2.2e-308 they become
subnormal floats, on which every arithmetic operation takes a slow microcode path: the
QP solves and the linearisations of a step then take several times longer (a soak's
median step doubled after some 45 000 steps). :func:`flush_tiny` sets every entry below
:data:`TINY` to exactly zero, far below any physical resolution and far enough above the
subnormal range that products of a few such numbers stay normal.
"""

from __future__ import annotations

from sqp_tube.kernels._jit import jit

__all__ = ["TINY", "flush_tiny"]

#: Magnitude below which a stored iterate's entry is set to zero.
TINY = 1e-100


@jit
def flush_tiny(a, tiny):
    """Set the entries of the 1-D array ``a`` with ``|a_i| < tiny`` to zero, in place;
    returns how many were non-zero before."""
    n = 0
    for i in range(a.shape[0]):
        v = a[i]
        if v != 0.0 and abs(v) < tiny:
            a[i] = 0.0
            n += 1
    return n
