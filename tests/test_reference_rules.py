"""Each [X] rule of the reference controller, switched off alone, brings back the failure it is
there for (docs/reference_controller.md); the same episode under the defaults does not fail."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from formation_env.evaluation.harness import load_suite
from formation_env.evaluation.reproduce import obstacles_criteria, rollout
from formation_env.scenarios import get_scenario


def _paper_obstacles(**params):
    """The reproduction criteria of paper_obstacles, seed 0 (the seed the docs show)."""
    return obstacles_criteria(rollout("paper_obstacles", np.arange(1), **params))


@pytest.fixture(scope="module")
def defaults():
    return _paper_obstacles()


@pytest.mark.parametrize("rule, failure", [
    # R1, going round O1, passes 4 cm from R2: it switches to R2 and back
    ({"switch_margin": 0.0}, "body_switches"),
    # R2 swerves round R1, which is behind it
    ({"ignore_behind": False}, "r2_avoidance_steps"),
    # without the barrier R1 closes on R2 until R2 is the closest hindering body
    ({"speed_barrier": 0.0}, "body_switches"),
    # eqs. (17)-(18) in metres: a weak pull to R_c, R1 and R3 leave and re-enter the cycle
    ({"normalized_cycle": False}, "body_switches"),
])
def test_rule_off_brings_its_failure_back(defaults, rule, failure):
    assert defaults[failure][0] == 0
    assert _paper_obstacles(**rule)[failure][0] > 0


def test_final_approach_floor_reaches_the_node(defaults):
    """eq. (20a) alone closes the last millimetres like 1/t: still > 0.5 mm off at 60 s."""
    assert defaults["error_60s"][0] < 5e-4
    assert _paper_obstacles(approach_gain=0.0)["error_60s"][0] > 2e-3


def _clutter(label, seed, **params):
    """Largest final distance error (m) of one `clutter` suite episode, and its contact events."""
    entry = {e.label: e for e in load_suite("clutter")[1]}[label]
    scenario = dataclasses.replace(get_scenario(entry.scenario), **entry.overrides)
    r = rollout(scenario, np.array([seed]), **params)
    return float(np.nanmax(r["error"][-2])), int(r["contacts"].sum())


@pytest.mark.parametrize("rule, seed", [
    # two robots nose to nose beside an obstacle, each held still by the barrier: parked for good
    ({"blocked_speed": 0.0}, 3),
    # 20 cm gaps read as walls: robots go round whole groups and park on the rims of clusters
    ({"pass_margin": 0.04}, 0),
])
def test_clutter_rule_off_parks_robots(rule, seed):
    error, contacts = _clutter("line3", seed)
    assert error < 0.02 and contacts == 0
    error, contacts = _clutter("line3", seed, **rule)
    assert error > 0.5 and contacts == 0


def test_clusters_let_a_robot_past_a_pair_it_cannot_pass_between():
    """An 8 cm gap, too narrow for the 13 cm robot, on R1's way (as in test_reference.py): one
    circle round both, or R1 stays stuck at the pair for the rest of the episode."""
    from formation_env.scenarios import ObstacleSpec

    pair = (ObstacleSpec(0.45, 0.26, 0.06), ObstacleSpec(0.45, 0.46, 0.06), ObstacleSpec(0.45, -0.33, 0.06))
    scenario = dataclasses.replace(get_scenario("paper_obstacles"), obstacles=pair, name="pair")
    stuck = rollout(scenario, np.arange(4), cluster_obstacles=False)
    assert np.nanmax(stuck["error"][-2]) > 1.0
