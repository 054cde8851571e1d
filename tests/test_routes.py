"""The versioned module `formation_v0` under PettingZoo's module tests, and the vector env as a
gymnasium.vector.VectorEnv under Gymnasium's own vector wrappers."""

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers.vector import ClipAction
from pettingzoo.test import api_test, max_cycles_test

import formation_env
from formation_env import formation_v0


def test_formation_v0_is_a_pettingzoo_environment_module():
    max_cycles_test(formation_v0)
    assert formation_v0.raw_env is formation_env.FormationParallelEnv
    assert formation_env.parallel_env is formation_v0.parallel_env and formation_env.env is formation_v0.env
    assert formation_v0.parallel_env().metadata["name"] == formation_v0.__name__.rsplit(".", 1)[1]
    api_test(formation_v0.env("paper_obstacles", max_cycles=30), num_cycles=30)


def gym_vector(**kw):
    return formation_env.GymnasiumVectorEnv(scenario="paper_diamond", num_worlds=3, seed=2, max_cycles=25, **kw)


def test_gymnasium_vector_env_attributes():
    envs = gym_vector()
    assert isinstance(envs, gymnasium.vector.VectorEnv) and envs.num_envs == 3
    robot = envs.venv.single_observation_space
    assert envs.single_observation_space.shape == (4, robot.shape[0]) and envs.single_action_space.shape == (4, 2)
    assert envs.observation_space.shape == (3, 4, robot.shape[0]) and envs.action_space.shape == (3, 4, 2)
    np.testing.assert_array_equal(envs.single_observation_space.low[2], robot.low)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP and envs.render_mode is None
    obs, info = envs.reset(seed=2)
    assert envs.observation_space.contains(obs) and info["active"].shape == (3, 4)
    for _ in range(25):
        obs, rew, term, trunc, info = envs.step(envs.action_space.sample())
        assert envs.observation_space.contains(obs) and rew.shape == term.shape == trunc.shape == (3, 4)
    assert info["done"].all() and trunc[:, :3].all() and "final_observation" in info  # auto-reset in that step
    assert envs.state().shape[0] == 3 and envs.unwrapped is envs
    with pytest.raises(ValueError, match="reset options"):
        envs.reset(options={"reset_mask": np.ones(3, bool)})


def test_gymnasium_clip_action_wrapper_applies():
    def run(envs, scale):
        envs.reset(seed=2)
        rng, out = np.random.default_rng(0), []
        for _ in range(30):  # through an auto-reset
            obs, rew, *_, info = envs.step(scale * rng.uniform(-1, 1, (3, 4, 2)).astype(np.float32))
            out += [obs.tobytes(), rew.tobytes()]
        return out

    with pytest.raises(ValueError, match=r"actions\[0, 0\] must lie in \[-1, 1\]"):
        run(gym_vector(action_bounds="error"), 3.0)
    clipped = run(ClipAction(gym_vector(action_bounds="error")), 3.0)
    assert clipped == run(gym_vector(), 3.0)  # ClipAction does what the env's own "clip" does
    assert clipped != run(gym_vector(), 1.0)

