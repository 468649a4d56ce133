"""Every tightening the tube design accepts, run at its longest accepted horizon (design §9.2).

Usage::

    python bench/tube_horizons.py [--scenarios paper-w1,paper-w2] [--radii 5,visited,1,0.5]
                                  [--backends clarabel,osqp] [--cap 40] [--refused]
                                  [--out docs/results/tube-horizons.md]

For each scenario (each declared disturbance bound ω̄) the shortest N1 whose
Problem 1 reaches its terminal set from the scenario's initial error is found
(:func:`sqp_tube.tube.reach.nominal_reach`: N1_reach). For each tightening of
:func:`sqp_tube.tube.horizons.tightenings` — the paper's Lipschitz constants,
Lipschitz constants computed over a ball of each radius, the contraction
tightening over each radius — the longest ``N2 ≤ cap`` the design accepts
(:func:`~sqp_tube.tube.horizons.accepted_horizon`, i.e. what ``TubeMPC`` accepts
at construction, given the initial error) is found, and the closed loop is run
there on each back-end, in two layouts: ``N1 = N2 = N`` (accepted only if
``N ≥ N1_reach``) and ``N1 = max(N, N1_reach)`` (the tightening bounds N2, the
reach bounds N1). With ``--refused`` the ``N1 = N2`` configurations refused only
because Problem 1 cannot reach its terminal set are run too, marked as refused.
``visited`` in ``--radii`` is the largest ``‖X̃_e‖_Q̄`` / ``‖Z_nom‖_Q̄`` of the
scenario's run with the paper's configuration on the first back-end.

Writes one Markdown table (fallbacks split by problem, tube containment, the
largest slack after the first step, RMS position error after 2 s, why the design
refuses the next horizon or the configuration itself) and the machine's provenance. The numbers
are deterministic up to QP time limits (none reached on an idle machine).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path as FilePath

import numpy as np

from sqp_tube import provenance, scenarios
from sqp_tube.markdown import fmt, markdown_table
from sqp_tube.params import AUVParams
from sqp_tube.tube import TubeConstantsWarning
from sqp_tube.tube.horizons import accepted_horizon, run_at_horizon, tightenings
from sqp_tube.tube.reach import nominal_reach


def _radii(text: str, visited: float) -> list[float]:
    out = []
    for item in text.split(","):
        item = item.strip()
        if item:
            out.append(visited if item == "visited" else float(item))
    return out


def _short_reason(reason: str) -> str:
    """The failing μ of the design's message, or the whole message if it has none."""
    if "exceeds S_max" in reason:
        head = reason.split("μ_", 1)[1].split(" within", 1)[0]
        return "μ_" + head
    if "do not contract" in reason:
        return "no contraction: ρ = " + reason.rsplit("ρ = ", 1)[1].rstrip(")")
    if "cannot reach its terminal set" in reason:
        n1 = reason.split("within n1 = ", 1)[1].split(" ", 1)[0]
        by = reason.split("leaves the set by ", 1)[1].split(";", 1)[0]
        need = reason.rsplit("n1 = ", 1)[1] if "shortest horizon" in reason else "none"
        return f"Problem 1: plan leaves ‖Z‖ ≤ σ by {by} at N1 = {n1} (needs N1 ≥ {need})"
    return reason


