"""Residual actions and the training command: real SB3 runs of a few hundred steps."""

import copy
import csv
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import formation_env  # noqa: E402
from formation_env.cli import main as cli  # noqa: E402
from formation_env.policies import make_policy  # noqa: E402
from formation_env.envs.residual import ResidualVectorEnv  # noqa: E402
from formation_env.training.train import load_config, train  # noqa: E402
from formation_env.envs.vector import FormationVectorEnv  # noqa: E402

SMALL = dict(scenario="random", num_worlds=2, num_robots=3, num_obstacles=1, max_cycles=40)


def test_zero_residual_is_the_base_policy_across_auto_resets():
    plain = FormationVectorEnv(seed=3, **SMALL)
    residual = ResidualVectorEnv(FormationVectorEnv(seed=3, **SMALL), base="go_to_target")
    base = make_policy("go_to_target", plain)
    o1, _ = plain.reset()
    o2, _ = residual.reset()
    assert o2.shape == o1.shape[:2] + (o1.shape[2] + 2,)
    resets = 0
    for _ in range(100):  # 40-step episodes: two auto-resets
        o1, r1, _, _, i1 = plain.step(base.act_batch(o1))
        o2, r2, _, _, i2 = residual.step(np.zeros(o1.shape[:2] + (2,), np.float32))
        np.testing.assert_array_equal(o2[..., :-2], o1)
        np.testing.assert_array_equal(r2, r1)
        if "final_observation" in i2:
            resets += 1
            np.testing.assert_array_equal(i2["final_observation"][..., :-2], i1["final_observation"])
    assert resets == 2


def test_residual_rejects_bad_actions():
    env = ResidualVectorEnv(FormationVectorEnv(seed=0, **SMALL))
    env.reset()
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full((2, 3, 2), np.nan, np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 2), np.float32))
    with pytest.raises(ValueError, match="scale"):
        ResidualVectorEnv(FormationVectorEnv(seed=0, **SMALL), scale=0.0)


def _tiny(cfg, timesteps):
    cfg = copy.deepcopy(cfg)
    cfg["env"].update(num_worlds=2, num_robots=3, num_obstacles=1, max_cycles=40)
    cfg["train"].update(timesteps=timesteps, torch_threads=1, curriculum_obstacles=[0, 1])
    return cfg


def test_train_command_evaluates_checkpoints_resumes_and_ships_a_policy(tmp_path):
    cfg = _tiny(load_config("baselines/configs/ppo_residual_apf4.toml"), 400)
    cfg["algo"].update(n_steps=32, batch_size=64, n_epochs=1)
    cfg["eval"].update(suite="paper", episodes=1, every=200)
    out = tmp_path / "run"
    meta = train(cfg, out, progress=False)
    for name in ("model.zip", "vecnormalize.pkl", "config.json", "progress.csv", "eval.csv", "training_curve.png"):
        assert (out / name).exists(), name
    assert list(out.glob("events.out.tfevents.*")), "TensorBoard event file (the rl extra installs tensorboard)"
    assert meta["env_steps_per_second"] > 0 and json.loads((out / "config.json").read_text())["config"]["residual"]
    rows = list(csv.DictReader((out / "eval.csv").open()))
    assert len(rows) >= 2 and all(0.0 <= float(r["score"]) <= 100.0 for r in rows)
    assert [int(r["timesteps"]) for r in rows] == sorted(int(r["timesteps"]) for r in rows)

    # The snapshot taken for an evaluation is itself a loadable policy; the best one is kept.
    snap = out / "checkpoints" / f"eval_{rows[0]['timesteps']}" / "model.zip"
    assert snap.exists()
    best = max(rows, key=lambda r: float(r["score"]))
    kept = out / "checkpoints" / f"eval_{best['timesteps']}" / "model.zip"
    assert (out / "best" / "model.zip").read_bytes() == kept.read_bytes()
    assert (out / "best" / "vecnormalize.pkl").exists() and (out / "best" / "config.json").exists()

    from stable_baselines3 import PPO

    before = PPO.load(out / "model.zip").num_timesteps
    assert before < 1000
    train(cfg, out, timesteps=1000, resume=True, progress=False)  # towards a larger total budget
    assert PPO.load(out / "model.zip").num_timesteps >= 1000
    steps = [int(r["timesteps"]) for r in csv.DictReader((out / "eval.csv").open())]
    assert steps[:len(rows)] == [int(r["timesteps"]) for r in rows]  # the curve is extended, not restarted
    assert len(steps) > len(rows) and steps == sorted(steps)

    env = formation_env.parallel_env("random", num_robots=3, num_obstacles=1, max_cycles=30)
    policy = make_policy(f"sb3:{out / 'model.zip'}", env)
    assert policy.base is not None and policy.scale == cfg["residual"]["scale"]
    obs, _ = env.reset(seed=1)
    while env.agents:
        actions = policy.act(obs)
        assert all(env.action_space(a).contains(actions[a]) for a in env.agents)
        obs, *_ = env.step(actions)


