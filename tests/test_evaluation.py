"""Evaluation harness: same seed same table, workers and resume do not change results."""

import json

import pytest

from formation_env.evaluation import engine_fingerprint, evaluate, format_table, load_suite, suite_names

SUITE_TOML = """
name = "tiny"
description = "two short episodes for tests"
[[entries]]
label = "obstacles_short"
scenario = "paper_obstacles"
overrides = { max_cycles = 150 }
[[entries]]
label = "random_short"
scenario = "random"
overrides = { max_cycles = 120, num_robots = 3, num_obstacles = 3 }
"""


@pytest.fixture
def suite(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(SUITE_TOML)
    return str(path)


def test_bundled_suites_load():
    assert {"paper", "standard", "stress"} <= set(suite_names())
    _, entries = load_suite("standard")
    assert len(entries) >= 8


def test_same_seed_same_csv_and_workers_do_not_matter(suite, tmp_path):
    evaluate(["reference", "random"], suite, episodes=2, seed=3, out=tmp_path / "a", workers=1, progress=False)
    evaluate(["reference", "random"], suite, episodes=2, seed=3, out=tmp_path / "b", workers=2, progress=False)
    a = (tmp_path / "a" / "episodes.csv").read_text()
    assert a == (tmp_path / "b" / "episodes.csv").read_text()
    header = a.splitlines()[0].split(",")
    for col in ["policy", "scenario", "seed", "formation_error_mean", "formation_error_final", "converge_time",
                "collisions_robot", "collisions_obstacle", "collisions_wall", "min_clearance", "success", "score"]:
        assert col in header
    assert len(a.splitlines()) == 1 + 2 * 2 * 2
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["reference"]["obstacles_short"]["score"]["n"] == 2
    assert "reference" in format_table(summary)


def test_resume_skips_finished_episodes(suite, tmp_path):
    out = tmp_path / "r"
    evaluate(["random"], suite, episodes=2, seed=0, out=out, progress=False)
    full = (out / "episodes.csv").read_text()
    lines = (out / "episodes.jsonl").read_text().splitlines()
    (out / "episodes.jsonl").write_text("\n".join(lines[:2]) + "\n" + lines[2][:10])  # cut mid-line
    (out / "episodes.csv").unlink()
    evaluate(["random"], suite, episodes=2, seed=0, out=out, progress=False)
    assert (out / "episodes.csv").read_text() == full
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 2 + 1 + 2  # 2 kept, 1 broken, 2 redone


def test_resume_reruns_episodes_of_other_engine_code(suite, tmp_path, capsys):
    out = tmp_path / "r"
    evaluate(["random"], suite, episodes=1, seed=0, out=out, progress=False)
    full = (out / "episodes.csv").read_text()
    path = out / "episodes.jsonl"
    records = [json.loads(line) for line in path.read_text().splitlines()]
    assert {r["engine"] for r in records} == {engine_fingerprint()}
    records[0]["engine"] = "0" * 12  # as if recorded before an engine change
    records[0]["score"] = -1.0
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    evaluate(["random"], suite, episodes=1, seed=0, out=out, progress=True)
    assert "1 episodes recorded by other formation_env code" in capsys.readouterr().err
    assert (out / "episodes.csv").read_text() == full  # the stale record was run again, not reused


def test_ray_backend_matches_local(suite, tmp_path):
    pytest.importorskip("ray")
    local, _ = evaluate(["random"], suite, episodes=1, seed=0, progress=False)
    remote, _ = evaluate(["random"], suite, episodes=1, seed=0, backend="ray", workers=1, progress=False)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "error_curve"} for r in rows]  # noqa: E731
    assert json.dumps(strip(local), default=str) == json.dumps(strip(remote), default=str)
