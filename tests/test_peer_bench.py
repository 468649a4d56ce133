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
