"""Every tightening the tube design accepts, run at its longest accepted horizon (design §9.2).

Usage::

    python bench/tube_horizons.py [--scenarios paper-w1,paper-w2] [--radii 5,visited,1,0.5]
                                  [--backends clarabel,osqp] [--cap 40] [--out docs/results/tube-horizons.md]

For each scenario (each declared disturbance bound ω̄) and each tightening of
:func:`sqp_tube.tube.horizons.tightenings` — the paper's Lipschitz constants,
Lipschitz constants computed over a ball of each radius, the contraction
tightening over each radius — the longest ``N2 ≤ cap`` the design accepts
(:func:`~sqp_tube.tube.horizons.accepted_horizon`, i.e. what ``TubeMPC`` accepts
at construction) is found, and the closed loop is run there on each back-end,
twice: with ``N1 = N2 = N`` and with ``N1 = max(N, 7)`` (the tightening bounds
only N2; Problem 1 keeps the paper's horizon). ``visited`` in ``--radii`` is the
largest ``‖X̃_e‖_Q̄`` / ``‖Z_nom‖_Q̄`` of the scenario's run with the paper's
configuration on the first back-end.

Writes one Markdown table (fallbacks split by problem, tube containment, the
largest slack after the first step, RMS position error after 2 s, the design's
reason the next horizon is refused) and the machine's provenance. The numbers
are deterministic up to QP time limits (none reached on an idle machine).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path as FilePath

from sqp_tube import provenance, scenarios
from sqp_tube.markdown import fmt, markdown_table
from sqp_tube.params import AUVParams
from sqp_tube.tube import TubeConstantsWarning
from sqp_tube.tube.horizons import accepted_horizon, run_at_horizon, tightenings

#: Problem 1's horizon in the second layout (the paper's N1).
PAPER_N1 = 7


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
    return reason


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="paper-w1,paper-w2")
    ap.add_argument("--radii", default="5,visited,1,0.5", help="design radii; 'visited' = the paper run's ball")
    ap.add_argument("--backends", default="clarabel,osqp")
    ap.add_argument("--cap", type=int, default=40, help="longest horizon searched (default 40)")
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
        notes.append(f"`{name}`: the paper's run (N = 7, {backends[0]}) visits ‖·‖_Q̄ ≤ {visited:.4g}; "
                     f"its fallbacks {paper_run['fallbacks']}.")
        for tight in tightenings(_radii(args.radii, visited)):
            for layout, min_n1 in (("N1 = N2", 1), (f"N1 = max(N2, {PAPER_N1})", PAPER_N1)):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", TubeConstantsWarning)
                    verdict = accepted_horizon(tight.config(base), params, sc.path, args.cap, min_n1=min_n1)
                if verdict.config is None:
                    if min_n1 == 1:
                        rows.append([name, tight.label, "—", "0", "—", "—", "—", "—", "—", "—", "—",
                                     _short_reason(verdict.reason)])
                    continue
                cfg = verdict.config
                if min_n1 > 1 and cfg.n1 == cfg.n2:
                    continue  # the same run as N1 = N2
                mu = cfg.tightening()
                for backend in backends:
                    r = run_at_horizon(sc, cfg, backend, params)
                    rows.append([
                        name, tight.label, layout, f"{cfg.n2} / {cfg.n1}", fmt(float(mu[-1]), ".3g"),
                        fmt(cfg.initial_tube(), ".3g"), backend,
                        f"{r['fallbacks']} ({r['p1_fallbacks']} / {r['p2_fallbacks']})",
                        fmt(r["tube_containment_share"], ".3f"), fmt(r["max_slack_excl0"], ".2e"),
                        fmt(r["rms_position_after_2s"], ".4f"), _short_reason(verdict.reason),
                    ])
                    print(" | ".join(str(c) for c in rows[-1]), file=sys.stderr, flush=True)
    header = ["scenario", "tightening", "layout", "N2 / N1", "μ_N2", "S(0)", "back-end",
              "fallbacks (P1 / P2)", "tube containment", "largest slack (k ≥ 1)", "RMS pos. after 2 s (m)",
              "next horizon refused: μ > S̄"]
    text = "\n".join([
        "# Tube design: longest accepted horizons, run in closed loop",
        "",
        f"Generated by `python bench/tube_horizons.py --scenarios {args.scenarios} --radii {args.radii} "
        f"--backends {args.backends} --cap {args.cap}` in {time.perf_counter() - t_start:.0f} s.",
        "",
        "For each tightening the design accepts, the longest N2 ≤ the cap whose tightened tube fits "
        "under S̄ = 2 (`sqp_tube.tube.horizons.accepted_horizon`, what `TubeMPC` accepts at construction), "
        "run over the scenario's 20 s. *ρ* of a tightening is the radius of the ball ‖Z‖_Q̄ ≤ ρ its "
        "constants are computed over (ς = 5 is the paper's state set). A tightening with 0 has no "
        "accepted horizon. Fallbacks: steps on the shifted plan, split by the problem that failed.",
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
