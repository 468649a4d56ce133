"""``sqp-tube tube-design``: the tube design of a scenario as a table and JSON."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from sqp_tube import scenarios
from sqp_tube.config import TubeMPCConfig
from sqp_tube.params import AUVParams
from sqp_tube.tube import TubeDesign, design

__all__ = ["add_tube_design_parser", "cmd_tube_design", "design_table"]


def _fmt(v: float) -> str:
    return "inf" if not math.isfinite(v) else f"{v:.4g}"


def design_table(d: TubeDesign, n2: int) -> str:
    """Markdown table of a design: constants, per-tightening μ at ``n2`` and longest horizon; with
    Problem 1's reach (:attr:`TubeDesign.reach`) the shortest N1 and the working ``N2 / N1``."""
    c = d.contraction
    lines = [
        f"Region ‖Z‖_Q̄ ≤ {d.region.radius:g}, r_m ∈ [{d.region.r_m[0]:.4g}, {d.region.r_m[1]:.4g}] rad/s "
        f"over t ∈ [{d.region.t_range[0]:g}, {d.region.t_range[1]:g}] s; ω̄ = {[float(v) for v in d.omega_bar]}.",
        "",
        "| constant | declared | computed (bound) |",
        "|---|---|---|",
        f"| L_x (error-input hold) | {_fmt(d.declared_L_x)} | {_fmt(d.L_x)} |",
        f"| L_x (thrust hold) | {_fmt(d.declared_L_x)} | {_fmt(d.L_x_thrust)} |",
        f"| L_ω | {_fmt(d.declared_L_omega)} | {_fmt(d.L_omega)} |",
    ]
    if c is not None:
        lines += [f"| contraction ρ (sampled, {c.samples} pts) | — | {_fmt(c.rate)} |",
                  f"| contraction λ (certified, continuous) | — | {_fmt(c.log_norm_rate)} |",
                  f"| contraction w̄ (Q̄-norm) | — | {_fmt(c.step_disturbance_qbar)} |"]
    horizons = d.longest_horizons()
    r = d.reach
    if r is not None:
        excess = ", ".join(f"{e:.3g}" for e in r.excess)
        lines += ["", f"Problem 1 from Z_nom(0) = {[round(float(v), 4) for v in r.z0]} (α = {r.alpha:g}): "
                      f"shortest N1 whose plan reaches ‖Z‖ ≤ σ = {r.sigma:g}: "
                      f"{r.horizon if r.horizon else f'none ≤ {r.cap}'} (plan's excess at N1 = 1 … "
                      f"{len(r.excess)}: {excess})."]
    working = d.working_horizons()
    lines += ["", f"| tightening | μ_{n2} | longest N2 (μ ≤ S̄ = {d.S_max:g}, ≤ {d.max_horizon}) | auto S(0) |"
                  + (" working N2 / N1 |" if r is not None else ""),
              "|---|---|---|---|" + ("---|" if r is not None else "")]
    for name, mu in d.mu.items():
        n_ok = horizons[name]
        row = (f"| {name} | {_fmt(float(mu[min(n2, mu.size - 1)]))} | {n_ok} | "
               f"{_fmt(d.initial_tube(name, max(n_ok, 0)))} |")
        if r is not None:
            w2, w1 = working[name]
            row += f" {w2} / {w1} |" if w1 else " none |"
        lines.append(row)
    lines += ["", "| check (Assumptions 2–3) | value | limit | pass | how |", "|---|---|---|---|---|"]
    for t in d.terminal:
        lines.append(f"| {t.name} | {t.value:.4g} | {t.limit:g} | {'yes' if t.passed else 'no'} | {t.how} |")
    return "\n".join(lines)


def cmd_tube_design(args: argparse.Namespace) -> int:
    """Entry point of ``sqp-tube tube-design``."""
    try:
        sc = scenarios.get(args.scenario)
        params = AUVParams() if args.params is None else AUVParams.from_file(args.params)
        cfg = sc.controller_config(TubeMPCConfig())
        if args.omega_bar is not None:
            cfg = cfg.replace(omega_bar=np.array([float(v) for v in args.omega_bar.split(",")]))
        d = design(params, sc.path, cfg, region_radius=args.region_radius, t_range=(0.0, sc.duration),
                   initial_error=sc.initial_error)
    except (ValueError, TypeError, OSError) as exc:
        print(f"sqp-tube: error: {exc}", file=sys.stderr)
        return 2
    print(f"# Tube design — scenario `{sc.name}`\n\n" + design_table(d, cfg.n2))
    out = FilePath(args.out)
    out.mkdir(parents=True, exist_ok=True)
    payload = {"scenario": sc.name, "params": {k: getattr(params, k) for k in params.__slots__}} | d.to_dict()
    path = out / "tube_design.json"
    path.write_text(json.dumps(payload, indent=2, default=_json_default), encoding="utf-8")
    print(f"\nwrote {path}")
    return 0


def _json_default(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


def add_tube_design_parser(subparsers: Any) -> None:
    """Register ``tube-design`` on the ``sqp-tube`` sub-parsers."""
    p = subparsers.add_parser("tube-design", help="Lipschitz constants, tightenings, horizons of a scenario")
    p.add_argument("--scenario", default="paper-w1", help=f"one of: {', '.join(scenarios.names())}")
    p.add_argument("--omega-bar", default=None, help="declared bound ω̄ as 'a,b,c' (N, N, N m)")
    p.add_argument("--params", default=None, help="vehicle parameters as a TOML or JSON file (AUVParams fields)")
    p.add_argument("--region-radius", type=float, default=None, help="radius of ‖Z‖_Q̄ ≤ ρ (default ς = 5)")
    p.add_argument("--out", default="tube_design", help="output directory of tube_design.json")
    p.set_defaults(func=cmd_tube_design)
