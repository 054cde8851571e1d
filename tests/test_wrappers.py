"""The SuperSuit tutorial route through `formation_env.wrappers.black_death_v3`: past several
episode ends, with robots that join and leave, and SB3's PPO training on it."""

import dataclasses

import numpy as np
import pytest

ss = pytest.importorskip("supersuit")
from pettingzoo.test import parallel_api_test  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402

import formation_env  # noqa: E402
from formation_env.wrappers import _BlackDeath, _ends_on_truncation, black_death_v3  # noqa: E402


def with_robot(name, index, **fields):
    """Scenario `name` with robots[index] changed (joins_at, leaves_at s)."""
    sc = formation_env.get_scenario(name)
    robots = list(sc.robots)
    robots[index] = dataclasses.replace(robots[index], **fields)
    return dataclasses.replace(sc, robots=tuple(robots))


def markov(scenario, max_cycles):
    env = formation_env.parallel_env(scenario, max_cycles=max_cycles)
    return ss.pettingzoo_env_to_vec_env_v1(black_death_v3(env))


def test_supersuit_3_11_misses_the_truncation_and_ours_does_not():
    if ss.__version__ == "3.11.0":
        assert not _ends_on_truncation(ss.black_death_v3)
    assert _ends_on_truncation(_BlackDeath)


def test_vec_env_runs_past_episode_ends_with_a_robot_not_yet_joined():
    venv = markov("paper_diamond", 10)  # robot_3 joins at 40 s: never, in these episodes
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (4, 60) and not obs[3].any() and obs[:3, 2].all()  # radius of the present ones
    ends = 0
    for k in range(35):
        obs, rew, term, trunc, infos = venv.step(np.full((4, 2), 0.5, np.float32))
        assert not obs[3].any() and rew[3] == 0.0
        if trunc.any():
            assert trunc.all() and (k + 1) % 10 == 0 and "terminal_observation" in infos[0]
            ends += 1
    assert ends == 3


def present(venv, slot, steps):
    """Whether robot `slot`'s observation is non-zero after each of `steps` steps, as "0"/"1"."""
    out = ""
    for _ in range(steps):
        obs, rew, *_ = venv.step(np.full((4, 2), 0.5, np.float32))
        out += "1" if obs[slot].any() else "0"
        assert obs[slot].any() or rew[slot] == 0.0
    return out


def test_a_robot_that_joins_then_one_that_leaves():
    # 30-step episodes; the step that ends one returns the next episode's first observation
    venv = markov(with_robot("paper_diamond", 3, joins_at=0.5), 30)  # joins at step 10 (t = 0.5 s)
    venv.reset(seed=1)
    assert present(venv, 3, 60) == ("0" * 9 + "1" * 20 + "0") * 2
    venv = markov(with_robot("breakdown", 1, leaves_at=0.5), 30)  # reported once more at step 10
    venv.reset(seed=0)
    assert present(venv, 1, 60) == ("1" * 10 + "0" * 19 + "1") * 2


def test_wrapped_env_passes_pettingzoo_parallel_api_test():
    parallel_api_test(black_death_v3(formation_env.parallel_env(with_robot("breakdown", 1, leaves_at=1.0), max_cycles=60)),
                      num_cycles=100)
    parallel_api_test(black_death_v3(formation_env.parallel_env(with_robot("paper_diamond", 3, joins_at=1.0), max_cycles=60)),
                      num_cycles=100)


class EpisodeEnds(BaseCallback):
    """Counts the steps where a sub-environment's episode ended."""

    def _on_training_start(self):
        self.ends = np.zeros(self.training_env.num_envs, int)

    def _on_step(self):
        self.ends += self.locals["dones"]
        return True


@pytest.mark.parametrize("name", ["paper_obstacles", "paper_diamond"])
def test_sb3_ppo_trains_through_the_supersuit_route(name):
    env = formation_env.parallel_env(name, max_cycles=20)
    env.reset(seed=0)  # SuperSuit's ConcatVecEnv has no seed(): seed the env itself, before wrapping
    venv = ss.pettingzoo_env_to_vec_env_v1(black_death_v3(env))
    venv = ss.concat_vec_envs_v1(venv, 2, num_cpus=0, base_class="stable_baselines3")
    ends = EpisodeEnds()
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, device="cpu", verbose=0)
    model.learn(total_timesteps=venv.num_envs * 128, callback=ends)
    assert model.num_timesteps >= venv.num_envs * 128
    assert np.all(ends.ends == 6)  # every robot slot of both copies, at steps 20, 40, ..., 120
