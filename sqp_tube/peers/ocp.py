"""A stage-wise NLP builder: the variable and constraint ordering of structured OCP solvers.

fatrop (``structure_detection="auto"``) and HPIPM (through ``sqpmethod``) read
the optimal-control structure off the order of the NLP: the variables stage by
stage, ``x_0, u_0, x_1, u_1, …, x_N``, and the constraints of each stage
together, in stage order — first the gap-closing rows of the transition
``x_{k+1} − φ_k(x_k, u_k) = 0`` (one per component of ``x_{k+1}``, in its
order), then the stage's own path rows, which may depend on ``x_k`` and ``u_k``
only. :class:`StagewiseOCP` is filled stage by stage (in any call order) and
emits that ordering, the ``equality`` flags fatrop needs and the dimensions
``N``, ``nx``, ``nu``, ``ng`` HPIPM needs; IPOPT and the dense QP solvers see
the same NLP.

Names index every block per stage, so that a solution (and its multipliers)
can be read, written and shifted one stage (:meth:`StagewiseOCP.shift`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

__all__ = ["StagewiseOCP", "OCPDims"]


@dataclasses.dataclass(frozen=True)
class OCPDims:
    """Stage dimensions of an OCP (HPIPM's manual structure)."""

    N: int
    nx: tuple[int, ...]
    nu: tuple[int, ...]
    ng: tuple[int, ...]

    def hpipm(self) -> dict[str, Any]:
        """``N`` and ``nx``, ``nu``, ``ng`` per stage (N+1 each; the last stage has no controls)."""
        if self.nu[-1] != 0:
            raise ValueError("HPIPM needs a last stage without controls")
        return {"N": self.N, "nx": list(self.nx), "nu": list(self.nu), "ng": list(self.ng)}


@dataclasses.dataclass
class _Stage:
    states: dict[str, Any] = dataclasses.field(default_factory=dict)
    controls: dict[str, Any] = dataclasses.field(default_factory=dict)
    bounds: dict[str, tuple[np.ndarray, np.ndarray]] = dataclasses.field(default_factory=dict)
    dynamics: dict[str, Any] | None = None
    rows: list[tuple[str, Any, np.ndarray, np.ndarray]] = dataclasses.field(default_factory=list)


class StagewiseOCP:
    """Variables, constraints and cost of an OCP with stages ``0 … N``.

    Parameters
    ----------
    ca : module
        The ``casadi`` module.
    N : int
        Number of transitions (stages ``0 … N``).

    Examples
    --------
    >>> import casadi as ca
    >>> ocp = StagewiseOCP(ca, 1)
    >>> x0, u0, x1 = ocp.state(0, "x", 1), ocp.control(0, "u", 1), ocp.state(1, "x", 1)
    >>> ocp.dynamics(0, x=x0 + u0)
    >>> ocp.add_cost(x1**2 + u0**2)
    >>> ocp.finalize()
    >>> ocp.dims.nx, ocp.dims.nu, ocp.dims.ng
    ((1, 1), (1, 0), (0, 0))
    """

    def __init__(self, ca: Any, N: int) -> None:
        if not isinstance(N, int) or N < 1:
            raise ValueError(f"N must be a positive int, got {N!r}")
        self.ca = ca
        self.N = N
        self._stages = [_Stage() for _ in range(N + 1)]
        self.cost: Any = 0
        self.x_index: dict[tuple[str, int], slice] = {}
        self.g_index: dict[tuple[str, int], slice] = {}
        self._done = False

    # -- declaration ----------------------------------------------------------------
    def _variable(self, kind: str, k: int, name: str, size: int, lb: Any, ub: Any) -> Any:
        if self._done:
            raise RuntimeError("the OCP is finalized")
        if not 0 <= k <= self.N:
            raise ValueError(f"stage must be in 0 … {self.N}, got {k}")
        st = self._stages[k]
        if name in st.states or name in st.controls:
            raise ValueError(f"variable {name!r} declared twice at stage {k}")
        sym = self.ca.SX.sym(f"{name}_{k}", size)
        getattr(st, kind)[name] = sym
        st.bounds[name] = (
            np.broadcast_to(np.asarray(lb, float), (size,)).copy(),
            np.broadcast_to(np.asarray(ub, float), (size,)).copy(),
        )
        return sym

    def state(self, k: int, name: str, size: int, lb: Any = -np.inf, ub: Any = np.inf) -> Any:
        """A state block of stage ``k`` (an ``SX`` column); ``lb``, ``ub`` its default bounds."""
        return self._variable("states", k, name, size, lb, ub)

    def control(self, k: int, name: str, size: int, lb: Any = -np.inf, ub: Any = np.inf) -> Any:
        """A control block of stage ``k`` (``k < N``: the last stage has states only)."""
        if k == self.N:
            raise ValueError("the last stage has no controls (HPIPM's OCP form)")
        return self._variable("controls", k, name, size, lb, ub)

    def dynamics(self, k: int, **next_states: Any) -> None:
        """The transition ``k → k+1``: ``next_states[name]`` is the value of state ``name``
        at stage ``k+1`` as an expression of stage ``k``; every state of ``k+1`` is needed."""
        if not 0 <= k < self.N:
            raise ValueError(f"dynamics stage must be in 0 … {self.N - 1}, got {k}")
        expected = set(self._stages[k + 1].states)
        if set(next_states) != expected:
            raise ValueError(f"dynamics of stage {k} must give exactly the states {sorted(expected)} of stage {k + 1}")
        self._stages[k].dynamics = dict(next_states)

    def constrain(self, k: int, name: str, expr: Any, lb: Any, ub: Any) -> None:
        """Path rows ``lb ≤ expr ≤ ub`` of stage ``k`` (``expr`` of stage ``k``'s variables)."""
        if not 0 <= k <= self.N:
            raise ValueError(f"stage must be in 0 … {self.N}, got {k}")
        n = int(expr.shape[0])
        lo = np.broadcast_to(np.asarray(lb, float), (n,)).copy()
        hi = np.broadcast_to(np.asarray(ub, float), (n,)).copy()
        self._stages[k].rows.append((name, expr, lo, hi))

    def add_cost(self, expr: Any) -> None:
        """Add ``expr`` to the objective."""
        self.cost = self.cost + expr

    # -- assembly ---------------------------------------------------------------------
    def finalize(self) -> None:
        """Fix the ordering; sets ``x``, ``g``, ``lbx``, ``ubx``, ``lbg``, ``ubg``,
        ``equality``, ``dims``, ``x_index``, ``g_index``."""
        ca = self.ca
        xs, lbx, ubx = [], [], []
        gs, lbg, ubg, eq = [], [], [], []
        nx, nu, ng = [], [], []
        ix = ig = 0
        for k, st in enumerate(self._stages):
            for blocks in (st.states, st.controls):
                for name, sym in blocks.items():
                    n = int(sym.shape[0])
                    xs.append(sym)
                    lbx.append(st.bounds[name][0])
                    ubx.append(st.bounds[name][1])
                    self.x_index[(name, k)] = slice(ix, ix + n)
                    ix += n
            nx.append(sum(int(s.shape[0]) for s in st.states.values()))
            nu.append(sum(int(s.shape[0]) for s in st.controls.values()))
            if k < self.N:
                if st.dynamics is None:
                    raise ValueError(f"stage {k} has no dynamics")
                for name, sym in self._stages[k + 1].states.items():
                    n = int(sym.shape[0])
                    gs.append(sym - st.dynamics[name])
                    lbg.append(np.zeros(n))
                    ubg.append(np.zeros(n))
                    eq += [True] * n
                    self.g_index[(f"dyn:{name}", k)] = slice(ig, ig + n)
                    ig += n
            n_path = 0
            for name, expr, lo, hi in st.rows:
                n = int(expr.shape[0])
                gs.append(expr)
                lbg.append(lo)
                ubg.append(hi)
                eq += list(np.isfinite(lo) & (lo == hi))
                self.g_index[(name, k)] = slice(ig, ig + n)
                ig += n
                n_path += n
            ng.append(n_path)
        self.x = ca.vertcat(*xs)
        self.g = ca.vertcat(*gs)
        self.lbx, self.ubx = np.concatenate(lbx), np.concatenate(ubx)
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.equality = [bool(e) for e in eq]
        self.dims = OCPDims(self.N, tuple(nx), tuple(nu), tuple(ng))
        self.nx_total, self.ng_total = ix, ig
        self._done = True

    # -- access -----------------------------------------------------------------------
    def get(self, w: np.ndarray, name: str, k: int) -> np.ndarray:
        """Block ``name`` of stage ``k`` in the flat primal vector ``w``."""
        return w[self.x_index[(name, k)]]

    def put(self, w: np.ndarray, name: str, k: int, value: Any) -> None:
        """Write block ``name`` of stage ``k`` into ``w``."""
        w[self.x_index[(name, k)]] = value

    def stack(self, w: np.ndarray, name: str, stages: range | None = None) -> np.ndarray:
        """Block ``name`` of every stage that has it (or of ``stages``), one row per stage."""
        ks = [k for k in range(self.N + 1) if (name, k) in self.x_index] if stages is None else list(stages)
        return np.stack([self.get(w, name, k) for k in ks])

    @staticmethod
    def shift(v: np.ndarray, index: dict[tuple[str, int], slice]) -> np.ndarray:
        """``v`` moved one stage earlier, block by block: stage ``k`` takes stage ``k+1``'s
        values where both have the block with the same size; the last keeps its own."""
        out = v.copy()
        for (name, k), sl in index.items():
            nxt = index.get((name, k + 1))
            if nxt is not None and nxt.stop - nxt.start == sl.stop - sl.start:
                out[sl] = v[nxt]
        return out
