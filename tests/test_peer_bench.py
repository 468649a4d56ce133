"""``sqp-tube bench peer``: files, ratio table, agreement, unavailable peers (tiny sizes)."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from sqp_tube import cli

pytestmark = pytest.mark.skipif(importlib.util.find_spec("casadi") is None, reason="needs casadi (bench extra)")

TINY = ["--prime-steps", "0", "--quiet", "--repeats", "1", "--no-plot", "--steps", "4"]


def test_peer_command_tables_and_agreement(tmp_path, monkeypatch):
    from sqp_tube.peers import registry

    real = registry.unavailable_reason
    monkeypatch.setattr(
        registry, "unavailable_reason", lambda name: "no licence here" if name == "rti-qrqp" else real(name)
    )
    out = tmp_path / "peer"
    argv = ["bench", "peer", "--scenario", "paper-w2", "--backends", "osqp", "--peers", "ipopt,fatrop,rti-qrqp"]
    assert cli.main([*argv, "--out", str(out), *TINY]) == 0
    data = json.loads((out / "peer.json").read_text(encoding="utf-8"))
    (block,) = data["scenarios"]
    assert block["scenario"]["name"] == "paper-w2"
    assert block["unavailable"] == {"rti-qrqp": "no licence here"}  # reported, not dropped
    assert [p["peer"] for p in block["peers"]] == ["ipopt", "fatrop"]
    (ours,) = block["ours"]
    assert block["fastest_ours"] == ours["label"] == "osqp (linearized)"
    for row, peer in zip(block["comparison"], block["peers"], strict=True):
        po, oo = peer["latency_ms"]["total"], ours["latency_ms"]["total"]
        assert row["speedup_median"] == pytest.approx(po["median"] / oo["median"])
        assert row["speedup_p99"] == pytest.approx(po["p99"] / oo["p99"])
        # the peer's Problem 2 solve against our feedback phase (its Problem 2 QP included)
        p2, fb = peer["latency_ms"]["p2_qp"]["median"], ours["latency_ms"]["feedback"]["median"]
        assert p2 > 0 and row["feedback_speedup_median"] == pytest.approx(p2 / fb)
        c_o, c_p = ours["closed_loop_cost"], peer["closed_loop_cost"]
        assert row["cost_difference"] == pytest.approx((c_o - c_p) / c_p)
        assert peer["steps_timed"] == 3 and peer["build_time_s"][0] > 0
    fi = block["agreement"]["fatrop_vs_ipopt"]
    th = {p["peer"]: np.asarray(p["thrust"]) for p in block["peers"]}
    share = np.abs(th["fatrop"] - th["ipopt"]) / np.array([4000.0, 4000.0, 2000.0])
    assert fi["max_thrust_difference_share"] == pytest.approx(share.max()) and fi["agree"]
    ref = block["reference"]
    assert ref["label"].startswith("ours: clarabel (soc)") and ref["fallbacks"] == 0
    for name, v in block["agreement"]["vs_reference"].items():
        cost = next(p["closed_loop_cost"] for p in block["peers"] if p["peer"] == name)
        assert v["cost_difference"] == pytest.approx((cost - ref["closed_loop_cost"]) / ref["closed_loop_cost"])
    md = (out / "peer-paper-w2.md").read_text(encoding="utf-8")
    assert "`rti-qrqp`: no licence here" in md and "## Our fastest back-end (osqp (linearized))" in md
    assert "our feedback phase against the peer's Problem 2 solve (median)" in md
    assert "Wall time of the whole command" in (out / "peer.md").read_text(encoding="utf-8")


def test_rounds_run_ours_and_the_peers_in_turn_and_pool_each_ones_steps(tmp_path, monkeypatch):
    """``--rounds 2``: ours, the peer, ours, the peer (not ours twice, then the peer twice),
    the priming steps only in the first round, and each controller's timed steps pooled over
    both rounds (2 × 3 after the excluded cold step)."""
    from sqp_tube.benchmarks import common, peer

    order = []
    run_closed_loop, timed_runs = common.run_closed_loop, peer._timed_runs

    def ours(spec, repeats=1, prime_steps=10):
        order.append(("ours", prime_steps))
        return run_closed_loop(spec, repeats=repeats, prime_steps=prime_steps)

    def theirs(make, sc, args, prime_steps=None):
        order.append(("peer", prime_steps))
        return timed_runs(make, sc, args, prime_steps)

    monkeypatch.setattr(common, "run_closed_loop", ours)
    monkeypatch.setattr(peer, "_timed_runs", theirs)
    out = tmp_path / "peer"
    argv = ["bench", "peer", "--scenario", "paper-w1", "--backends", "osqp", "--peers", "ipopt", "--no-reference"]
    tiny = ["--prime-steps", "2", "--quiet", "--repeats", "1", "--no-plot", "--steps", "4"]
    assert cli.main([*argv, "--rounds", "2", "--out", str(out), *tiny]) == 0
    assert order == [("ours", 2), ("peer", 2), ("ours", 0), ("peer", 0)]
    data = json.loads((out / "peer.json").read_text(encoding="utf-8"))
    assert data["settings"]["rounds"] == 2
    (block,) = data["scenarios"]
    assert block["ours"][0]["steps_timed"] == 6 and block["peers"][0]["steps_timed"] == 6
    assert len(block["peers"][0]["build_time_s"]) == 2
    assert "in each of 2 round(s)" in (out / "peer-paper-w1.md").read_text(encoding="utf-8")


def test_unknown_peer_is_an_error(tmp_path, capsys):
    rc = cli.main(["bench", "peer", "--peers", "snopt", "--out", str(tmp_path), *TINY])
    assert rc == 2 and "unknown peer 'snopt'" in capsys.readouterr().err


def _run(label, backend, norm_mode, n, lq1, lq2, median, cost):
    return {
        "label": label, "backend": backend, "norm_mode": norm_mode, "steps_timed": n,
        "qp_iterations": {"p1_median": 0.0, "p2_median": 0.0, "p1_lq": lq1, "p2_lq": lq2},
        "latency_ms": {"total": {"median": median}}, "closed_loop_cost": cost, "closed_loop_cost_runs": [cost],
        "fallbacks": 0, "tube_containment_share": 1.0, "others_cores_max": 0.0,
    }  # fmt: skip


def test_same_computation_groups_runs_the_riccati_recursion_solved():
    from sqp_tube.benchmarks import peer

    runs = [
        _run("osqp (linearized)", "osqp", "linearized", 200, 196, 199, 0.31, 4.47),  # 2 %: the same
        _run("clarabel (linearized)", "clarabel", "linearized", 200, 198, 200, 0.30, 4.47),
        _run("clarabel (soc)", "clarabel", "soc", 200, 200, 0, 1.2, 4.49),  # exact cones: the back-end solves
        _run("daqp (linearized)", "qpsolvers:daqp", "linearized", 200, 195, 200, 0.29, 4.47),  # 2.5 % to the back-end
    ]
    assert peer.same_computation(runs) == [0, 1]
    assert peer.same_computation(runs[:1] + runs[2:]) == []  # one alone is not pooled


def test_pooled_summary_pools_the_steps_of_its_runs():
    from sqp_tube.benchmarks import peer

    runs = [
        _run("osqp (linearized)", "osqp", "linearized", 3, 3, 3, 0.0, 4.0),
        _run("clarabel (linearized)", "clarabel", "linearized", 2, 2, 2, 0.0, 5.0),
    ]
    timings = [
        {"total": np.array([1e-3, 2e-3, 3e-3]), "feedback": np.array([1e-4, 1e-4, 1e-4])},
        {"total": np.array([10e-3, 20e-3]), "feedback": np.array([2e-4, 2e-4])},
    ]
    p = peer.pooled_summary(runs, timings)
    assert p["steps_timed"] == 5 and p["pooled_from"] == ["osqp (linearized)", "clarabel (linearized)"]
    assert p["latency_ms"]["total"]["median"] == pytest.approx(3.0)  # of 1, 2, 3, 10, 20 ms
    assert p["latency_ms"]["total"]["max"] == pytest.approx(20.0)
    assert p["closed_loop_cost"] == pytest.approx(4.5) and p["closed_loop_cost_runs"] == [4.0, 5.0]
    assert p["qp_iterations"]["p1_lq"] == 5


def test_peer_command_pools_back_ends_of_the_same_computation(tmp_path):
    out = tmp_path / "peer"
    argv = ["bench", "peer", "--scenario", "paper-w1", "--backends", "osqp,qpsolvers:daqp", "--peers", "ipopt",
            "--no-reference", "--out", str(out), "--prime-steps", "0", "--quiet", "--repeats", "1", "--no-plot",
            "--steps", "60"]  # fmt: skip (the one QP of the first steps that the back-end solves: < 2 %)
    assert cli.main(argv) == 0
    (block,) = json.loads((out / "peer.json").read_text(encoding="utf-8"))["scenarios"]
    pooled = block["pooled_ours"]
    # the steps after the cold start: every QP by the Riccati recursion on both back-ends
    assert pooled["pooled_from"] == ["osqp (linearized)", "qpsolvers:daqp (linearized)"]
    assert pooled["steps_timed"] == sum(r["steps_timed"] for r in block["ours"])
    assert block["fastest_ours"] == pooled["label"]  # the only candidate: neither run alone
    rows = [c for c in block["comparison"] if c["ours"] == pooled["label"]]
    (peer_run,) = block["peers"]
    assert rows[0]["speedup_median"] == pytest.approx(
        peer_run["latency_ms"]["total"]["median"] / pooled["latency_ms"]["total"]["median"]
    )
    assert "are pooled into one entry" in (out / "peer.md").read_text(encoding="utf-8")


def test_paced_runs_every_closed_loop_at_its_sampling_instants(tmp_path):
    """``--paced`` reaches ours, the peer and the reference: 3 runs of 4 steps at δ = 0.1 s
    take at least 3 × 0.3 s, the settings and the report say so, and the closed loops
    compute what they do back-to-back."""
    import time

    argv = ["bench", "peer", "--scenario", "paper-w1", "--backends", "osqp", "--peers", "ipopt", *TINY]
    t0 = time.perf_counter()
    assert cli.main([*argv, "--paced", "--out", str(tmp_path / "paced")]) == 0
    assert time.perf_counter() - t0 >= 0.9
    assert cli.main([*argv, "--out", str(tmp_path / "b2b")]) == 0
    paced, b2b = (json.loads((tmp_path / d / "peer.json").read_text(encoding="utf-8")) for d in ("paced", "b2b"))
    assert paced["settings"]["paced"] is True and b2b["settings"]["paced"] is False
    (bp,), (bb,) = paced["scenarios"], b2b["scenarios"]
    assert bp["ours"][0]["paced"] and bp["ours"][0]["label"].endswith(" paced")
    for a, b in ((bp["ours"][0], bb["ours"][0]), (bp["peers"][0], bb["peers"][0]), (bp["reference"], bb["reference"])):
        assert a["closed_loop_cost"] == pytest.approx(b["closed_loop_cost"], rel=1e-9)
    assert np.allclose(bp["peers"][0]["thrust"], bb["peers"][0]["thrust"], rtol=0.0, atol=1e-6)
    md = (tmp_path / "paced" / "peer-paper-w1.md").read_text(encoding="utf-8")
    assert "paced: each step called at its sampling instant" in md
