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
and the instants solved ahead) are left out.

A second table compares, in the same way (alternating step by step in one run), two places
for ``prepare()`` in a loop that sleeps before each measurement: right after the thrust (the
preparation then waits through the sleep with the rest), or right before the feedback call,
after the sleep (as a loop does that starts the preparation a little before the measurement
is due). Prints markdown tables; ``--out`` writes them with a JSON of the figures.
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


def _alternating(ctrl: TubeMPC, sc, pause_s: float, before=None, inside=None, after=None):
    """One closed loop of ``sc``, sleeping ``pause_s`` before each feedback call (none at 0):
    ``before(k, t)`` after the sleep, ``inside(k)`` right after the feedback call inside its
    timed window, ``after(k, t)`` after it. Returns the feedback calls' wall times (µs) of the
    even and of the odd steps, the first :data:`SKIP` left out."""
    ctrl.reset()
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    x = sc.initial_state()
    even, odd = [], []
    for k in range(sc.n_steps):
        t = k * sc.dt
        if pause_s > 0.0:
            time.sleep(pause_s)
        if before is not None:
            before(k, t)
        t0 = time.perf_counter_ns()
        tau = ctrl.feedback(t, x)
        if inside is not None:
            inside(k)
        t1 = time.perf_counter_ns()
        after(k, t)
        if k >= SKIP:
            (odd if k % 2 else even).append((t1 - t0) * 1e-3)
        x = plant.step(x, tau, t, sc.dt)
    return np.array(even), np.array(odd)


def paired_series(ctrl: TubeMPC, sc, pause_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The real-time-iteration loop (``prepare()`` right after each thrust): the feedback
    calls' wall times (µs) with the record completed after the return (even steps), and with
    it completed inside the timed window (odd steps: ``controller.last`` read there)."""

    def inside(k: int) -> None:
        if k % 2:
            ctrl.last  # noqa: B018  (the completion, timed with the call)

    return _alternating(ctrl, sc, pause_s, inside=inside, after=lambda k, t: ctrl.prepare(t + sc.dt))


def prepare_place_series(ctrl: TubeMPC, sc, pause_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The next instant prepared right after the thrust before even steps and right before
    the feedback call (after the sleep) before odd ones: the feedback calls' wall times (µs) of
    each kind. Every record is read after its step (its completion outside the timed calls)."""

    def before(k: int, t: float) -> None:
        if k % 2:
            ctrl.prepare(t)

    def after(k: int, t: float) -> None:
        if k % 2:  # (the next, even, instant prepared now)
            ctrl.prepare(t + sc.dt)
        ctrl.last  # noqa: B018

    return _alternating(ctrl, sc, pause_s, before=before, after=after)


def _median_p99(values: np.ndarray) -> str:
    return f"{np.median(values):.0f} / {np.percentile(values, 99):.0f}"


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
            rows.append([f"{pause_ms:g}", str(series + 1), _median_p99(after), _median_p99(inside),
                         f"{fig['ratio_median']:.2f}"])  # fmt: skip
    head = ["sleep before each feedback call, ms", "series", "record completed after the return: median / p99 µs",
            "completed inside the call: median / p99 µs", "after ÷ inside (medians)"]  # fmt: skip
    table = markdown_table(head, rows)
    place_rows = []
    for pause_ms in (float(p) for p in args.pauses.split(",") if float(p) > 0.0):
        for series in range(args.series):
            after, before = prepare_place_series(ctrl, sc, pause_ms * 1e-3)
            figures.append({
                "pause_ms": pause_ms, "series": series, "steps_each": int(after.size),
                "prepare_after_thrust_median_us": float(np.median(after)),
                "prepare_after_thrust_p99_us": float(np.percentile(after, 99)),
                "prepare_before_feedback_median_us": float(np.median(before)),
                "prepare_before_feedback_p99_us": float(np.percentile(before, 99)),
            })  # fmt: skip
            ratio = np.median(before) / np.median(after)
            place_rows.append([f"{pause_ms:g}", str(series + 1), _median_p99(after), _median_p99(before),
                               f"{ratio:.2f}"])  # fmt: skip
    place_head = ["sleep before each feedback call, ms", "series", "prepare() right after the thrust: median / p99 µs",
                  "prepare() right before the feedback call: median / p99 µs", "before ÷ after (medians)"]  # fmt: skip
    if place_rows:
        place = markdown_table(place_head, place_rows)
        table += "\n\n## Where prepare() runs (the feedback call's wall time)\n\n" + place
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
