"""``sqp-tube bench soak``: a long run — memory growth and latency drift (issue 7, item 5).

One controller runs ``--steps`` (default 100 000) steps in closed loop with the
simulated plant (RK4, the scenario's disturbance, here ω1): on the paper's
sinusoid ``x_m = t, y_m = sin t`` that is 10 000 s of path. Nothing is
replayed or faked: every step is a real measurement of a real (simulated)
vehicle. The loop keeps only preallocated per-step scalars (no step records
are stored), so whatever memory grows is the controller's, the path's or the
plant's.

Memory: at ``--checkpoints`` evenly spaced steps, after a full ``gc.collect()``
between steps (garbage awaiting collection is not growth), the resident set
size (``/proc/self/statm``) and the number of gc-tracked objects; first 10 %
against last 10 % of the checkpoints. Unless ``--no-tracemalloc``,
:mod:`tracemalloc` runs during the 2nd and the 9th tenth of the run: what each
of these windows allocated and still holds at its end (after a collection) is
what the controller retains per step then — about zero without a leak, the
same positive amount in both with one — with the sites that hold it.
Tracemalloc slows every allocation (about 3x), which is why it is not on
during the first and last tenths that the latency comparison uses.

Latency: the step and feedback percentiles of the first and the last 10 % of
the steps (the cold first step excluded), their ratio, and the percentiles of
ten windows for the plot; the CPU used by other programs during each window
is recorded (their load inflates a window's figures).

Budget (``--step-budget``): every step over the budget + 0.2 ms is listed with what was
measured around and inside it — the thread's CPU time (so the time it was not running),
its context switches and page faults, how far a QP ran past its limit, the CPU other
programs used meanwhile — and the cause that follows (:func:`~sqp_tube.benchmarks.common.miss_cause`);
the steps' own CPU time is summarised over all steps: a step over the budget in wall time
but not in CPU time did its work within the budget and was not running for the rest.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time
import tracemalloc
from collections import Counter
from pathlib import Path as FilePath

import numpy as np

from sqp_tube.benchmarks import common, plots
from sqp_tube.benchmarks.common import BenchError, BenchmarkSpec, fmt, md_table

__all__ = ["rss_bytes", "soak", "run"]

#: Growth thresholds for the verdicts (first 10 % vs last 10 %).
MAX_TRACED_GROWTH_BYTES = 1 << 20  # 1 MiB
MAX_RSS_GROWTH_BYTES = 8 << 20  # 8 MiB (allocator and page granularity)
#: Latency drift: the last tenth's median step more than this above the first tenth's. One-sided:
#: the controller growing slower over a run (a structure that grows, a cache that fills) is
#: drift; a run that ends faster than it began is the machine changing speed, not the
#: controller. (The machine's speed moves both ways: the 100 000-step soaks in
#: bench/results/soak-budget/ ended between 20 % faster and 70 % slower than they began, so a
#: slow-down is a verdict to read with the run's "others' CPU" and stall columns.)
MAX_MEDIAN_DRIFT = 0.15
WINDOWS = 10
#: Other programs' CPU (cores) above which a step's time is the machine's as much as ours
#: (bench/README.md, "Load").
BUSY_CORES = 0.3
#: Steps per sample of the CPU that other programs used (each step beyond the budget is
#: reported with the sample of its block: what the machine was doing then).
LOAD_BLOCK = 100
#: Seconds of the machine-stall probe before and after the run (:func:`machine_stalls`).
STALL_PROBE_S = 10.0


def machine_stalls(seconds: float, threshold_s: float = 0.3e-3) -> dict[str, float | int | list[float]]:
    """How often the machine stops this process: a tight loop reads ``perf_counter_ns`` for
    ``seconds`` and counts the gaps between consecutive reads above ``threshold_s``, 1 ms
    and 2 ms. On an idle machine such a gap is time the process was not running although it
    had work (hypervisor, interrupts, the kernel); the controller's steps see the same gaps.
    ``own_cpu_share`` (process CPU time / wall time) near 1 means no other program took the
    CPU from the loop, so no "others' CPU" figure can show the gaps; ``gap_cpu_share``, the
    thread's CPU time during the gaps over their length, near 0 means the gaps were not
    charged to the thread: it was not running (measured on the 2-core VM: 2–4 ms gaps with
    0.03 ms of CPU time and no context switch)."""
    clk, thread_cpu = time.perf_counter_ns, time.thread_time_ns
    cpu0, start = time.process_time(), clk()
    end = start + int(seconds * 1e9)
    thr = int(threshold_s * 1e9)
    prev, prev_cpu, gaps, gap_cpu = start, thread_cpu(), [], 0
    while prev < end:
        now, cpu = clk(), thread_cpu()
        if now - prev > thr:
            gaps.append(now - prev)
            gap_cpu += cpu - prev_cpu
        prev, prev_cpu = now, cpu
    wall = (prev - start) * 1e-9
    gaps.sort()
    return {
        "seconds": wall,
        "own_cpu_share": (time.process_time() - cpu0) / wall,
        # the thread's CPU time over the gaps / their wall time: near 0 means they were not
        # charged to the thread (it was not running: the host, or interrupts)
        "gap_cpu_share": gap_cpu / sum(gaps) if gaps else None,
        "threshold_ms": threshold_s * 1e3,
        "gaps_over_threshold": len(gaps),
        "gaps_over_1ms": sum(g > 1_000_000 for g in gaps),
        "gaps_over_2ms": sum(g > 2_000_000 for g in gaps),
        "gaps_over_1ms_per_min": 60.0 * sum(g > 1_000_000 for g in gaps) / wall,
        "largest_ms": [round(g * 1e-6, 2) for g in gaps[-8:]],
    }


def rss_bytes() -> int | None:
    """Resident set size of this process in bytes (Linux ``/proc/self/statm``), else None."""
    try:
        with open("/proc/self/statm", encoding="ascii") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def trace_windows(steps: int) -> tuple[tuple[int, int], tuple[int, int]]:
    """The two traced windows: the 2nd and the 9th tenth of the run."""
    return (steps // 10, 2 * steps // 10), (8 * steps // 10, 9 * steps // 10)


def soak(spec: BenchmarkSpec, steps: int, checkpoints: int, trace: bool, quiet: bool = False) -> dict:
    """Run the soak; returns per-step arrays, checkpoints, windows and traced windows."""
    from sqp_tube.model import error_state, thrust_offset
    from sqp_tube.plant import Plant
    from sqp_tube.simulation import closed_loop_call

    sc = spec.build_scenario().replace(duration=steps * scenarios_dt(spec))
    ctrl = spec.build_controller(sc)
    if spec.split and not callable(getattr(ctrl, "prepare", None)):
        raise BenchError(f"--split needs a controller with prepare(); {type(ctrl).__name__} has none")
    # the problems' per-instant timings (Problems 1 and 2 of the tube MPC; none elsewhere)
    timings = [p.timing for p in (getattr(ctrl, "p1", None), getattr(ctrl, "p2", None)) if hasattr(p, "timing")]
    plant = Plant(ctrl.params, sc.disturbance, sc.plant_substeps)
    total = np.zeros(steps)  # each step's call latency (the longer call with the phases split)
    preparation = np.zeros(steps)
    feedback = np.zeros(steps)
    qp = np.zeros(steps)
    p1_qp = np.zeros(steps)
    p2_qp = np.zeros(steps)
    p2_prep = np.zeros(steps)  # Problem 2's preparation: fixed-size work (a slow CPU shows in it)
    probe = np.zeros(steps)  # the CPU probe after each step (common.cpu_probe)
    usage = common.StepCPU(ctrl, steps)  # each step's CPU time, context switches and page faults
    overrun = np.zeros(steps)  # the longest a QP of the step ran past its time limit
    fallback = np.zeros(steps, dtype=bool)
    traced_step = np.zeros(steps, dtype=bool)
    cost = np.zeros(steps)
    every = max(steps // checkpoints, 1)
    cp_step, cp_rss, cp_objects = [], [], []
    win = max(steps // WINDOWS, 1)
    win_cpu = []
    block_cpu: list[float | None] = []  # others' cores per LOAD_BLOCK steps
    miss_reasons: dict[int, str] = {}  # step -> fallback reason, for the steps beyond the budget
    limit = None if spec.step_budget is None else spec.step_budget + common.BUDGET_ALLOWANCE_S
    Q, R = ctrl.config.Q, ctrl.config.R
    m_diag = ctrl.params.mass_matrix_diag
    windows = trace_windows(steps) if trace else ()
    starts = {a: i for i, (a, _) in enumerate(windows)}
    stops = {b: i for i, (_, b) in enumerate(windows)}
    traced: list[dict] = [{} for _ in windows]
    reasons: list[Counter] = [Counter() for _ in range(WINDOWS + 1)]  # fallback reasons per window
    gc.collect()
    x = sc.initial_state()
    if spec.initialize:
        ctrl.initialize(0.0, x)
    dt = sc.dt
    mon = common.LoadMonitor()
    block_mon = common.LoadMonitor()

    def take(j: int, rec) -> None:
        """Step ``j``'s record, once complete (read one step late: each call completes the
        record before it, as in a vehicle loop that reads none). Its time is the call's
        latency, ``thrust_s`` (with the phases split, the longer of it and the ``prepare()``
        call's that prepared the step, ``prepare_call_s``: each call has the budget to
        itself): what the budget bounds."""
        total[j] = common.call_latency(rec.thrust_s, rec.prepare_call_s)
        feedback[j], preparation[j] = rec.feedback_s, rec.preparation_s
        if limit is not None and total[j] > limit:
            miss_reasons[j] = rec.fallback_reason
        p1_qp[j], p2_qp[j] = rec.p1_qp_wall_s, rec.p2_qp_wall_s
        p2_prep[j] = rec.p2_preparation_s
        qp[j] = p1_qp[j] + p2_qp[j]
        fallback[j] = rec.fallback
        if rec.fallback:
            reasons[min(j // win, WINDOWS)][rec.fallback_reason[:60]] += 1

    pending = None
    t_wall = time.perf_counter()
    tracing = False
    for k in range(steps):
        if k in stops and tracing:  # end of a traced window: what it allocated and still holds
            gc.collect()
            i = stops[k]
            traced[i]["retained_bytes"], traced[i]["peak_bytes"] = tracemalloc.get_traced_memory()
            traced[i]["snapshot"] = tracemalloc.take_snapshot()
            tracemalloc.stop()
            tracing = False
        if k in starts:
            gc.collect()
            traced[starts[k]].update(start=k, stop=windows[starts[k]][1])
            tracemalloc.start()
            tracing = True
        t = k * dt
        tau = closed_loop_call(ctrl, t, x, t + dt if k + 1 < steps else None, spec.split)
        probe[k] = common.cpu_probe()  # (outside the step: how fast the CPU runs just now)
        overrun[k] = max((tm.qp_overrun_s for tm in timings), default=0.0)
        if pending is not None:
            take(k - 1, pending)
        pending = ctrl.latest_record(complete=False)
        traced_step[k] = tracing
        ref = sc.path.reference(t)
        e = error_state(x, ref)
        u = (tau - thrust_offset(e, ref, ctrl.params)) / m_diag  # applied U_k
        cost[k] = dt * (e @ Q @ e + u @ R @ u)
        x = plant.step(x, tau, t, dt)
        if (k % every == 0 or k == steps - 1) and not tracing:
            gc.collect()  # count what is retained, not garbage awaiting collection (between steps)
            cp_step.append(k)
            cp_rss.append(rss_bytes() or np.nan)
            cp_objects.append(len(gc.get_objects()))
        if (k + 1) % LOAD_BLOCK == 0 or k == steps - 1:
            block_cpu.append(block_mon.stop()["others_cores"])
            block_mon = common.LoadMonitor()
        if (k + 1) % win == 0 and len(win_cpu) < WINDOWS:
            win_cpu.append(mon.stop())
            mon = common.LoadMonitor()
            if not quiet:
                print(f"soak: {k + 1}/{steps} steps, {time.perf_counter() - t_wall:.0f} s", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t_wall
    if pending is not None:
        take(steps - 1, ctrl.last)  # (completed now)
    if tracing:
        tracemalloc.stop()
    return {
        "total": total,
        "preparation": preparation,
        "feedback": feedback,
        "block_cpu": block_cpu,
        "miss_reasons": miss_reasons,
        "qp": qp,
        "p1_qp": p1_qp,
        "p2_qp": p2_qp,
        "p2_preparation": p2_prep,
        "probe": probe,
        "switches": usage.switches,
        "cpu": usage.cpu_s,
        "faults": usage.faults,
        "qp_overrun": overrun,
        "fallback": fallback,
        "traced_step": traced_step,
        "cost": cost,
        "checkpoints": {
            "step": np.array(cp_step),
            "rss_mib": np.array(cp_rss, dtype=float) / 2**20,
            "gc_objects": np.array(cp_objects),
        },
        "window_cpu": win_cpu,
        "fallback_reasons": [dict(c) for c in reasons],
        "traced": traced,
        "wall_s": wall,
        "final_error": ctrl.last.error_state,
        "sim_time_s": steps * dt,
    }


def scenarios_dt(spec: BenchmarkSpec) -> float:
    return spec.build_scenario().dt


def _first_last(values: np.ndarray, frac: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    n = max(int(round(frac * values.size)), 1)
    return values[:n], values[-n:]


def analyse(data: dict, steps: int, dt: float, budget: float | None = None) -> dict:
    """Verdicts: memory first vs last 10 %, latency first vs last 10 %, windows; with a step
    ``budget``, the steps over it (all of them, the first included), each with the CPU
    that other programs used in its window."""
    cp = data["checkpoints"]
    rss_a, rss_b = _first_last(cp["rss_mib"])
    ob_a, ob_b = _first_last(cp["gc_objects"].astype(float))
    rss_growth = float(np.mean(rss_b) - np.mean(rss_a))
    traced = [
        {
            "start": w["start"],
            "stop": w["stop"],
            "retained_kib": w["retained_bytes"] / 1024,
            "retained_bytes_per_1000_steps": w["retained_bytes"] / max(w["stop"] - w["start"], 1) * 1000,
            "peak_kib": w["peak_bytes"] / 1024,
        }
        for w in data["traced"]
        if "retained_bytes" in w
    ]
    body = np.arange(steps) >= 1  # the cold first step excluded
    tot, fb = data["total"], data["feedback"]
    n10 = max(steps // 10, 2)
    first, last = slice(1, n10), slice(steps - n10, steps)
    lat_first, lat_last = common.percentiles_ms(tot[first]), common.percentiles_ms(tot[last])
    windows = []
    win = max(steps // WINDOWS, 1)
    for i in range(WINDOWS):
        a, b = i * win, min((i + 1) * win, steps)
        if a >= b:
            break
        sl = slice(max(a, 1), b)
        cpu = data["window_cpu"][i] if i < len(data["window_cpu"]) else {}
        windows.append(
            {
                "start": a,
                "stop": b,
                "traced": bool(np.any(data["traced_step"][a:b])),
                "total_ms": common.percentiles_ms(tot[sl]),
                "feedback_ms": common.percentiles_ms(fb[sl]),
                "fallbacks": int(np.sum(data["fallback"][a:b])),
                "fallback_reasons": data["fallback_reasons"][i],
                "others_cores": cpu.get("others_cores"),
            }
        )
    median_ratio = lat_last["median"] / lat_first["median"]
    p99_ratio = lat_last["p99"] / lat_first["p99"]
    traced_ok = all(w["retained_kib"] * 1024 <= MAX_TRACED_GROWTH_BYTES for w in traced)
    untraced = body & ~data["traced_step"]
    return {
        "memory": {
            "rss_first10_mib": float(np.mean(rss_a)),
            "rss_last10_mib": float(np.mean(rss_b)),
            "rss_growth_mib": rss_growth,
            "traced_windows": traced,
            "gc_objects_first10": float(np.mean(ob_a)),
            "gc_objects_last10": float(np.mean(ob_b)),
            "no_growth": bool(rss_growth * 2**20 <= MAX_RSS_GROWTH_BYTES and traced_ok),
            "thresholds": {
                "traced_kib_per_window": MAX_TRACED_GROWTH_BYTES / 1024,
                "rss_mib": MAX_RSS_GROWTH_BYTES / 2**20,
            },
        },
        "latency": {
            "first10_ms": lat_first,
            "last10_ms": lat_last,
            "feedback_first10_ms": common.percentiles_ms(fb[first]),
            "feedback_last10_ms": common.percentiles_ms(fb[last]),
            "median_ratio_last_over_first": median_ratio,
            "p99_ratio_last_over_first": p99_ratio,
            "no_drift": bool(median_ratio <= 1.0 + MAX_MEDIAN_DRIFT),
            "threshold_median_drift": MAX_MEDIAN_DRIFT,
            "untraced_steps_ms": common.percentiles_ms(tot[untraced]),
            "untraced_feedback_ms": common.percentiles_ms(fb[untraced]),
            "deadline_misses": int(np.sum(tot[body] > dt)),
            "slowest_steps": [
                {
                    "step": int(i),
                    "t_s": float(i * dt),
                    "ms": float(1e3 * tot[i]),
                    "traced": bool(data["traced_step"][i]),
                }
                for i in np.argsort(tot)[::-1][:8]
            ],
        },
        "windows": windows,
        "budget": _budget_misses(data, budget, windows, win),
        # (the untraced steps; the traced windows' apart, as the budget's misses)
        "fallbacks": int(np.sum(data["fallback"] & ~data["traced_step"])),
        "first_fallback_step": _first(data["fallback"] & ~data["traced_step"]),
        "traced_fallbacks": int(np.sum(data["fallback"] & data["traced_step"])),
        "closed_loop_cost_per_100s": float(np.sum(data["cost"]) / (data["sim_time_s"] / 100.0)),
    }


def _first(mask: np.ndarray) -> int | None:
    """The first index where ``mask`` holds (None if nowhere)."""
    return int(np.argmax(mask)) if np.any(mask) else None


def _budget_misses(data: dict, budget: float | None, windows: list[dict], win: int) -> dict | None:
    """The untraced steps over the budget; each one beyond the allowance with what the machine
    was doing meanwhile: the CPU other programs used during its block of :data:`LOAD_BLOCK`
    steps (from ``/proc/stat``; the 10 % window's if the run has no block samples), its phases
    and its fallback reason. The traced windows' steps are counted apart (``traced_*``):
    tracemalloc slows allocations about 3x, and a step it pushed over the budget is the
    tracing's (measured on paper-w1, OSQP, 2 ms, 20 000 steps: 102–766 budget fallbacks in
    each traced window, 0–2 in each untraced one)."""
    if budget is None:
        return None
    tot = data["total"]
    traced = np.asarray(data["traced_step"], dtype=bool)
    counted = ~traced
    limit = budget + common.BUDGET_ALLOWANCE_S
    over = np.flatnonzero((tot > limit) & counted)
    blocks = data.get("block_cpu") or []
    prep = data.get("preparation", np.full(tot.shape, np.nan))
    reasons = data.get("miss_reasons", {})

    def others(i: int) -> float | None:
        b = i // LOAD_BLOCK
        if b < len(blocks):
            return blocks[b]
        return windows[min(i // win, len(windows) - 1)]["others_cores"]

    n = tot.size
    parts = common.step_parts(data.get("p1_qp", np.zeros(n)), data.get("p2_qp", np.zeros(n)), tot)
    med = {name: float(np.median(v)) for name, v in parts.items()}
    switches = data.get("switches", np.zeros(n, dtype=int))
    faults = data.get("faults", np.zeros(n, dtype=int))
    overrun = data.get("qp_overrun", np.zeros(n))
    cpu = data.get("cpu")
    p2_prep = data.get("p2_preparation")
    probe = data.get("probe")

    def where(i: int) -> dict:
        part, excess = common.slowest_part(parts, med, i)
        cpu_s = None if cpu is None else float(cpu[i])
        return {
            "involuntary_switches": int(switches[i]),
            "page_faults": int(faults[i]),
            "qp_overrun_ms": float(overrun[i] * 1e3),
            "slowest_part": part,
            "slowest_part_excess_ms": excess * 1e3,
            **common.miss_usage(
                float(tot[i]), cpu_s, int(switches[i]), float(overrun[i]), part, limit,
                None if p2_prep is None else common.fixed_work_ratio(p2_prep, i),
                None if probe is None else common.fixed_work_ratio(probe, i),
            ),
        }

    listed = [
        {
            "step": int(i),
            "ms": float(tot[i] * 1e3),
            "preparation_ms": float(prep[i] * 1e3),
            "feedback_ms": float(data["feedback"][i] * 1e3),
            "others_cores": others(int(i)),
            "fallback_reason": reasons.get(int(i), ""),
            **where(int(i)),
        }
        for i in over
    ]
    busy = [m for m in listed if m["others_cores"] is not None and m["others_cores"] >= BUSY_CORES]
    kept = tot[counted]
    return {
        "step_budget_s": budget,
        "allowance_s": common.BUDGET_ALLOWANCE_S,
        "misses": int(np.sum(kept > budget)),
        "misses_beyond_allowance": int(over.size),
        "beyond_allowance_while_others_busy": len(busy),
        "busy_threshold_cores": BUSY_CORES,
        "load_block_steps": LOAD_BLOCK,
        "max_ms": float(kept.max() * 1e3),
        "p999_ms": float(np.percentile(kept, 99.9) * 1e3),
        "median_ms": float(np.median(kept) * 1e3),
        **common.cpu_summary(None if cpu is None else cpu[counted], limit),
        "traced_steps": int(traced.sum()),
        "traced_misses": int(np.sum(tot[traced] > budget)),
        "traced_misses_beyond_allowance": int(np.sum(tot[traced] > limit)),
        "beyond_allowance": listed[:200],
        "causes": dict(Counter(m["cause"] for m in listed)),
        "part_medians_ms": {k: v * 1e3 for k, v in med.items()},
    }


#: The causes a step beyond the budget's allowance is given (the benchmarks' shared rule).
CAUSES = common.MISS_CAUSES


def _retained_sites(traced: list[dict], limit: int = 6) -> list[dict]:
    """The allocation sites holding the most of what each traced window retained."""
    out = []
    for w in traced:
        snap = w.get("snapshot")
        if snap is None:
            continue
        for stat in snap.statistics("lineno")[:limit]:
            frame = stat.traceback[0]
            out.append(
                {
                    "window": f"{w['start']}–{w['stop']}",
                    "site": f"{frame.filename}:{frame.lineno}",
                    "size_kib": stat.size / 1024,
                    "blocks": stat.count,
                }
            )
    return out


def run(args: argparse.Namespace) -> int:
    """Entry point of ``sqp-tube bench soak``."""
    from sqp_tube.controller import DEFAULT_BACKEND

    backend = args.backend or DEFAULT_BACKEND
    if args.steps < 100:
        raise BenchError(f"--steps must be at least 100 for a soak, got {args.steps}")
    from sqp_tube.benchmarks.latency import check_backends

    check_backends([backend])
    spec = BenchmarkSpec(
        scenario=args.scenario, backend=backend, norm_mode=args.norm_mode, prediction_hold=args.prediction_hold,
        step_budget=args.step_budget, initialize=args.initialize, cold_start=args.cold_start,
        split=bool(getattr(args, "split", False)),
    )  # fmt: skip
    env = common.environment()
    probe = float(getattr(args, "stall_probe", 0.0) or 0.0)
    stalls = {"before": machine_stalls(probe)} if probe > 0 else None
    data = soak(spec, args.steps, args.checkpoints, not args.no_tracemalloc, args.quiet)
    if stalls is not None:
        stalls["after"] = machine_stalls(probe)
    result = analyse(data, args.steps, spec.build_scenario().dt, args.step_budget)
    result["retained_sites"] = _retained_sites(data["traced"])
    sc = spec.build_scenario()
    payload = {
        "benchmark": "soak",
        "scenario": common.scenario_info(sc),
        "backend": backend,
        "norm_mode": args.norm_mode,
        "steps": args.steps,
        "simulated_time_s": data["sim_time_s"],
        "wall_time_s": data["wall_s"],
        "tracemalloc": not args.no_tracemalloc,
        "split": spec.split,
        "what_is_simulated": (
            "closed loop with the plant integrated as usual (RK4, 10 substeps, disturbance "
            f"{type(sc.disturbance).__name__}); the controller gets the simulated vehicle state each step"
        ),
        "result": result,
        "checkpoints": data["checkpoints"],
        "traced_windows": [[w.get("start"), w.get("stop")] for w in data["traced"]],
        "final_error_state": data["final_error"],
        "machine_stalls": stalls,
        "environment": env,
        "load_after": common.machine_load(),
    }
    out = FilePath(args.out)
    files = [common.write_json(out / "soak.json", payload)]
    md = _markdown(payload)
    (out / "soak.md").write_text(md, encoding="utf-8")
    files.append(out / "soak.md")
    if not args.no_plot and plots.have_matplotlib():
        files.append(
            plots.plot_soak(
                data["checkpoints"], result["windows"], out / "soak.png", f"soak — {args.steps} steps, {backend}"
            )
        )
    print(md.split("## Provenance")[0])
    print("wrote: " + ", ".join(str(f) for f in files))
    return 0


def _misses_markdown(budget: dict | None, stalls: dict | None = None, limit: int = 50) -> list[str]:
    """The steps beyond the budget + allowance, each with what the machine was doing then: the
    CPU other programs used in its block of steps, the context switches and page faults inside
    the step, how far a QP ran past its limit, the part of the step that took the extra time and
    the cause that follows (:data:`CAUSES`); and the machine's stall rate around the run."""
    if budget is None:
        return []
    listed = budget["beyond_allowance"]
    head = (
        f"## Steps beyond the budget + {fmt(budget['allowance_s'] * 1e3, '.1f')} ms: "
        f"{budget['misses_beyond_allowance']}, of which {budget['beyond_allowance_while_others_busy']} while other "
        f"programs used ≥ {budget['busy_threshold_cores']:g} cores (CPU of others over each step's block of "
        f"{budget['load_block_steps']} steps)"
    )
    out = [head, ""]
    causes = budget.get("causes") or {}
    if causes:
        out += [
            "Causes, from what was measured inside each step:",
            "",
            md_table(["cause", "steps", "meaning"], [[c, k, CAUSES.get(c, "")] for c, k in sorted(causes.items())]),
            "",
        ]
    if stalls:
        out += [
            "The machine's stalls, measured by a clock loop "
            f"({fmt(stalls['before']['seconds'], '.0f')} s before and after the run; gaps between consecutive "
            "clock reads, i.e. time the loop was not running; own CPU share ≈ 1: no other program took the CPU; "
            "the thread's CPU share in the gaps ≈ 0: the gaps were not charged to it, it was not running):",
            "",
            md_table(
                ["probe", f"gaps > {fmt(stalls['before']['threshold_ms'], '.1f')} ms", "> 1 ms", "> 2 ms",
                 "> 1 ms per min", "largest ms", "own CPU share", "thread's CPU share in the gaps"],
                [[k, v["gaps_over_threshold"], v["gaps_over_1ms"], v["gaps_over_2ms"],
                  fmt(v["gaps_over_1ms_per_min"], ".1f"), ", ".join(f"{g:g}" for g in v["largest_ms"][-4:]),
                  fmt(v["own_cpu_share"], ".3f"), fmt(v.get("gap_cpu_share"), ".3f")] for k, v in stalls.items()],
            ),  # fmt: skip
            "",
        ]
    if not listed:
        return out
    rows = [
        [m["step"], fmt(m["ms"]), fmt(m["preparation_ms"]), fmt(m["feedback_ms"]), fmt(m["others_cores"], ".2f"),
         m.get("involuntary_switches", "—"), fmt(m.get("qp_overrun_ms"), ".2f"), fmt(m.get("cpu_ms")),
         fmt(m.get("not_running_ms"), ".2f"), fmt(m.get("fixed_work_ratio"), ".1f"),
         fmt(m.get("probe_ratio"), ".1f"),
         f"{m.get('slowest_part', '—')} +{fmt(m.get('slowest_part_excess_ms'), '.2f')}", m.get("cause", "—"),
         m["fallback_reason"][:50] or "—"]
        for m in listed[:limit]
    ]  # fmt: skip
    more = [f"({len(listed) - limit} more in the JSON)", ""] if len(listed) > limit else []
    return out + [
        md_table(
            ["step", "ms", "preparation ms", "feedback ms", "others' CPU (cores)", "involuntary switches",
             "QP past its limit ms", "CPU ms", "not running ms", "fixed-size work × its median",
             "CPU probe after it × its median",
             "slowest part, ms over its median", "cause", "fallback reason"],
            rows,
        ),  # fmt: skip
        "",
        *more,
    ]