def test_sac_config_trains_through_the_cli(tmp_path):
    cfg = _tiny(load_config("baselines/configs/sac_residual4.toml"), 300)
    cfg["algo"].update(learning_starts=100, batch_size=32, buffer_size=1000)
    del cfg["eval"]
    config = tmp_path / "sac.json"
    config.write_text(json.dumps(cfg))
    assert cli(["train", "--config", str(config), "--out", str(tmp_path / "sac")]) == 0
    meta = json.loads((tmp_path / "sac" / "config.json").read_text())
    assert meta["algorithm"] == "SAC" and meta["command"].startswith("formation-env train --config")
    env = formation_env.parallel_env("random", num_robots=3, num_obstacles=1, max_cycles=10)
    policy = make_policy(f"sb3:{tmp_path / 'sac' / 'model.zip'}", env)
    obs, _ = env.reset(seed=0)
    actions = policy.act(obs)
    assert all(env.action_space(a).contains(actions[a]) for a in env.agents)


def test_unknown_algorithm_is_named(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[env]\n[algo]\nname = "DQN"\n[train]\ntimesteps = 10\n')
    with pytest.raises(ValueError, match="DQN"):
        load_config(bad)
    with pytest.raises(FileNotFoundError, match="nowhere.toml"):
        load_config(tmp_path / "nowhere.toml")


def _rollouts_of_384(tmp_path, timesteps):
    """A PPO config file whose rollout is 64 steps x 2 worlds x 3 robots = 384 robot transitions."""
    cfg = _tiny(load_config("baselines/configs/ppo_residual_apf4.toml"), timesteps)
    cfg["algo"].update(n_steps=64, batch_size=64, n_epochs=1)
    del cfg["eval"]
    config = tmp_path / "ppo.json"
    config.write_text(json.dumps(cfg))
    return config


def test_train_rounds_timesteps_to_whole_rollouts_says_so_and_checkpoints_a_handful(tmp_path, capsys):
    """One rollout is 64 steps x 6 robot slots = 384 transitions: --timesteps 500 trains 768 (two
    curriculum stages of one rollout) and says so before and after; 1536 is trained exactly."""
    from stable_baselines3 import PPO

    config = _rollouts_of_384(tmp_path, 10_000)
    for asked, trained in ((500, 768), (1536, 1536)):
        out = tmp_path / f"run{asked}"
        assert cli(["train", "--config", str(config), "--out", str(out), "--timesteps", str(asked)]) == 0
        captured = capsys.readouterr()
        assert PPO.load(out / "model.zip").num_timesteps == trained
        meta = json.loads((out / "config.json").read_text())
        assert (meta["timesteps"], meta["timesteps_requested"], meta["rollout_transitions"]) == (trained, asked, 384)
        assert captured.err.startswith(f"training {trained:,} robot transitions in {trained // 384} rollouts of 384")
        assert ("rounded up to whole rollouts" in captured.err) == (asked != trained)
        assert "\r" not in captured.err  # no progress bar when stderr is not a terminal
        assert f"after {trained:,} robot transitions" in captured.out
        snapshots = sorted((out / "checkpoints").iterdir())
        assert 1 <= len(snapshots) <= 5, snapshots
        for snap in snapshots:  # each a policy: sb3:OUT/checkpoints/step_N/model.zip
            assert {p.name for p in snap.iterdir()} == {"model.zip", "vecnormalize.pkl", "config.json"}
            assert 0 < PPO.load(snap / "model.zip").num_timesteps <= trained


def test_checkpoint_every_sets_the_snapshot_period(tmp_path, capsys):
    config = _rollouts_of_384(tmp_path, 1536)
    assert cli(["train", "--config", str(config), "--out", str(tmp_path / "run"), "--checkpoint-every", "384"]) == 0
    steps = sorted(int(p.name.split("_")[1]) for p in (tmp_path / "run" / "checkpoints").iterdir())
    assert steps == [384, 768, 1152]  # at each rollout start: the model has learnt from all before it
