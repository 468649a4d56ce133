"""The longest horizon a tightening admits, and closed-loop runs at it (design §9.2).

A *tightening* here is a set of :class:`~sqp_tube.config.TubeMPCConfig` changes
that fixes how ``μ_k`` is obtained: the paper's Lipschitz constants, Lipschitz
constants computed over a ball of radius ρ (``L_x = L_omega = "auto"``,
``design_radius = ρ``), or the contraction tightening over a ball
(``tightening_kind = "contraction"``, ``design_radius = ρ``).
:func:`accepted_horizon` finds the longest ``N1 = N2 = N`` (or ``N1 = max(N, min_n1)``)
that :func:`~sqp_tube.tube.design.resolve_config` (what :class:`~sqp_tube.TubeMPC`
runs at construction) accepts — and, given Problem 1's reach from the run's initial
error (:func:`~sqp_tube.tube.reach.nominal_reach`), whose N1 reaches the terminal
set — or the reason none is; :func:`run_at_horizon` runs the closed loop there and
returns its fallbacks, tube containment and tracking error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sqp_tube.config import TubeMPCConfig
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path
from sqp_tube.tube.design import MAX_HORIZON, longest_horizon, resolve_config
from sqp_tube.tube.reach import NominalReach, check_reach

__all__ = ["Tightening", "HorizonVerdict", "tightenings", "accepted_horizon", "run_at_horizon"]


@dataclass(frozen=True)
class Tightening:
    """A named set of :class:`TubeMPCConfig` changes that fixes the tightening μ_k.

    Attributes
    ----------
    label : str
        Human-readable name, e.g. ``"lipschitz (computed, ρ = 5)"``.
    changes : dict
        Field changes applied to the scenario's configuration.
    """

    label: str
    changes: dict[str, Any] = field(default_factory=dict)

    def config(self, base: TubeMPCConfig) -> TubeMPCConfig:
        """``base`` with :attr:`changes` applied (validated)."""
        return base.replace(**self.changes)


def tightenings(radii: list[float] | tuple[float, ...]) -> list[Tightening]:
    """The paper's tightening, then Lipschitz and contraction tightenings computed over each radius.

    Raises
    ------
    ValueError
        If a radius is not positive and finite.
    """
    out = [Tightening("lipschitz (paper: L_x = 1.8, L_ω = 0.001)")]
    for r in radii:
        if isinstance(r, bool) or not (isinstance(r, int | float) and math.isfinite(r) and r > 0):
            raise ValueError(f"tightenings: radii must be positive and finite, got {r!r}")
    out += [Tightening(f"lipschitz (computed, ρ = {r:.3g})",
                       {"L_x": "auto", "L_omega": "auto", "design_radius": float(r)}) for r in radii]
    out += [Tightening(f"contraction (ρ = {r:.3g})",
                       {"tightening_kind": "contraction", "design_radius": float(r)}) for r in radii]
    return out


@dataclass(frozen=True)
class HorizonVerdict:
    """What the design says of one tightening on one scenario.

    Attributes
    ----------
    horizon : int
        The longest accepted N2 (≤ the cap); 0 if none is.
    config : TubeMPCConfig or None
        The resolved configuration at that horizon (None if none is accepted).
    reason : str
        Why no horizon, or no longer one, is accepted (the design's message).
    """

    horizon: int
    config: TubeMPCConfig | None
    reason: str


def accepted_horizon(config: TubeMPCConfig, params: AUVParams, path: Path, cap: int = MAX_HORIZON,
                     min_n1: int = 1, reach: NominalReach | None = None) -> HorizonVerdict:
    """The longest ``N2 = N ≤ cap`` (with ``N1 = max(N, min_n1)``) that :func:`resolve_config` accepts.

    The tightening bounds N2 only; ``min_n1`` keeps Problem 1's horizon from
    shrinking with it (``min_n1 = 1``: ``N1 = N2``). The candidate is the longest
    horizon whose resolved μ_k fits under S̄; it is then confirmed by resolving the
    configuration at that horizon (the reference ranges of the design depend on N1),
    stepping down until accepted.

    With ``reach`` (Problem 1 from the run's initial error, :func:`~sqp_tube.tube.reach.nominal_reach`)
    the horizon must also let Problem 1 reach its terminal set: ``N1 ≥ reach.horizon``, and
    Problem 1 solved at that N1 from ``reach.z0`` must end in its sets (:func:`check_reach`).
    A shorter N only shortens N1, so when the longest accepted N has ``N1`` short of the
    reach, no horizon of this layout works and the verdict is 0 with the reach's reason
    (use ``min_n1 = reach.horizon`` for the layout that keeps N1 long enough).
    """
    if isinstance(cap, bool) or not isinstance(cap, int) or cap < 1:
        raise ValueError(f"accepted_horizon: cap must be a positive integer, got {cap!r}")
    if isinstance(min_n1, bool) or not isinstance(min_n1, int) or min_n1 < 1:
        raise ValueError(f"accepted_horizon: min_n1 must be a positive integer, got {min_n1!r}")
    verdict = _tightening_horizon(config, params, path, cap, min_n1)
    if reach is None or verdict.config is None:
        return verdict
    if not reach.reaches(verdict.config.n1):
        return HorizonVerdict(0, None, reach.reason(verdict.config.n1))
    try:  # N1 beyond the shortest: solved, not taken on trust (see sqp_tube.tube.reach)
        check_reach(verdict.config, params, path, reach.z0, t0=reach.t0, cap=cap)
    except ValueError as exc:
        return HorizonVerdict(0, None, str(exc))
    return verdict


def _tightening_horizon(config: TubeMPCConfig, params: AUVParams, path: Path, cap: int,
                        min_n1: int) -> HorizonVerdict:
    """:func:`accepted_horizon` without Problem 1's reach: the tightening's verdict only."""

    def _resolve(cfg: TubeMPCConfig, n: int, params: AUVParams, path: Path) -> TubeMPCConfig:
        return resolve_config(cfg.replace(n1=max(n, min_n1), n2=n), params, path)

    try:
        first = _resolve(config, 1, params, path)
    except ValueError as exc:
        return HorizonVerdict(0, None, str(exc))
    n = min(longest_horizon(first.replace(n1=max(cap, min_n1), n2=cap).tightening(), first.S_max), cap)
    reason = "" if n < cap else f"capped at N = {cap}"
    while n >= 1:
        try:
            resolved = _resolve(config, n, params, path)
        except ValueError as exc:  # the range over a longer run changed the constants
            reason = str(exc)
            n -= 1
            continue
        if not reason and n < cap:
            try:
                _resolve(config, n + 1, params, path)
            except ValueError as exc:
                reason = str(exc)
        return HorizonVerdict(n, resolved, reason)
    return HorizonVerdict(0, None, reason)


def _unsolved(counts: dict | None) -> int:
    return int(sum(v for k, v in (counts or {}).items() if k != "solved"))


def run_at_horizon(scenario: Any, config: TubeMPCConfig, backend: str, params: AUVParams | None = None,
                   plant: Any = None) -> dict[str, Any]:
    """Closed loop of the tube MPC with ``config`` on ``scenario``; the metrics that judge the tube.

    Returns
    -------
    dict
        ``fallbacks``, ``p1_fallbacks``, ``p2_fallbacks`` (steps on the shifted plan, in
        all and because Problem 1 / Problem 2 failed), ``steps``, ``tube_containment_share``,
        ``tube_largest_violation``,
        ``max_slack_excl0``, ``rms_position_after_2s`` (m), ``p1_unsolved`` and ``p2_unsolved``
        (steps whose QP of Problem 1 / 2 ended in a status other than ``"solved"``) and the
        raw :meth:`SimResult.metrics` as ``metrics``; ``visited_radius``: the largest
        ``‖X̃_e‖_Q̄`` and ``‖Z_nom‖_Q̄`` of the run (:func:`sqp_tube.report.visited_radius`).
    """
    from sqp_tube.controller import TubeMPC
    from sqp_tube.report import visited_radius
    from sqp_tube.simulation import simulate

    params = AUVParams() if params is None else params
    ctrl = TubeMPC(scenario.path, params, config, backend=backend)
    result = simulate(ctrl, scenario, plant=plant)
    m = result.metrics()
    return {
        "fallbacks": int(m["fallbacks"]),
        "p1_fallbacks": int(np.sum(ctrl.history.column("p1_fallback"))),
        "p2_fallbacks": int(np.sum(ctrl.history.column("p2_fallback"))),
        "steps": int(len(result.times)),
        "tube_containment_share": m["tube_containment_share"],
        "tube_largest_violation": m["tube_largest_violation"],
        "max_slack_excl0": m["max_slack_excl0"],
        "rms_position_after_2s": math.hypot(m["rms_x_e_after_2s"], m["rms_y_e_after_2s"]),
        "p1_unsolved": _unsolved(m.get("p1_status_counts")),
        "p2_unsolved": _unsolved(m.get("p2_status_counts")),
        "metrics": m,
        "visited_radius": visited_radius(result),
    }
