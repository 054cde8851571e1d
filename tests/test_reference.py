"""The reference policy on the paper's two experiments: the pass criteria of paper_spec.md
section 11, on a few seeds run as one batch of worlds (formation_env/reproduce.py). The full
20-seed table: `formation-env reproduce --seeds 20`.
"""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import numpy as np
import pytest

import formation_env
from formation_env.policies import ReferencePolicy, make_policy, policy_names
from formation_env.reproduce import TOL, check, diamond_criteria, obstacles_criteria, rollout

SEEDS = 5


@pytest.fixture(scope="module")
def diamond():
    return diamond_criteria(rollout("paper_diamond", np.arange(SEEDS)))


@pytest.fixture(scope="module")
def obstacles():
    return obstacles_criteria(rollout("paper_obstacles", np.arange(SEEDS)))


def test_diamond_triangle_settles_by_40s(diamond):
    assert (diamond["triangle_error_40s"] < TOL).all(), diamond["triangle_error_40s"]


def test_diamond_robot4_joins_within_45s(diamond):
    assert (diamond["robot4_time_to_2cm"] <= 45.0).all(), diamond["robot4_time_to_2cm"]


def test_diamond_join_does_not_disturb_the_triangle(diamond):
    assert (diamond["triangle_error_after_40s"] < 0.05).all(), diamond["triangle_error_after_40s"]


def test_diamond_final_error_and_heading(diamond):
    assert (diamond["error_90s"] < TOL).all(), diamond["error_90s"]
    assert (diamond["theta_tilde_p95_80_90s"] < 0.2).all(), diamond["theta_tilde_p95_80_90s"]


def test_diamond_no_robot_contact(diamond):
    assert (diamond["robot_contacts"] == 0).all() and (diamond["min_gap_robot"] > 0).all()


def test_obstacles_outer_robots_avoid_their_obstacle_once(obstacles):
    assert obstacles["r1_avoids_o1"].all() and obstacles["r3_avoids_o2"].all()
    assert (obstacles["r2_obstacle_avoidance_steps"] == 0).all(), obstacles["r2_obstacle_avoidance_steps"]
    assert (obstacles["r1_episodes"] == 1).all() and (obstacles["r3_episodes"] == 1).all()


def test_obstacles_clearance(obstacles):
    assert (obstacles["min_gap_obstacle"] > 0.01).all(), obstacles["min_gap_obstacle"]
    assert (obstacles["min_gap_robot"] > 0.0).all() and (obstacles["contacts"] == 0).all()


def test_obstacles_convergence(obstacles):
    assert (obstacles["error_30s"] < TOL).all(), obstacles["error_30s"]
    assert (obstacles["error_60s"] < 0.01).all(), obstacles["error_60s"]


# --- API -----------------------------------------------------------------------------------
def test_registry_builds_reference_and_random():
    env = formation_env.parallel_env(scenario="paper_obstacles")
    assert {"reference", "random"} <= set(policy_names())
    assert isinstance(make_policy("reference", env, k1=3.0), ReferencePolicy)
    with pytest.raises(ValueError, match="unknown policy"):
        make_policy("nope", env)


def test_dict_api_matches_batch_and_reports_diagnostics():
    env = formation_env.parallel_env(scenario="paper_obstacles")
    dict_policy, batch_policy = make_policy("reference", env), make_policy("reference", env)
    obs, _ = env.reset(seed=3)
    for _ in range(200):
        actions = dict_policy.act(obs)
        batch = np.zeros((1, len(env.possible_agents), env.observation_layout.size))
        for a, o in obs.items():
            batch[0, int(a.split("_")[1])] = o
        expected = batch_policy.act_batch(batch)[0]
        for a, act in actions.items():
            assert env.action_space(a).contains(act)
            np.testing.assert_array_equal(act, expected[int(a.split("_")[1])])
        obs, *_ = env.step(actions)
    diag = dict_policy.diagnostics["robot_0"]
    assert diag["mode"] in ("attraction", "avoidance") and diag["phase"] in ("none", "attractive", "repulsive")
    assert diag["direction"] in (-1, 0, 1) and np.isfinite(diag["setpoint"]) and diag["lyapunov"] >= 0


def test_batch_of_worlds_equals_each_world_alone():
    """Memory is per (world, slot): a batch of 4 worlds acts like 4 separate policies."""
    venv = formation_env.vector_env("paper_diamond", num_worlds=4, seed=10)
    batch_policy = ReferencePolicy(venv)
    single = [ReferencePolicy(venv) for _ in range(4)]
    obs, _ = venv.reset()
    for _ in range(120):
        actions = batch_policy.act_batch(obs)
        for w, p in enumerate(single):
            np.testing.assert_allclose(actions[w], p.act_batch(obs[w : w + 1])[0], atol=1e-6)
        obs, *_ = venv.step(actions)


def test_robot_joining_mid_episode_gets_fresh_memory():
    """paper_diamond: robot_3 appears at 40 s; its first action must equal that of a policy that
    has never seen it (no reset in between)."""
    env = formation_env.parallel_env(scenario="paper_diamond")
    policy = make_policy("reference", env)
    obs, _ = env.reset(seed=1)
    while "robot_3" not in obs:
        obs, *_ = env.step(policy.act(obs))
    fresh = make_policy("reference", env)
    np.testing.assert_array_equal(policy.act(obs)["robot_3"], fresh.act({"robot_3": obs["robot_3"]})["robot_3"])


