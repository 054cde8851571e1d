"""The SB3 VecEnv adapter: contract, masking of absent slots, real PPO training, reload."""

import numpy as np
import pytest

sb3 = pytest.importorskip("stable_baselines3")
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize  # noqa: E402

import formation_env  # noqa: E402
from formation_env.policies.sb3 import SB3Policy  # noqa: E402
from formation_env.envs.sb3_vec import FormationSB3VecEnv  # noqa: E402


def test_contract_shapes_auto_reset_and_terminal_observation():
    venv = FormationSB3VecEnv(scenario="random", num_worlds=8, seed=0, num_robots=3, num_obstacles=2, max_cycles=5)
    obs = venv.reset()
    assert obs.shape == (24, venv.observation_space.shape[0])
    for k in range(5):
        obs, rew, done, infos = venv.step(np.zeros((24, 2), np.float32))
        assert rew.shape == done.shape == (24,) and len(infos) == 24
    assert done.all() and all("terminal_observation" in i and i["TimeLimit.truncated"] for i in infos)
    assert all(i["active"] for i in infos)


def test_absent_slots_are_masked():
    venv = FormationSB3VecEnv(scenario="paper_diamond", num_worlds=2, seed=0)
    venv.reset()
    obs, rew, done, infos = venv.step(np.ones((8, 2), np.float32) * 0.5)
    absent = [i for i in range(8) if i % 4 == 3]  # robot_3 joins at 40 s
    assert all(done[i] and not infos[i]["active"] and rew[i] == 0.0 for i in absent)
    assert np.all(obs[absent] == 0)
    assert not any(done[i] for i in range(8) if i not in absent)


def test_absent_slots_do_not_train_the_policy():
    from formation_env.envs.sb3_vec import MaskAbsentSlots

    venv = FormationSB3VecEnv(scenario="paper_diamond", num_worlds=2, seed=0)  # robot_3 absent for 40 s
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu", verbose=0)
    mask = MaskAbsentSlots()
    seen = {}

    class Spy(MaskAbsentSlots.__base__):
        def _on_step(self):
            return True

        def _on_rollout_end(self):  # runs after the mask: what train() is about to use
            seen["adv"] = model.rollout_buffer.advantages.copy()
            seen["normalize"] = model.normalize_advantage

    model.learn(16 * 8, callback=[mask, Spy()])
    adv = seen["adv"]
    absent = np.zeros(adv.shape, bool)
    absent[:, 3::4] = True
    assert mask.absent_fraction == pytest.approx(0.25)
    assert np.all(adv[absent] == 0.0) and not seen["normalize"]
    assert abs(adv[~absent].mean()) < 1e-6 and adv[~absent].std() == pytest.approx(1.0, abs=1e-3)
    assert model.normalize_advantage is True  # switched off for masked updates only, restored at the end


def test_ppo_trains_saves_and_acts_in_parallel_env(tmp_path):
    venv = VecNormalize(VecMonitor(FormationSB3VecEnv(scenario="random", num_worlds=4, seed=0, num_robots=3,
                                                      num_obstacles=2, max_cycles=50)), norm_reward=True)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=96, n_epochs=2, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=400)
    model.save(tmp_path / "model.zip")
    venv.save(str(tmp_path / "vecnormalize.pkl"))
    env = formation_env.parallel_env("random", num_robots=3, num_obstacles=2, max_cycles=30)
    policy = formation_env.policies.make_policy(f"sb3:{tmp_path / 'model.zip'}", env)
    assert isinstance(policy, SB3Policy) and policy.obs_rms is not None
    obs, _ = env.reset(seed=1)
    while env.agents:
        actions = policy.act(obs)
        assert all(env.action_space(a).contains(actions[a]) for a in env.agents)
        obs, *_ = env.step(actions)

