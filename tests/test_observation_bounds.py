"""The observation space has finite bounds where a field has one, and every observation of every
bundled scenario lies within them."""

import dataclasses

import numpy as np
import pytest

import formation_env
from formation_env.scenarios import ObstacleSpec


def fields_by_kind(layout):
    """{name without its neighbour prefix: [indices]} of the observation vector."""
    out = {}
    for index, name, _, _ in layout.fields():
        base = name.split("_", 1)[1] if name.startswith(("obstacle", "robot")) else name
        out.setdefault(base, []).append(index)
    return out


def test_finite_bounds_where_a_field_has_them():
    env = formation_env.parallel_env("paper_obstacles")
    space, sc = env.observation_space("robot_0"), env.scenario
    idx = fields_by_kind(env.observation_layout)
    expect = {"mask": (0, 1), "has_node": (0, 1), "progress": (0, 1), "node_cos": (-1, 1), "node_sin": (-1, 1),
              "radius": (0, np.inf), "node_index": (-1, 2), "speed": (-sc.v_max, sc.v_max),
              "turn_rate": (-sc.omega_max, sc.omega_max), "vx": (-sc.v_max, sc.v_max), "node_vy": (-sc.v_max, sc.v_max),
              "x": (-np.inf, np.inf), "node_y": (-np.inf, np.inf)}
    for name, (low, high) in expect.items():
        np.testing.assert_array_equal(space.low[idx[name]], np.float32(low), err_msg=name)
        np.testing.assert_array_equal(space.high[idx[name]], np.float32(high), err_msg=name)
    assert np.isinf(space.high).sum() == len(idx["x"]) + len(idx["y"]) + len(idx["radius"]) + 2  # + node_x, node_y
    assert env.observation_space("robot_0") is space and formation_env.vector_env("paper_obstacles").single_observation_space == space


def moving_obstacles():
    sc = formation_env.get_scenario("paper_obstacles")
    fast = tuple(dataclasses.replace(o, vx=-0.3, vy=0.1) for o in sc.obstacles) + (ObstacleSpec(x=2.0, y=-1.0, radius=0.1, vy=0.05),)
    return dataclasses.replace(sc, obstacles=fast)


CASES = {**{name: (name, {}) for name in formation_env.scenario_names()},
         "reversing": ("paper_obstacles", {"allow_reverse": True}), "moving_obstacles": (moving_obstacles(), {})}


@pytest.mark.parametrize("scenario,overrides", CASES.values(), ids=CASES.keys())
def test_every_observation_lies_within_the_bounds(scenario, overrides):
    venv = formation_env.vector_env(scenario, num_worlds=3, seed=4, **overrides)
    low, high = venv.single_observation_space.low, venv.single_observation_space.high
    rng = np.random.default_rng(0)
    obs, info = venv.reset()
    seen = [obs]
    for k in range(venv.sim.max_cycles + 1):  # through the episode end and the auto-reset
        a = rng.uniform(-1, 1, (3, venv.num_slots, 2))
        a[rng.random(a.shape) < 0.3] = rng.choice([-1.0, 1.0])  # saturated: v = v_max exactly
        obs, _, _, _, info = venv.step(a.astype(np.float32))
        seen += [obs] + ([info["final_observation"]] if "final_observation" in info else [])
    seen = np.concatenate([o.reshape(-1, o.shape[-1]) for o in seen])
    out = (seen < low) | (seen > high)
    names = [name for _, name, _, _ in venv.observation_layout.fields()]
    assert not out.any(), f"fields out of bounds: {sorted({names[j] for j in np.flatnonzero(out.any(0))})}"
    assert seen[:, 0].min() < 0 if overrides else seen[:, 0].max() == np.float32(venv.scenario.v_max)


def test_parallel_env_observations_are_in_its_space():
    env = formation_env.parallel_env("swarm8", max_cycles=200)
    obs, _ = env.reset(seed=1)
    while env.agents:
        assert all(env.observation_space(a).contains(o) for a, o in obs.items())
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
