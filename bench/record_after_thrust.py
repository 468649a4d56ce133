"""What completing the step's record after the thrust saves the feedback call (not a test).

Usage::

    python bench/record_after_thrust.py [--scenario paper-w1] [--backend osqp] [--steps 200]
                                        [--pauses 0,15] [--series 2] [--out DIR]

A real-time-iteration loop calls ``feedback(t, x)`` when the measurement is taken and
``prepare(t + δ)`` right after the thrust. The controller returns the thrust before it
completes the step's record (``sqp_tube.control_base``): the completion runs in that
``prepare()``. This script times the feedback call in such a loop, paired step by step in one
closed-loop run: on even steps the call alone (the record completed in the ``prepare()`` that
follows), on odd steps the call followed by a read of ``controller.last`` inside the same
timed window — the same work as a feedback call that completes its record before it returns
(the order inside differs only in that the nominal state is advanced before the record, not
after). Before each feedback call the loop sleeps for each pause of ``--pauses`` (ms; 0: no
sleep, back-to-back): after 6 ms or more the caches are cold, as in a vehicle loop at δ
(``docs/results/hot-path-limits.md``, twentieth session). The first 26 steps (the approach
and the instants solved ahead) are left out. Prints a markdown table; ``--out`` writes it
with a JSON of the figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

from sqp_tube import provenance, scenarios  # noqa: E402
from sqp_tube.controller import TubeMPC  # noqa: E402
from sqp_tube.markdown import markdown_table  # noqa: E402
from sqp_tube.plant import Plant  # noqa: E402

#: Steps left out at the start of every series (the approach, the look-ahead's instants).
SKIP = 26


def paired_series(ctrl: TubeMPC, sc, pause_s: float) -> tuple[np.ndarray, np.ndarray]:
    """One closed loop of ``sc`` run as a real-time-iteration loop, sleeping ``pause_s``
    before each feedback call; returns the feedback calls' wall times (µs) with the record
    completed after the return, and with it completed inside the timed window."""
    ctrl.reset()
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    after, inside = [], []
    for k in range(sc.n_steps):
        t = k * sc.dt
        if pause_s > 0.0:
            time.sleep(pause_s)
        t0 = time.perf_counter_ns()
        tau = ctrl.feedback(t, x)
        if k % 2:
            ctrl.last  # noqa: B018  (the completion, timed with the call)
        t1 = time.perf_counter_ns()
        ctrl.prepare(t + sc.dt)
        if k >= SKIP:
            (inside if k % 2 else after).append((t1 - t0) * 1e-3)
        x = plant.step(x, tau, t, sc.dt)
    return np.array(after), np.array(inside)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-w1")
    ap.add_argument("--backend", default="osqp")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--pauses", default="0,15", help="sleeps before each feedback call, ms (comma-separated)")
    ap.add_argument("--series", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    sc = scenarios.get(args.scenario)
    sc = sc.replace(duration=args.steps * sc.dt)
    norm = "linearized" if args.backend == "osqp" else "soc"
    ctrl = TubeMPC(sc.path, config=sc.controller_config().replace(norm_mode=norm), backend=args.backend)
    rows, figures = [], []
    for pause_ms in (float(p) for p in args.pauses.split(",")):
        for series in range(args.series):
            after, inside = paired_series(ctrl, sc, pause_ms * 1e-3)
            fig = {
                "pause_ms": pause_ms, "series": series, "steps_each": int(after.size),
                "after_median_us": float(np.median(after)), "after_p99_us": float(np.percentile(after, 99)),
                "inside_median_us": float(np.median(inside)), "inside_p99_us": float(np.percentile(inside, 99)),
            }  # fmt: skip
            fig["ratio_median"] = fig["after_median_us"] / fig["inside_median_us"]
            figures.append(fig)
            rows.append([
                f"{pause_ms:g}", str(series + 1), f"{fig['after_median_us']:.0f} / {fig['after_p99_us']:.0f}",
                f"{fig['inside_median_us']:.0f} / {fig['inside_p99_us']:.0f}", f"{fig['ratio_median']:.2f}",
            ])  # fmt: skip
    head = ["sleep before each feedback call, ms", "series", "record completed after the return: median / p99 µs",
            "completed inside the call: median / p99 µs", "after ÷ inside (medians)"]  # fmt: skip
    table = markdown_table(head, rows)
    title = f"# The feedback call with the record completed after the thrust — {args.scenario}, {args.backend} ({norm})"
    print(title, "", table, sep="\n")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        env = provenance.gather()
        (args.out / "record_after_thrust.json").write_text(
            json.dumps({"settings": vars(args) | {"out": str(args.out)}, "figures": figures, "environment": env},
                       indent=2, default=str), encoding="utf-8")  # fmt: skip
        (args.out / "record_after_thrust.md").write_text(
            "\n".join([title, "", table, "", "## Provenance", "", provenance.to_markdown(env), ""]),
            encoding="utf-8",
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
