"""The reference policy on the paper's two experiments: the pass criteria of paper_spec.md
section 11, on a few seeds run as one batch of worlds (formation_env/evaluation/reproduce.py), and
the policy's API and behaviour on recorded observations. The full 20-seed table:
`formation-env reproduce --seeds 20`.
"""

from __future__ import annotations

import ast
import inspect

import numpy as np
import pytest

import formation_env
from formation_env.policies import ReferencePolicy, make_policy, policy_names, unit_action
from formation_env.policies.reference import ReferenceParams
from formation_env.evaluation.reproduce import TOL, check, diamond_criteria, obstacles_criteria, rollout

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
    assert obstacles["r1_avoids_only_o1"].all() and obstacles["r3_avoids_only_o2"].all()
    assert (obstacles["r2_avoidance_steps"] == 0).all(), obstacles["r2_avoidance_steps"]
    assert (obstacles["r1_episodes"] == 1).all() and (obstacles["r3_episodes"] == 1).all()
    assert (obstacles["body_switches"] == 0).all() and (obstacles["heading_error_avoiding"] < np.pi / 2).all()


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
    np.testing.assert_allclose(policy.memory.time, venv.dt)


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
    on R1's way: merged into one virtual obstacle, R1 goes round both, no contact, converges.
    (Seed 0: R1 first gives way to R2, then passes the pair 9 mm off, the speed barrier's side of
    its 5 mm margin.)"""
    import dataclasses

    from formation_env.scenarios import ObstacleSpec

    base = formation_env.get_scenario("paper_obstacles")
    pair = (ObstacleSpec(0.45, 0.26, 0.06), ObstacleSpec(0.45, 0.46, 0.06), ObstacleSpec(0.45, -0.33, 0.06))
    r = rollout(dataclasses.replace(base, obstacles=pair, name="pair"), np.arange(SEEDS))
    assert r["contacts"].sum() == 0 and r["gap_obstacle"].min() > ReferenceParams().barrier_margin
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


def test_one_compiled_call_per_period(monkeypatch):
    """act_batch is one call of the compiled driver, with no Python loop over worlds, robots or
    bodies around it; memory and diagnostics come back as named arrays."""
    from formation_env.policies.reference import driver, policy as policy_module

    calls = []
    monkeypatch.setattr(policy_module, "act", lambda *args: calls.append(1) or driver.act(*args))
    venv = formation_env.vector_env("paper_obstacles", num_worlds=3, seed=0)
    policy = ReferencePolicy(venv)
    obs, _ = venv.reset()
    for _ in range(5):
        obs, *_ = venv.step(policy.act_batch(obs))
    assert len(calls) == 5
    assert isinstance(policy.memory, driver.Memory) and policy.memory.present.shape == (3, venv.num_slots)
    assert list(policy.diagnostics_batch) == list(driver.Diagnostics._fields)
    source = ast.parse(inspect.getsource(ReferencePolicy.act_batch).strip().replace("\n    ", "\n"))
    assert not [n for n in ast.walk(source) if isinstance(n, (ast.For, ast.While, ast.comprehension))]


def _recorded(scenario="paper_obstacles", worlds=2, steps=300, **kw):
    """(venv, observations) of a closed-loop reference episode."""
    venv = formation_env.vector_env(scenario, num_worlds=worlds, seed=2, **kw)
    policy = ReferencePolicy(venv)
    obs, _ = venv.reset()
    seen = []
    for _ in range(steps):
        seen.append(obs)
        obs, *_ = venv.step(policy.act_batch(obs))
    return venv, seen


@pytest.fixture(scope="module")
def recorded():
    return _recorded()


def test_recorded_sequence_keeps_the_laws_properties(recorded):
    """On a recorded episode: the diagnostics are consistent with each other and with the
    actions; omega and the wheel speeds stay within their limits; reset replays the same."""
    venv, seen = recorded
    policy = ReferencePolicy(venv)
    p, first, diagnostics = policy.params, [], []
    for obs in seen:
        actions = policy.act_batch(obs)
        d = policy.diagnostics_batch
        first.append(actions)
        diagnostics.append(d)
        on = d["mode"] >= 0
        assert (np.isnan(d["setpoint"]) == ~on).all() and (np.abs(d["setpoint"][on]) <= np.pi).all()
        np.testing.assert_allclose(d["lyapunov"][on], 0.5 * d["setpoint"][on] ** 2, rtol=1e-12)  # eq. (23)
        avoid = d["mode"] == 1
        assert ((d["direction"] != 0) == avoid).all() and ((d["phase"] != 0) == avoid).all()
        assert ((d["obstacle"] >= 0) == avoid).all() and np.isfinite(d["obstacle_xy"][avoid]).all()
        assert (np.abs(d["omega"]) <= p.omega_max).all() and (np.abs(d["omega_s"]) <= p.omega_max).all()
        assert (np.abs(d["v"]) + 0.5 * np.abs(d["omega"]) * p.wheel_base <= p.v_wheel_max + 1e-12).all()
        assert ((d["v"] == 0) & (d["omega"] == 0))[~on].all() and (d["v"] >= 0).all()
        np.testing.assert_array_equal(actions, unit_action(d["v"], d["omega"], venv.scenario.v_max,
                                                           venv.scenario.omega_max))
    assert any((d["mode"] == 1).any() for d in diagnostics)  # the stretch has avoidance in it
    policy.reset()
    assert policy.memory is None and policy.diagnostics_batch == {}
    for obs, actions in zip(seen, first):
        np.testing.assert_array_equal(policy.act_batch(obs), actions)


def test_float32_and_float64_observations_act_alike(recorded):
    """The controller reads observations as float64 whatever they hold: a policy fed float32 and
    one fed the same values as float64 (and one mixing both) agree bit for bit."""
    venv, seen = recorded
    policies = [ReferencePolicy(venv) for _ in range(3)]
    for t, obs in enumerate(seen):
        given = (obs, obs.astype(np.float64), obs.astype(np.float64) if t % 2 else obs)
        out = [(pol.act_batch(o), pol.diagnostics_batch, pol.memory) for pol, o in zip(policies, given)]
        for actions, diag, memory in out[1:]:
            np.testing.assert_array_equal(actions, out[0][0])
            for k in diag:
                np.testing.assert_array_equal(diag[k], out[0][1][k])
            for a, b in zip(memory, out[0][2]):
                np.testing.assert_array_equal(a, b)


def test_numba_disabled_runs_the_same_source(recorded, tmp_path):
    """NUMBA_DISABLE_JIT=1 runs the controller as plain Python (to step through it in a
    debugger): the same actions and diagnostics, on a stretch with avoidance in it."""
    import os
    import pickle
    import subprocess
    import sys

    venv, seen = recorded
    seq = np.stack(seen[:120])
    policy = ReferencePolicy(venv)
    expected = []
    for obs in seq:
        expected.append((policy.act_batch(obs), dict(policy.diagnostics_batch)))
    assert any((d["mode"] == 1).any() for _, d in expected)
    np.save(tmp_path / "obs.npy", seq)
    script = (
        "import pickle, sys, numpy as np, formation_env\n"
        "from formation_env.policies import ReferencePolicy\n"
        "venv = formation_env.vector_env('paper_obstacles', num_worlds=2, seed=2)\n"
        "policy = ReferencePolicy(venv)\n"
        "out = [(policy.act_batch(o), dict(policy.diagnostics_batch)) for o in np.load(sys.argv[1])]\n"
        "pickle.dump(out, open(sys.argv[2], 'wb'))\n"
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    subprocess.run([sys.executable, "-c", script, str(tmp_path / "obs.npy"), str(tmp_path / "out.pkl")], check=True,
                   env=env)
    got = pickle.load(open(tmp_path / "out.pkl", "rb"))
    for (a, da), (b, db) in zip(expected, got):
        np.testing.assert_array_equal(a, b)
        for k in da:
            np.testing.assert_array_equal(da[k], db[k])


def test_check_table_has_every_criterion_and_passes():
    rows = check(seeds=2)
    assert len(rows) == 17 and all(r["seeds"] == 2 for r in rows)
    assert all(r["pass"] for r in rows), [r for r in rows if not r["pass"]]



def test_random_scenarios_have_no_obstacle_collision():
    """The random generator across sizes (3-6 robots, 2-8 obstacles), 2 seeds each here; the
    100-episode run is in docs/reference_controller.md."""
    from formation_env.evaluation import evaluate

    rows, _ = evaluate(["reference"], "random_mix", episodes=2, seed=100, progress=False)
    assert sum(r["collisions_obstacle"] for r in rows) == 0
    assert sum(r["collisions_robot"] for r in rows) == 0
