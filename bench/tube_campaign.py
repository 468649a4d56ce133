"""Tube containment per tightening: one table from several ``sqp-tube campaign`` directories.

Usage::

    python bench/tube_campaign.py LABEL=DIR [LABEL=DIR ...]

Each ``DIR`` is a finished campaign (``sqp-tube campaign ... --config JSON --out DIR``)
of the tube MPC; the rows of ``DIR/runs.jsonl`` are summarised per campaign and per
scenario: runs, failed runs, tube containment (mean share of instants in the tube,
runs entirely in it, the largest violation ``max(‖X̃_e − Z_nom‖_Q̄ − S)``), fallback
steps and the RMS position error. Prints Markdown.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path as FilePath

import numpy as np

from sqp_tube.markdown import fmt, markdown_table


def _rows(directory: FilePath) -> list[dict]:
    lines = (directory / "runs.jsonl").read_text(encoding="utf-8").splitlines()
    return [json.loads(line) for line in lines if line.strip()]


def _summary(rows: list[dict]) -> list[str]:
    ok = [r for r in rows if r.get("status") == "ok"]
    share = np.array([r["tube_containment_share"] for r in ok], float)
    viol = np.array([r["tube_largest_violation"] for r in ok], float)
    rms = np.array([r["rms_position_m"] for r in ok], float)
    rms2 = np.array([r["rms_position_after_2s_m"] for r in ok], float)
    fb = np.array([r["fallbacks"] for r in ok], int)
    return [
        str(len(rows)), str(len(rows) - len(ok)),
        fmt(100 * share.mean(), ".2f") + " %", fmt(100 * np.mean(share == 1.0), ".1f") + " %",
        fmt(float(viol.max()) if viol.size else None, ".3g"),
        f"{int(fb.sum())} ({int(np.sum(fb > 0))} runs)",
        fmt(rms.mean(), ".4f"), fmt(rms2.mean(), ".4f"),
    ]


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args or any("=" not in a for a in args):
        print(__doc__, file=sys.stderr)
        return 2
    table = []
    for item in args:
        label, directory = item.split("=", 1)
        d = FilePath(directory)
        spec = json.loads((d / "campaign.json").read_text(encoding="utf-8"))
        rows = _rows(d)
        cfg = json.dumps(spec.get("config", {}), sort_keys=True)
        table.append([label, "all", f"`{cfg}`", *_summary(rows)])
        for sc in sorted({r["scenario"] for r in rows}):
            table.append([label, sc, "", *_summary([r for r in rows if r["scenario"] == sc])])
    header = ["tightening", "scenario", "config", "runs", "failed", "tube containment mean",
              "runs fully in tube", "largest violation", "fallback steps", "RMS pos. (m)",
              "RMS pos. after 2 s (m)"]
    print(markdown_table(header, table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
