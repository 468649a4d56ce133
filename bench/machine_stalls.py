"""How often this machine stops a running process (not a test).

Usage: ``python bench/machine_stalls.py [--seconds 60]``

A tight loop reads ``time.perf_counter_ns`` for ``--seconds`` and counts the
gaps between consecutive reads above 0.3, 1 and 2 ms. On an idle machine any
such gap is time the process was not running (hypervisor, interrupts, the
kernel) although it had work: the controller's steps see the same gaps. The
loop's own CPU time against its wall time shows whether the operating system
accounts them to the process (a share of 1.0: it does, so the benchmarks'
"others' CPU" column cannot see them).
"""

from __future__ import annotations

import argparse
import time


def measure(seconds: float) -> dict[str, float | int | list[float]]:
    """Gaps between consecutive clock reads over ``seconds`` of a tight loop."""
    clk = time.perf_counter_ns
    cpu0, start = time.process_time(), clk()
    end = start + int(seconds * 1e9)
    prev, gaps = start, []
    while prev < end:
        now = clk()
        if now - prev > 300_000:
            gaps.append(now - prev)
        prev = now
    wall = (prev - start) * 1e-9
    gaps.sort()
    return {
        "seconds": wall,
        "own_cpu_share": (time.process_time() - cpu0) / wall,
        "gaps_over_0.3ms": len(gaps),
        "gaps_over_1ms": sum(g > 1_000_000 for g in gaps),
        "gaps_over_2ms": sum(g > 2_000_000 for g in gaps),
        "largest_ms": [round(g * 1e-6, 2) for g in gaps[-8:]],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args(argv)
    for key, value in measure(args.seconds).items():
        print(f"{key}: {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