def _traced_counts(r: dict) -> str:
    """The traced windows' own budget misses and fallbacks (a sentence; empty untraced)."""
    budget = r.get("budget") or {}
    n = budget.get("traced_steps")
    if not n and not r.get("traced_fallbacks"):  # (untraced, or a result from before the split)
        return ""
    misses = (
        f"{budget['traced_misses']} over the budget, {budget['traced_misses_beyond_allowance']} beyond +0.2 ms, "
        if n
        else ""
    )
    return (
        f" In the traced windows{f' ({n} steps)' if n else ''}, where tracemalloc slows allocations about "
        f"3x and which the counts above leave out: {misses}{r.get('traced_fallbacks', 0)} fallbacks."
    )


def _markdown(p: dict) -> str:
    r = p["result"]
    mem, lat = r["memory"], r["latency"]
    a, b = lat["first10_ms"], lat["last10_ms"]
    rows = [
        [
            "RSS (MiB)",
            fmt(mem["rss_first10_mib"], ".2f"),
            fmt(mem["rss_last10_mib"], ".2f"),
            fmt(mem["rss_growth_mib"], "+.2f"),
        ],
        [
            "gc-tracked objects",
            fmt(mem["gc_objects_first10"], ".0f"),
            fmt(mem["gc_objects_last10"], ".0f"),
            fmt(mem["gc_objects_last10"] - mem["gc_objects_first10"], "+.0f"),
        ],
    ]
    tr_rows = [
        [f"{w['start']}–{w['stop']}", fmt(w["retained_kib"], ".1f"), fmt(w["peak_kib"], ".0f")]
        for w in mem["traced_windows"]
    ]
    lat_rows = [
        [k, fmt(a[k]), fmt(b[k]), fmt(b[k] / a[k] if a[k] else None, ".3f")]
        for k in ("median", "p90", "p99", "p99.9", "max")
    ]
    win_rows = [
        [
            f"{w['start']}–{w['stop']}" + (" (traced)" if w["traced"] else ""),
            fmt(w["total_ms"]["median"]),
            fmt(w["total_ms"]["p99"]),
            fmt(w["total_ms"]["max"]),
            fmt(w["feedback_ms"]["median"]),
            w["fallbacks"],
            "; ".join(f"{k}: {v}" for k, v in sorted(w["fallback_reasons"].items(), key=lambda kv: -kv[1])[:2]) or "—",
            fmt(w["others_cores"], ".2f"),
        ]
        for w in r["windows"]
    ]
    sites = [[s["window"], s["site"], fmt(s["size_kib"], ".1f"), s["blocks"]] for s in r.get("retained_sites", [])]
    u = lat["untraced_steps_ms"]
    lines = [
        f"# Soak — {p['steps']} controller steps ({p['simulated_time_s']:.0f} s simulated), back-end {p['backend']}"
        + (", the phases split (feedback(t, x), then prepare(t + δ))" if p.get("split") else ""),
        "",
        f"What runs: {p['what_is_simulated']}. Scenario `{p['scenario']['name']}`'s path and disturbance for "
        f"{p['simulated_time_s']:.0f} s. Wall time {p['wall_time_s']:.0f} s. Memory is sampled after a full "
        "gc.collect() between steps; "
        + (
            "tracemalloc runs only in the 2nd and the 9th tenth of the run (it slows allocations about 3x), so the "
            "latency windows compared — the first and the last tenth — are untraced."
            if p.get("tracemalloc", True)
            else "tracemalloc is off (--no-tracemalloc): RSS and gc-tracked objects only."
        ),
        "",
        f"**Memory: {'no growth' if mem['no_growth'] else 'GROWTH'}** (thresholds: RSS growth ≤ "
        f"{mem['thresholds']['rss_mib']:g} MiB first vs last 10 %; retained by a traced window ≤ "
        f"{mem['thresholds']['traced_kib_per_window']:g} KiB)",
        "",
        md_table(["", "first 10 %", "last 10 %", "growth"], rows),
        "",
        md_table(["traced window (steps)", "allocated in it and still held at its end (KiB)", "peak (KiB)"], tr_rows),
        "",
        f"**Latency: {'no drift' if lat['no_drift'] else 'DRIFT'}** "
        f"(median last/first at most +{100 * lat['threshold_median_drift']:.0f} %)",
        "",
        md_table(["step time", "first 10 % (ms)", "last 10 % (ms)", "last / first"], lat_rows),
        "",
        f"All untraced steps (cold first excluded): median {fmt(u['median'])} ms, p90 {fmt(u['p90'])} ms, p99 "
        f"{fmt(u['p99'])} ms, p99.9 {fmt(u['p99.9'])} ms, max {fmt(u['max'])} ms; feedback median "
        f"{fmt(lat['untraced_feedback_ms']['median'])} ms; deadline misses (> δ, all steps) {lat['deadline_misses']}; "
        + (
            ""
            if r.get("budget") is None
            else f"step budget {fmt(r['budget']['step_budget_s'] * 1e3)} ms: "
            f"{r['budget']['misses']} untraced steps over it, {r['budget']['misses_beyond_allowance']} beyond "
            f"+0.2 ms (max {fmt(r['budget']['max_ms'])} ms); their own CPU time: max "
            f"{fmt(r['budget'].get('cpu_max_ms'))} ms, p99.9 {fmt(r['budget'].get('cpu_p999_ms'))} ms, "
            f"{fmt(r['budget'].get('cpu_beyond_allowance'))} steps beyond the budget + 0.2 ms; "
        )
        + f"fallbacks {r['fallbacks']}"
        + ("" if r["first_fallback_step"] is None else f" (first at step {r['first_fallback_step']})")
        + "; "
        f"closed-loop cost {r['closed_loop_cost_per_100s']:.4f} per 100 s." + _traced_counts(r),
        "",
        "Slowest steps: "
        + ", ".join(
            f"step {s['step']} (t = {s['t_s']:.1f} s{', traced' if s['traced'] else ''}): {s['ms']:.1f} ms"
            for s in lat["slowest_steps"]
        ),
        "",
        *_misses_markdown(r.get("budget"), p.get("machine_stalls")),
        "## Windows",
        "",
        md_table(
            [
                "steps",
                "median ms",
                "p99 ms",
                "max ms",
                "feedback median ms",
                "fallbacks",
                "main reasons",
                "others' CPU (cores)",
            ],
            win_rows,
        ),
        "",
    ]
    if sites:
        lines += [
            "## What the traced windows retained (tracemalloc, largest sites)",
            "",
            md_table(["window", "allocation site", "size (KiB)", "blocks"], sites),
            "",
        ]
    lines += ["## Provenance", "", common.environment_markdown(p["environment"], p["load_after"]), ""]
    return "\n".join(lines)
