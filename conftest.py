"""Collection rules for the doctests of the package (``--doctest-modules``).

The CasADi peers (``sqp_tube.peers``) need the ``bench`` extra: without CasADi their
modules cannot be imported, so their doctests are not collected (their tests skip).
"""

import importlib.util

collect_ignore_glob = [] if importlib.util.find_spec("casadi") else ["sqp_tube/peers/*.py"]
