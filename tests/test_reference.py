"""The reference policy on the paper's two experiments: the pass criteria of paper_spec.md
section 11, on a few seeds run as one batch of worlds. The full 20-seed check and ablations:
`PYTHONPATH=. python tests/test_reference.py --seeds 20 [--param paper_strict=True]
[--scenarios paper_diamond,paper_obstacles,slalom]`.

The policy sees only observations; the scoring below reads the simulator's arrays (poses,
gaps), which is the privileged view a judge has and the policy does not.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import sys
from pathlib import Path

import numpy as np
import pytest

import formation_env
from formation_env.policies import ReferencePolicy, make_policy, policy_names

SEEDS = 5
TOL = 0.02  # m: "reached" (paper_spec section 11)


def rollout(scenario, seeds, **params):
    """Run `len(seeds)` worlds of `scenario` under the reference policy, batched.

    World w uses seed seeds[0] + w (the vector env's rule), so it replays
    parallel_env(...).reset(seed=seeds[0] + w). Returns a dict of arrays over T steps:
    t (T,), error (T, B, N) m (nan when absent or without a node), gap_robot, gap_obstacle
    (T, B, N) m, contacts (T, B, N, 3) events, mode, obstacle_world (T, B, N) index of the
    avoided scenario obstacle (-1: none, -2: a robot), theta_tilde (T, B, N) rad.
    """
    venv = formation_env.vector_env(scenario, num_worlds=len(seeds), seed=int(seeds[0]))
    policy = ReferencePolicy(venv, **params)
    obs, info = venv.reset()
    sim = venv.sim
    rows = {k: [] for k in ("t", "error", "gap_robot", "gap_obstacle", "contacts", "mode", "obstacle_world", "theta_tilde")}
    for k in range(venv.scenario.cycles):
        active = sim.present.copy()
        actions = policy.act_batch(obs)
        d = policy.diagnostics_batch
        # Which world obstacle is being avoided: robot-frame centre -> world -> nearest obstacle.
        pose = sim.world.pose
        c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
        loc = np.nan_to_num(d["obstacle_xy"])
        wx = pose[..., 0] + c * loc[..., 0] - s * loc[..., 1]
        wy = pose[..., 1] + s * loc[..., 0] + c * loc[..., 1]
        ob = np.where(sim.world.obstacle_mask[..., None], sim.world.obstacle_pos, np.inf)[:, None]  # (B,1,M,2)
        near = np.argmin(np.hypot(wx[..., None] - ob[..., 0], wy[..., None] - ob[..., 1]), -1) if ob.shape[2] else 0
        which = np.where(d["mode"] == 1, np.where(d["obstacle_is_robot"], -2, near), -1)
        obs, _, _, _, info = venv.step(actions)
        gap_r, gap_o = sim.world.min_gaps()
        last = k == venv.scenario.cycles - 1  # the vector env has already reset the worlds then
        rows["t"].append((k + 1) * venv.dt)
        rows["error"].append(np.where(active & (info["node"] >= 0), info["distance_error"], np.nan))
        rows["gap_robot"].append(np.where(active, np.inf if last else gap_r, np.inf))
        rows["gap_obstacle"].append(np.where(active, np.inf if last else gap_o, np.inf))
        rows["contacts"].append(info["collisions"])
        rows["mode"].append(np.where(active, d["mode"], -1))
        rows["obstacle_world"].append(np.where(active, which, -1))
        rows["theta_tilde"].append(np.where(active & (d["mode"] >= 0), d["setpoint"], np.nan))
    return {k: np.asarray(v) for k, v in rows.items()}


def episodes(avoiding):
    """Number of avoidance episodes (rising edges of `avoiding` (T, ...)) per trailing index."""
    a = avoiding.astype(np.int8)
    return (np.diff(a, axis=0, prepend=0) == 1).sum(0)


def diamond_criteria(r):
    """paper_spec section 11, scenario A, per world (B,) arrays of the measured quantities."""
    t, e = r["t"], r["error"]
    at = lambda s: int(round(s / (t[1] - t[0]))) - 1  # noqa: E731  row of time s
    join = at(40.0)
    reached = e[join:, :, 3] < TOL
    first = np.where(reached.any(0), reached.argmax(0), np.iinfo(np.int64).max)
    late = (t >= 80.0) & (t <= 90.0)
    return {
        "triangle_error_40s": np.nanmax(e[join, :, :3], -1),
        "robot4_time_to_2cm": np.where(first < len(t), t[join + np.minimum(first, len(t) - join - 1)] - t[join], np.inf),
        "triangle_error_after_40s": np.nanmax(e[join:, :, :3], axis=(0, 2)),
        "error_90s": np.nanmax(e[-1], -1),
        "theta_tilde_p95_80_90s": np.nanpercentile(np.abs(r["theta_tilde"][late]), 95, axis=(0, 2)),
        "robot_contacts": r["contacts"][..., 0].sum(axis=(0, 2)),
        "min_gap_robot": r["gap_robot"].min(axis=(0, 2)),
    }


def obstacles_criteria(r):
    """paper_spec section 11, scenario B, per world. Slots: 0 = R1 (O1 = obstacle 0 on its way),
    1 = R2, 2 = R3 (O2 = obstacle 1)."""
    t, e, ow = r["t"], r["error"], r["obstacle_world"]
    at = lambda s: int(round(s / (t[1] - t[0]))) - 1  # noqa: E731
    return {
        "r1_avoids_o1": (ow[:, :, 0] == 0).any(0),
        "r3_avoids_o2": (ow[:, :, 2] == 1).any(0),
        "r2_obstacle_avoidance_steps": (ow[:, :, 1] >= 0).sum(0),
        "r2_robot_yield_steps": (ow[:, :, 1] == -2).sum(0),
        "r1_episodes": episodes(r["mode"][:, :, 0] == 1),
        "r3_episodes": episodes(r["mode"][:, :, 2] == 1),
        "min_gap_obstacle": r["gap_obstacle"].min(axis=(0, 2)),
        "min_gap_robot": r["gap_robot"].min(axis=(0, 2)),
        "contacts": r["contacts"].sum(axis=(0, 2, 3)),
        "error_30s": np.nanmax(e[at(30.0)], -1),
        "error_60s": np.nanmax(e[-1], -1),
    }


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
        "mem.items()", "zip(old, new)",  # the per-slot memory arrays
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


# --- full check ----------------------------------------------------------------------------
def summary(r):
    """Scenario-independent numbers of a rollout: contact events, final error, gaps."""
    final = np.nan_to_num(r["error"][-1]).max(-1)
    return {
        "worlds_with_contact": r["contacts"].sum(axis=(0, 2, 3)) > 0,
        "final_error_max": final,
        "min_gap_robot": r["gap_robot"].min(axis=(0, 2)),
        "min_gap_obstacle": r["gap_obstacle"].min(axis=(0, 2)),
        "avoidance_fraction": (r["mode"] == 1).mean(axis=(0, 2)),
    }


def _value(text):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"True": True, "False": False}.get(text, text)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=20, help="worlds with seeds 0 .. seeds-1")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="ReferenceParams override, e.g. paper_strict=True (repeatable)")
    parser.add_argument("--scenarios", default="paper_diamond,paper_obstacles",
                        help="comma-separated; paper_* get their pass criteria, others a summary")
    args = parser.parse_args(argv)
    params = {k: _value(v) for k, v in (item.split("=", 1) for item in args.param)}
    seeds = np.arange(args.seeds)
    criteria = {"paper_diamond": diamond_criteria, "paper_obstacles": obstacles_criteria}
    for name in args.scenarios.split(","):
        print(f"{name}, seeds 0..{args.seeds - 1}{', ' + str(params) if params else ''}")
        for key, val in criteria.get(name, summary)(rollout(name, seeds, **params)).items():
            val = np.asarray(val)
            if val.dtype == bool:
                print(f"  {key:28s} {val.sum()}/{val.size}")
            else:
                print(f"  {key:28s} min {val.min():.4g}  median {np.median(val):.4g}  max {val.max():.4g}")


if __name__ == "__main__":
    sys.exit(main())
