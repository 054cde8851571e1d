"""The robustness study: suites with [[conditions]], the table over conditions and its figure."""

import math

import pytest

from formation_env.evaluation import evaluate, load_suite
from formation_env.evaluation.harness import check_suite
from formation_env.evaluation.robustness import condition_axes, main, robustness_table

SUITE = """
name = "tiny"
[[entries]]
label = "a"
scenario = "random"
overrides = { num_robots = 3, num_obstacles = 1, duration = 15.0 }
[[entries]]
label = "b"
scenario = "random"
overrides = { num_robots = 3, num_obstacles = 0, duration = 15.0, shape = "line" }
[[conditions]]
label = "nominal"
axes = { "range" = inf }
[[conditions]]
label = "near"
axes = { "range" = 0.2 }
overrides = { sensing_range = 0.2, num_obstacles = 0 }
"""


@pytest.fixture
def suite(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(SUITE)
    return str(path)


def test_conditions_cross_every_entry_and_override_it(suite):
    _, entries = load_suite(suite)
    assert [e.label for e in entries] == ["a/nominal", "b/nominal", "a/near", "b/near"]
    assert entries[2].overrides == {"num_robots": 3, "num_obstacles": 0, "duration": 15.0, "sensing_range": 0.2}
    assert entries[0].overrides == {"num_robots": 3, "num_obstacles": 1, "duration": 15.0}
    assert condition_axes(suite) == {"nominal": {"range": math.inf}, "near": {"range": 0.2}}


def test_bundled_robustness_suite_builds():
    assert len(check_suite("robustness")) == 4 * len(condition_axes("robustness"))


def test_a_condition_without_axes_is_named(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(SUITE.replace('axes = { "range" = 0.2 }\n', ""))
    with pytest.raises(ValueError, match=r"\['near'\] need an axes table"):
        condition_axes(str(path))
    with pytest.raises(ValueError, match="no \\[\\[conditions\\]\\]"):
        condition_axes("standard")


def test_table_pools_the_episodes_of_each_condition(suite):
    rows, _ = evaluate(["reference"], suite, episodes=2, progress=False)
    table = robustness_table(rows, suite)
    assert {(t["value"], t["metric"]) for t in table} == {(v, m) for v in (0.2, math.inf) for m in ("score", "success")}
    near = [r["score"] for r in rows if r["scenario"].endswith("/near")]
    row = next(t for t in table if t["value"] == 0.2 and t["metric"] == "score")
    assert row["n"] == 4 and row["mean"] == pytest.approx(sum(near) / 4)


def test_command_writes_the_csv_and_the_figure(suite, tmp_path):
    main(["--policy", "reference", "potential_field", "--suite", suite, "--episodes", "1", "--out", str(tmp_path / "r")])
    lines = (tmp_path / "r" / "robustness.csv").read_text().splitlines()
    assert lines[0] == "policy,axis,value,metric,mean,ci95,n" and len(lines) == 1 + 2 * 2 * 2
    assert (tmp_path / "r" / "robustness.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(SystemExit):
        main(["--policy", "reference", "--suite", "standard", "--out", str(tmp_path / "s")])
