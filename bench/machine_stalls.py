"""How often this machine stops a running process (not a test).

Usage: ``python bench/machine_stalls.py [--seconds 60]``

A tight loop reads ``time.perf_counter_ns`` for ``--seconds`` and counts the
gaps between consecutive reads above 0.3, 1 and 2 ms. On an idle machine any
such gap is time the process was not running (hypervisor, interrupts, the
kernel) although it had work: the controller's steps see the same gaps. The
loop's own CPU time against its wall time (``own_cpu_share``) is near 1 when no
other program takes the CPU, so the benchmarks' "others' CPU" column cannot see
the gaps; the thread's CPU time during the gaps over their length
(``gap_cpu_share``) near 0 says they were not charged to it: the thread was not
running (the host stopped the virtual CPU, or interrupts ran).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

from sqp_tube.benchmarks.soak import machine_stalls  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args(argv)
    for key, value in machine_stalls(args.seconds).items():
        print(f"{key}: {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