def _run_rows(rows, name, label, layout, cfg, backends, params, sc, reason):
    mu = cfg.tightening()
    for backend in backends:
        r = run_at_horizon(sc, cfg, backend, params)
        rows.append([
            name, label, layout, f"{cfg.n2} / {cfg.n1}", fmt(float(mu[-1]), ".3g"),
            fmt(cfg.initial_tube(), ".3g"), backend,
            f"{r['fallbacks']} ({r['p1_fallbacks']} / {r['p2_fallbacks']})",
            fmt(r["tube_containment_share"], ".3f"), fmt(r["max_slack_excl0"], ".2e"),
            fmt(r["rms_position_after_2s"], ".4f"), _short_reason(reason),
        ])
        print(" | ".join(str(c) for c in rows[-1]), file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="paper-w1,paper-w2")
    ap.add_argument("--radii", default="5,visited,1,0.5", help="design radii; 'visited' = the paper run's ball")
    ap.add_argument("--backends", default="clarabel,osqp")
    ap.add_argument("--cap", type=int, default=40, help="longest horizon searched (default 40)")
    ap.add_argument("--refused", action="store_true",
                    help="also run the N1 = N2 configurations refused because Problem 1 cannot reach its terminal set")
    ap.add_argument("--out", default="docs/results/tube-horizons.md")
    args = ap.parse_args(argv)
    backends = [b for b in args.backends.split(",") if b]
    params = AUVParams()
    rows, notes = [], []
    t_start = time.perf_counter()
    for name in [s for s in args.scenarios.split(",") if s]:
        sc = scenarios.get(name)
        base = sc.controller_config()
        paper_run = run_at_horizon(sc, base, backends[0], params)
        visited = paper_run["visited_radius"]
        reach = nominal_reach(params, sc.path, base, sc.initial_error, cap=args.cap)
        excess = ", ".join(f"{e:.3g}" for e in reach.excess[:-1])
        notes.append(f"`{name}`: the paper's run (N = 7, {backends[0]}) visits ‖·‖_Q̄ ≤ {visited:.4g}; "
                     f"its fallbacks {paper_run['fallbacks']}. Problem 1 from X̃_e(0) "
                     f"(‖·‖ = {np.linalg.norm(sc.initial_error):.3g}, α = {base.alpha:g}) reaches "
                     f"‖Z‖ ≤ σ = {base.sigma:g} from N1_reach = {reach.horizon} on; its plan leaves the set by "
                     f"{excess} at N1 = 1 … {reach.horizon - 1}.")
        for tight in tightenings(_radii(args.radii, visited)):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", TubeConstantsWarning)
                cfg_t = tight.config(base)
                plain = accepted_horizon(cfg_t, params, sc.path, args.cap)
                equal = accepted_horizon(cfg_t, params, sc.path, args.cap, reach=reach)
                split = accepted_horizon(cfg_t, params, sc.path, args.cap, min_n1=max(reach.horizon, 1),
                                         reach=reach)
            if plain.config is None:  # the tightening admits no horizon at all
                rows.append([name, tight.label, "—", "0", "—", "—", "—", "—", "—", "—", "—",
                             _short_reason(plain.reason)])
                continue
            if equal.config is not None:
                _run_rows(rows, name, tight.label, "N1 = N2", equal.config, backends, params, sc, equal.reason)
            elif args.refused:
                _run_rows(rows, name, tight.label, "N1 = N2 (refused)", plain.config, backends, params, sc,
                          equal.reason)
            else:
                n = plain.config.n2
                rows.append([name, tight.label, "N1 = N2 (refused)", f"{n} / {n}", "—", "—", "—", "—", "—", "—",
                             "—", _short_reason(equal.reason)])
            cfg = split.config
            if cfg is None:
                rows.append([name, tight.label, "N1 = max(N2, N1_reach)", "0", "—", "—", "—", "—", "—", "—",
                             "—", _short_reason(split.reason)])
            elif equal.config is None or (cfg.n1, cfg.n2) != (equal.config.n1, equal.config.n2):
                _run_rows(rows, name, tight.label, "N1 = max(N2, N1_reach)", cfg, backends, params, sc,
                          split.reason)
    header = ["scenario", "tightening", "layout", "N2 / N1", "μ_N2", "S(0)", "back-end",
              "fallbacks (P1 / P2)", "tube containment", "largest slack (k ≥ 1)", "RMS pos. after 2 s (m)",
              "why not longer (or refused)"]
    refused = " --refused" if args.refused else ""
    text = "\n".join([
        "# Tube design: longest accepted horizons, run in closed loop",
        "",
        f"Generated by `python bench/tube_horizons.py --scenarios {args.scenarios} --radii {args.radii} "
        f"--backends {args.backends} --cap {args.cap}{refused}` in {time.perf_counter() - t_start:.0f} s.",
        "",
        "For each tightening the design accepts, the longest N2 ≤ the cap whose tightened tube fits "
        "under S̄ = 2 (`sqp_tube.tube.horizons.accepted_horizon`, what `TubeMPC` accepts at construction), "
        "run over the scenario's 20 s. A horizon works only if Problem 1 also reaches its terminal set "
        "‖Z‖ ≤ σ from the scenario's initial error within N1 (`sqp_tube.tube.reach.nominal_reach`, "
        "N1_reach below): layout `N1 = N2` is accepted only when N2 ≥ N1_reach, layout "
        "`N1 = max(N2, N1_reach)` keeps N1 long enough. *ρ* of a tightening is the radius of the ball "
        "‖Z‖_Q̄ ≤ ρ its constants are computed over (ς = 5 is the paper's state set). A tightening with 0 "
        "has no accepted horizon. Rows marked *refused* are configurations the design refuses"
        + (", run anyway to show why" if args.refused else "")
        + ". Fallbacks: steps on the shifted plan, split by the problem that failed.",
        "",
        *[f"* {n}" for n in notes],
        "",
        markdown_table(header, rows),
        "",
        "## Provenance",
        "",
        provenance.to_markdown(provenance.gather()),
        "",
    ])
    out = FilePath(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
