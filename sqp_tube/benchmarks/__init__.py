"""Benchmarks behind ``sqp-tube bench`` (not tests): one module per benchmark.

* :mod:`~sqp_tube.benchmarks.common` — closed-loop runs, timing breakdown,
  percentiles, machine load, JSON/Markdown writers, targets;
* :mod:`~sqp_tube.benchmarks.latency` — ``bench latency``;
* :mod:`~sqp_tube.benchmarks.backends` — ``bench backends``;
* :mod:`~sqp_tube.benchmarks.horizon` — ``bench horizon``;
* :mod:`~sqp_tube.benchmarks.soak` — ``bench soak`` (100 000 steps: memory and drift);
* :mod:`~sqp_tube.benchmarks.peer` — ``bench peer`` (CasADi + IPOPT / sqpmethod);
* :mod:`~sqp_tube.benchmarks.plots` — the figures (matplotlib, optional).
"""
