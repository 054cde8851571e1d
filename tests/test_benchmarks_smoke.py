"""The benchmark runner works end to end (tiny sizes; no timing is asserted)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_quick_benchmark_writes_well_formed_json(tmp_path):
    if not (ROOT / "benchmarks" / "__main__.py").exists():
        pytest.skip("benchmarks/ is not part of this checkout")
    out, png = tmp_path / "results.json", tmp_path / "scaling.png"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--tiny", "--no-peers", "--out", str(out), "--png", str(png)],
                   cwd=ROOT, env=env, check=True, capture_output=True, timeout=300)
    res = json.loads(out.read_text())
    assert {"meta", "parallel", "parallel_big", "vector", "scaling", "reset", "memory", "floor", "peers", "goals",
            "reference_policy", "sb3_collection"} <= set(res)
    for row in res["parallel"]:
        assert {"N", "M", "us_per_step", "agent_steps_per_s"} <= set(row) and row["agent_steps_per_s"] > 0
    for row in res["vector"] + res["scaling"]:
        assert {"B", "N", "M", "ms_per_step", "agent_steps_per_s"} <= set(row) and row["agent_steps_per_s"] > 0
    assert res["memory"]["bytes_per_world"] > 0
    for row in res["swarm"]:  # issue 23's table; navground is a peer, off here
        assert row["env_steps_per_s"] > 0 and row["bytes_per_world"] > 0 and "navground_steps_per_s" not in row
    assert res["peers"] == {"skipped": "peers disabled (--no-peers)"}
    for row in res["reference_policy"]:
        assert row["robot_steps_per_s"] > 0 and row["env_plus_reference_robot_steps_per_s"] > 0
    for row in res["sb3_collection"]:
        assert "skipped" in row or (row["collection_steps_per_s"] > 0 and row["residual"])
    for goal in res["goals"]:
        assert {"goal", "measured", "target", "ratio", "met"} <= set(goal)
    assert {"parallel_vs_floor", "vector_vs_floor"} <= set(res["paired"])  # no peers: no peer pairs
    for pair in res["paired"].values():
        assert len(pair["ours"]) == len(pair["ref"]) == len(pair["ratios"]) >= 1 and pair["ratio"] > 0
    assert any(g.get("paired") for g in res["goals"])
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return
    assert png.exists() and png.stat().st_size > 0


def test_absolute_goals_are_also_judged_at_the_speed_the_peers_give_the_machine():
    if not (ROOT / "benchmarks" / "results.json").exists():
        pytest.skip("benchmarks/ is not part of this checkout")
    sys.path.insert(0, str(ROOT))
    try:
        import benchmarks
    finally:
        sys.path.remove(str(ROOT))
    res = json.loads((ROOT / "benchmarks" / "results.json").read_text())
    res["peers"] = {k: {"agent_steps_per_s": v * (0.25 if "mpe2" in k else 1.0)} for k, v in benchmarks.ISSUE_PEERS.items()}
    assert benchmarks.machine_speed(res) == 0.25  # the median: two of three peers 4x slower
    rows = {g["goal"]: g for g in benchmarks.goals(res)}
    ref = rows["reference policy act_batch 1024x4 >= 1 M robot-steps/s"]
    scaled = [g for g in benchmarks.goals(res) if g["goal"].startswith("  same, target scaled")]
    assert len(scaled) == 2 and scaled[0]["measured"] == ref["measured"]
    assert scaled[0]["target"] == 0.25e6
    assert benchmarks.machine_speed({"peers": {"skipped": "peers disabled (--no-peers)"}}) is None


def test_against_times_two_versions_in_one_process():
    if not (ROOT / "benchmarks" / "against.py").exists() or not (ROOT / ".git").exists():
        pytest.skip("needs benchmarks/ and the git history")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-m", "benchmarks.against", "HEAD", "--worlds", "2", "--rounds", "2"],
                         cwd=ROOT, env=env, check=True, capture_output=True, text=True, timeout=300).stdout
    assert "HEAD against the working tree, vector env 2x4x4, 2 rounds" in out and "old/new" in out


def test_the_swarm_timeline_counts_the_robots_in_contact(monkeypatch):
    if not (ROOT / "benchmarks" / "swarm.py").exists():
        pytest.skip("benchmarks/ is not part of this checkout")
    monkeypatch.syspath_prepend(str(ROOT))
    from benchmarks.swarm import timeline

    rows = timeline(64, steps=60, window=20, log=lambda line: None)
    assert [r["steps"] for r in rows] == [[0, 19], [20, 39], [40, 59]]
    assert all(r["median_us"] > 0 for r in rows)
    assert rows[0]["robots_in_contact"] == 0 < rows[-1]["robots_in_contact"]  # the random walk bumps by 2-3 s
