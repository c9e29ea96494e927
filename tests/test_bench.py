"""Smoke test of `python -m safe_invariance_env.bench --quick`: the shape of its report."""

from __future__ import annotations

import json
import math

import pytest

from safe_invariance_env.bench.__main__ import TARGETS, main
from safe_invariance_env.bench.sections import shield_cells
from safe_invariance_env.bench.setups import ROW_COUNTS

pytest.importorskip("cvxpy")


def _times(node):
    """Every (key path, value) of a median/p99 entry in the report."""
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ("median_us", "p99_us", "steps_per_s", "fps"):
                yield key, value
            else:
                yield from _times(value)
    elif isinstance(node, list):
        for value in node:
            yield from _times(value)


def test_quick_bench_writes_every_documented_key(tmp_path, capsys) -> None:
    path, figure = tmp_path / "bench.json", tmp_path / "scaling.png"
    main(["--quick", "--no-progress", "--json", str(path), "--plot", str(figure)])
    assert figure.stat().st_size > 10_000
    report = json.loads(path.read_text())
    assert set(report) == {
        "shield_call",
        "physical_limit",
        "peer",
        "throughput",
        "ppo",
        "pusher",
        "scaling",
        "targets",
        "meta",
    }
    solvers = report["meta"]["solvers"]
    assert "active_set" in solvers
    cells = {(r["rows"], r["backend"], r["solver"]) for r in report["shield_call"]}
    assert cells == {(rows, *cell) for rows in ROW_COUNTS for cell in shield_cells(solvers)}
    for cell in report["shield_call"]:
        assert set(cell) >= {"model", "shield", "total", "corrected_fraction"}
        assert 0.0 <= cell["infeasible_fraction"] <= 1.0
        total = cell["total"]  # the tail per row count and backend
        assert 0.0 < total["median_us"] <= total["p99_us"] <= total["max_us"]
    assert set(report["physical_limit"]) >= {
        "mj_step",
        "backend_compute",
        "backend_read",
        "evaluate_data",
        "physics_step",
        "physics_step_shielded_compiled",
        "physics_step_shielded_numpy",
        "env_physics_step_unshielded",
        "env_physics_step_shielded",
    }
    for entry in report["peer"]:
        peers = [key for key in entry if key.startswith("cvxpy_")]
        assert peers, entry
        for key in peers:
            assert entry[key]["max_tau_difference"] < 1e-3  # the peer solves the same QP
            assert entry[key]["qp_ratio"] > 0.0
    assert set(report["throughput"]) >= {
        "unshielded",
        *(f"{b}:{s}" for b, s in shield_cells(solvers)),
        "compiled:approximate_chain",
    }
    for name, variant in report["throughput"].items():  # each shielded env's own tail
        if isinstance(variant, dict) and name != "unshielded":
            latency = variant["shield_latency"]
            assert latency["samples"] > 0
            assert 0.0 < latency["p50_us"] <= latency["p99_us"] <= latency["max_us"]
    assert report["ppo"]["ratio"] > 0.0
    assert set(report["pusher"]) >= {"unshielded", "compiled_loop", "python_loop"}
    assert {r["dof"] for r in report["scaling"]["dof"]} == {2, 7}
    assert [r["envs"] for r in report["scaling"]["envs"]] == [1, 2]
    assert math.isfinite(report["scaling"]["row_growth"])  # rows^k from 10 to 400 rows
    for r in report["scaling"]["envs"]:  # 2 env steps of 20 physics steps per env
        assert r["shield_latency"]["samples"] == 2 * 20 * r["envs"]
    assert set(report["targets"]) == set(TARGETS)
    times = list(_times(report))
    assert len(times) > 50
    for key, value in times:
        assert math.isfinite(value) and value > 0.0, (key, value)
    printed = capsys.readouterr().out
    assert "Targets" in printed
    # --from prints an earlier report without measuring; the same tables
    assert main(["--from", str(path)]) == 0
    assert capsys.readouterr().out.strip() == printed.split("\nwrote ")[0].strip()


def test_bench_from_an_unreadable_file_is_one_line(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--from", str(tmp_path / "missing.json")])
    assert exit_info.value.code == 2
    assert "--from: cannot read" in capsys.readouterr().err