def test_world_restart_in_a_vector_env_clears_that_world_only():
    """The vector env resets a finished world inside `step`; the policy sees the progress field
    go back and starts that world's memory afresh."""
    venv = formation_env.vector_env("paper_obstacles", num_worlds=2, seed=0, max_cycles=60)
    policy = ReferencePolicy(venv)
    obs, _ = venv.reset()
    for _ in range(60):
        obs, *_ = venv.step(policy.act_batch(obs))  # the 60th step resets both worlds
    assert policy.diagnostics_batch["mode"][:, 0].tolist() == [1, 1]  # R1 was avoiding O1
    np.testing.assert_array_equal(policy.act_batch(obs), ReferencePolicy(venv).act_batch(obs))
    # the clock of the chatter guard restarted: one period old, not 61
    np.testing.assert_allclose(policy.memory["sel"].time, venv.dt)


def test_dict_loop_survives_a_robot_leaving():
    """breakdown: a robot leaves mid-episode; its last observation is reported but it must get
    no action (the env rejects actions for agents not in env.agents)."""
    env = formation_env.parallel_env(scenario="breakdown")
    policy = make_policy("reference", env)
    obs, _ = env.reset(seed=0)
    left = False
    while env.agents:
        obs, _, term, _, _ = env.step(policy.act(obs))
        left |= any(term.values())
    assert left


def test_overlapping_obstacles_are_avoided_as_one():
    """Two obstacles whose circles of influence overlap (a 8 cm gap the 13 cm robot cannot pass)
    on R1's way: merged into one virtual obstacle, R1 goes round both, no contact, converges."""
    import dataclasses

    from formation_env.scenarios import ObstacleSpec

    base = formation_env.get_scenario("paper_obstacles")
    pair = (ObstacleSpec(0.45, 0.26, 0.06), ObstacleSpec(0.45, 0.46, 0.06), ObstacleSpec(0.45, -0.33, 0.06))
    r = rollout(dataclasses.replace(base, obstacles=pair, name="pair"), np.arange(SEEDS))
    assert r["contacts"].sum() == 0 and r["gap_obstacle"].min() > 0.01
    assert np.nanmax(r["error"][-1]) < 0.01


def test_random_policy_is_seeded():
    env = formation_env.parallel_env(scenario="paper_diamond")
    obs, _ = env.reset(seed=0)
    a, b = make_policy("random", env), make_policy("random", env)
    a.reset(seed=5)
    b.reset(seed=5)
    first, second = a.act(obs), b.act(obs)
    for agent in obs:
        assert env.action_space(agent).contains(first[agent])
        np.testing.assert_array_equal(first[agent], second[agent])


def test_hot_path_has_no_loop_over_robots_or_obstacles():
    """Vectorization: the controller's per-period code has no Python loop over robots, worlds or
    obstacles. The only loops are over fixed counts (merge passes, closure squarings) and over
    the fields of a memory or Bodies tuple. Construction and the dict adapter `diagnostics` are
    excluded."""
    import formation_env.control as control
    from formation_env.policies import reference

    allowed = {
        "range(passes)", "range(int(np.ceil(np.log2(max(m, 2)))))",  # cluster merge passes, squarings
        "bodies", "zip(bodies, sub)",  # the five arrays of a Bodies tuple
        "mem.items()", "zip(old, new)", "MEMORY",  # the per-slot memory arrays
    }
    trees = [ast.parse(Path(inspect.getfile(m)).read_text())
             for m in (control.attraction, control.limit_cycle, control.law, control.selection)]
    cls = next(n for n in ast.parse(Path(inspect.getfile(reference)).read_text()).body
               if isinstance(n, ast.ClassDef) and n.name == "ReferencePolicy")
    cls.body = [n for n in cls.body if getattr(n, "name", "") not in ("diagnostics", "__init__")]
    found = set()
    for tree in trees + [cls]:
        for node in ast.walk(tree):
            if isinstance(node, (ast.For, ast.comprehension)):
                found.add(ast.unparse(node.iter))
            elif isinstance(node, ast.While):
                found.add(ast.unparse(node.test))
    assert found <= allowed, found - allowed


def test_check_table_has_every_criterion_and_passes():
    rows = check(seeds=2)
    assert len(rows) == 15 and all(r["seeds"] == 2 for r in rows)
    assert all(r["pass"] for r in rows), [r for r in rows if not r["pass"]]



def test_random_scenarios_have_no_obstacle_collision():
    """The random generator across sizes (3-6 robots, 2-8 obstacles), 2 seeds each here; the
    100-episode run is in docs/reference_controller.md."""
    from formation_env.evaluation import evaluate

    rows, _ = evaluate(["reference"], "random_mix", episodes=2, seed=100, progress=False)
    assert sum(r["collisions_obstacle"] for r in rows) == 0
    assert sum(r["collisions_robot"] for r in rows) == 0
