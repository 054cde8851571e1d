"""Every shipped controller acts on the observation alone (issue 24, item 6): scrambling the
simulator's truth that the observation does not carry leaves its actions unchanged, bit for bit,
so range limits, lidar-only set-ups and (later) noise reach every policy alike."""

import copy

import numpy as np
import pytest

from formation_env.envs.vector import FormationVectorEnv
from formation_env.policies import make_policy

TRUTH = ("pose", "velocity", "obstacle_pos", "obstacle_vel", "obstacle_radius")


def _scrambled(sim, rng):
    """Overwrite the world's state and the nodes with noise; returns a function that restores them."""
    saved = {name: getattr(sim.world, name).copy() for name in TRUTH}
    saved_nodes = (sim.node_pos.copy(), sim.node_vel.copy(), sim.target.copy())
    for name in TRUTH:
        arr = getattr(sim.world, name)
        arr[...] = rng.normal(size=arr.shape) * 5.0 + (0.2 if name == "obstacle_radius" else 0.0)
    sim.node_pos[...] = rng.normal(size=sim.node_pos.shape) * 5.0
    sim.target[...] = rng.normal(size=sim.target.shape)

    def restore():
        for name in TRUTH:
            getattr(sim.world, name)[...] = saved[name]
        sim.node_pos[...], sim.node_vel[...], sim.target[...] = saved_nodes

    return restore


@pytest.mark.parametrize("policy_name", ["reference", "reference_paper", "potential_field", "go_to_target"])
@pytest.mark.parametrize("scenario, overrides", [("paper_obstacles", {}), ("random", {"num_robots": 5, "num_obstacles": 8}),
                                                 ("random", {"num_robots": 4, "num_obstacles": 6, "sensing_range": 0.3})])
def test_actions_depend_on_the_observation_only(policy_name, scenario, overrides):
    env = FormationVectorEnv(scenario, num_worlds=2, seed=3, **overrides)
    policy = make_policy(policy_name, env)
    obs, _ = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(120):
        twin = copy.deepcopy(policy, memo={id(env): env})  # the same memory, the same env
        restore = _scrambled(env.sim, rng)
        blind = twin.act_batch(obs)
        restore()
        actions = policy.act_batch(obs)
        np.testing.assert_array_equal(blind, actions)
        obs, *_ = env.step(actions)
