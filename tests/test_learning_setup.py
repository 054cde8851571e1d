"""The learning set-up of #22 with real components: mixtures of vector envs, staggered first
episodes, features through SB3 and back, BC/DAgger warm start and learning curves."""

import copy
import csv
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import formation_env  # noqa: E402
from formation_env.envs.sb3_vec import FormationSB3VecEnv  # noqa: E402
from formation_env.envs.vector import FormationVectorEnv  # noqa: E402
from formation_env.policies import make_policy  # noqa: E402
from formation_env.evaluation.harness import decision_period, evaluate  # noqa: E402
from formation_env.training.curves import learning_curve, main as curves_main  # noqa: E402
from formation_env.training.train import load_config, train  # noqa: E402


def _mixture(stagger, seed=5, cycles=(30, 50)):
    venvs = [FormationVectorEnv(num_worlds=3, num_robots=n, num_obstacles=m, max_cycles=c)
             for (n, m), c in zip(((3, 0), (5, 4)), cycles)]
    env = FormationSB3VecEnv(venvs, features=True, stagger=stagger)
    env.seed(seed)
    return env


def _run(env, steps, seed=0):
    rng = np.random.default_rng(seed)
    first, out = env.reset(), []
    for _ in range(steps):
        env.step_async(rng.uniform(-1, 1, (env.num_envs, 2)))
        out.append(env.step_wait())
    return first, out


def test_mixture_serves_every_env_in_features_and_replays_a_seed():
    env = _mixture(stagger=False)
    assert env.num_envs == 3 * 3 + 3 * 5 and env.observation_space.shape == (78,)
    first, steps = _run(env, 40)
    assert first.shape == (24, 78) and np.abs(first).max() <= 1.0
    # the 30-cycle worlds (the first 9 sub-envs) end together at step 30, the 50-cycle ones later
    done_at = [k for k, (_, _, d, _) in enumerate(steps) if d[:9].all()]
    assert done_at == [29] and not steps[29][2][9:].any()
    again_first, again = _run(_mixture(stagger=False), 40)
    np.testing.assert_array_equal(first, again_first)
    for (o1, r1, d1, _), (o2, r2, d2, _) in zip(steps, again):
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)


def test_stagger_cuts_first_episodes_at_seeded_steps_as_truncations():
    env = _mixture(stagger=True, cycles=(30, 30))
    _, steps = _run(env, 90)
    world_of = np.concatenate([np.repeat(np.arange(3), 3), 3 + np.repeat(np.arange(3), 5)])
    ends = {w: [k + 1 for k, (_, _, d, _) in enumerate(steps) if d[world_of == w].all()] for w in range(6)}
    firsts = [e[0] for e in ends.values()]
    assert len(set(firsts)) > 1 and all(1 <= f <= 30 for f in firsts)  # out of phase
    for w, e in ends.items():  # after the cut, full 30-step episodes
        assert np.diff(e).tolist() == [30] * (len(e) - 1), (w, e)
    k = firsts[0] - 1
    info = steps[k][3][0]
    assert info["TimeLimit.truncated"] and info["terminal_observation"].shape == (78,)
    again = _mixture(stagger=True, cycles=(30, 30))
    _, steps2 = _run(again, 90)
    assert all(np.array_equal(a[2], b[2]) for a, b in zip(steps, steps2))  # same seed, same cuts


def test_mixture_of_unequal_observations_is_refused():
    venvs = [FormationVectorEnv(num_worlds=1, num_robots=3), FormationVectorEnv(num_worlds=1, num_robots=3, observed_robots=2)]
    with pytest.raises(ValueError, match="one observation size"):
        FormationSB3VecEnv(venvs)


def _scratch_tiny(tmp_path, **imitate):
    cfg = copy.deepcopy(load_config("baselines/configs/ppo_scratch.toml"))
    cfg["env"].update(num_worlds=1, max_cycles=40)
    cfg["env"]["mix"] = cfg["env"]["mix"][:2] + cfg["env"]["mix"][-1:]  # 3 and 4 robots, breakdown
    cfg["algo"].update(n_steps=16, batch_size=64, n_epochs=1)
    cfg["train"].update(timesteps=300, torch_threads=1)
    cfg["eval"].update(suite="paper", episodes=1, every=10_000)
    if imitate:
        cfg["imitate"] = imitate
        cfg["env"]["action_repeat"] = 1
        del cfg["algo"]["gamma"]  # horizon_s sets it again for the new decision period
    return cfg


def test_scratch_config_trains_and_its_checkpoint_acts_on_features(tmp_path):
    cfg = _scratch_tiny(tmp_path)
    meta = train(cfg, tmp_path / "run", progress=False)
    assert meta["timesteps"] >= 300
    assert len(json.loads((tmp_path / "run" / "config.json").read_text())["config"]["env"]["mix"]) == 3
    env = formation_env.parallel_env("paper_diamond")
    name = f"sb3:{tmp_path / 'run' / 'model.zip'}"
    policy = make_policy(name, env)
    assert policy.features and policy.obs_rms is None  # fixed scales: no running statistics
    # scored at its own decision period (4 engine steps) in any run, beside every-step policies
    assert decision_period(name) == decision_period(name, 4) == 4 and decision_period("reference") == 1
    with pytest.raises(ValueError, match=r"acts at action_repeat 4 \(its config.json\): it is scored at that period, not at action_repeat 2"):
        decision_period(name, 2)
    rows, _ = evaluate([name, "go_to_target"], suite="paper", episodes=1, progress=False)
    assert len(rows) == 4
    obs, _ = env.reset(seed=1)
    for _ in range(5):
        actions = policy.act(obs)
        assert all(env.action_space(a).contains(actions[a]) for a in env.agents)
        obs, *_ = env.step(actions)


def test_a_checkpoint_of_feature_set_2_is_fed_that_set(tmp_path):
    cfg = _scratch_tiny(tmp_path)
    cfg["env"]["features"] = 2
    cfg["train"]["timesteps"] = 1
    del cfg["eval"]
    train(cfg, tmp_path / "run", progress=False)
    env = formation_env.parallel_env("paper_obstacles")
    policy = make_policy(f"sb3:{tmp_path / 'run' / 'model.zip'}", env)
    assert policy.features == 2 and policy.model.observation_space.shape == (82,)
    obs, _ = env.reset(seed=0)
    assert all(env.action_space(a).contains(act) for a, act in policy.act(obs).items())
    with pytest.raises(ValueError, match=r"\[env\] features must be true, false, 1 or 2"):
        load_config({**cfg, "env": {**cfg["env"], "features": 3}})


def test_imitation_warm_start_moves_the_actor_to_the_teacher(tmp_path):
    cfg = _scratch_tiny(tmp_path, rounds=2, decisions=30, epochs=20, log_std=-2.0)
    cfg["train"]["timesteps"] = 0
    meta = train(cfg, tmp_path / "bc", progress=False)
    stats = meta["imitation"]
    assert [s["round"] for s in stats] == [0, 1] and stats[1]["samples"] > stats[0]["samples"] > 0
    rows = list(csv.DictReader((tmp_path / "bc" / "eval.csv").open()))
    assert [int(r["timesteps"]) for r in rows] == [0]  # the warm-started actor's score, once
    # On fresh states of a paper scenario, the clone is nearer the teacher than an untrained actor.
    env = formation_env.parallel_env("paper_obstacles")
    student, teacher = make_policy(f"sb3:{tmp_path / 'bc' / 'model.zip'}", env), make_policy("reference", env)
    plain = _scratch_tiny(tmp_path)
    plain["train"]["timesteps"] = 1
    del plain["eval"]
    train(plain, tmp_path / "raw", progress=False)  # one rollout: next to untrained
    raw = make_policy(f"sb3:{tmp_path / 'raw' / 'model.zip'}", env)
    obs, _ = env.reset(seed=3)
    teacher.reset(3)
    err_student, err_raw = [], []
    for _ in range(60):
        target = teacher.act(obs)
        s, r = student.act(obs), raw.act(obs)
        err_student += [np.square(s[a] - target[a]).mean() for a in target]
        err_raw += [np.square(r[a] - target[a]).mean() for a in target]
        obs, *_ = env.step(target)
    assert np.mean(err_student) < 0.5 * np.mean(err_raw)


def test_critic_warmup_leaves_the_cloned_actor_untouched(tmp_path):
    """Two PPO updates with critic_warmup = 2 change the value net only; the actor is the clone."""
    import torch
    from stable_baselines3 import PPO

    clone, tuned = (_scratch_tiny(tmp_path, rounds=1, decisions=10, epochs=2, critic_warmup=2) for _ in range(2))
    clone["train"]["timesteps"] = 0
    tuned["train"]["timesteps"] = 2 * 16 * 11  # two rollouts of 16 steps x 11 robot slots
    for cfg in (clone, tuned):
        del cfg["eval"]
    train(clone, tmp_path / "clone", progress=False)
    train(tuned, tmp_path / "tuned", progress=False)
    a, b = (PPO.load(tmp_path / d / "model.zip").policy for d in ("clone", "tuned"))
    assert PPO.load(tmp_path / "tuned" / "model.zip").num_timesteps == 352
    for part in ("mlp_extractor.policy_net", "action_net", "log_std"):
        for (name, p), q in zip(a.get_submodule(part).named_parameters() if part != "log_std" else [("", a.log_std)],
                                b.get_submodule(part).parameters() if part != "log_std" else [b.log_std]):
            assert torch.equal(p, q), (part, name)
    assert not torch.equal(a.value_net.weight, b.value_net.weight)
    free = _scratch_tiny(tmp_path, rounds=1, decisions=10, epochs=2)  # no warm-up: the same updates move the actor
    free["train"]["timesteps"] = tuned["train"]["timesteps"]
    del free["eval"]
    train(free, tmp_path / "free", progress=False)
    assert not torch.equal(a.action_net.weight, PPO.load(tmp_path / "free" / "model.zip").policy.action_net.weight)


def test_init_continues_a_checkpoint_with_its_own_exploration(tmp_path):
    """[init] starts a run from a checkpoint's weights: with critic_warmup = 1 the first update
    leaves the actor as loaded (log_std set to [init]'s), only the value net learns."""
    import torch
    from stable_baselines3 import PPO

    base = _scratch_tiny(tmp_path)
    base["train"]["timesteps"] = 1
    del base["eval"]
    train(base, tmp_path / "base", progress=False)
    tuned = _scratch_tiny(tmp_path)
    tuned["eval"]["every"] = 10 ** 9
    tuned["init"] = {"model": str(tmp_path / "base" / "model.zip"), "log_std": -3.0, "critic_warmup": 1}
    tuned["train"].update(timesteps=16 * 11, seed=7)  # one rollout of 16 steps x 11 robot slots
    train(tuned, tmp_path / "tuned", progress=False)
    a, b = (PPO.load(tmp_path / d / "model.zip").policy for d in ("base", "tuned"))
    for p, q in zip([*a.mlp_extractor.policy_net.parameters(), *a.action_net.parameters()],
                    [*b.mlp_extractor.policy_net.parameters(), *b.action_net.parameters()]):
        assert torch.equal(p, q)
    assert torch.equal(b.log_std, torch.full((2,), -3.0)) and not torch.equal(a.value_net.weight, b.value_net.weight)
    rows = list(csv.DictReader((tmp_path / "tuned" / "eval.csv").open()))
    assert int(rows[0]["timesteps"]) == 0  # the loaded policy's score opens the curve
    wide = {**tuned, "env": {**tuned["env"], "features": 2}}  # set 1 -> set 2: the new inputs start at zero weight
    train(wide, tmp_path / "wide", progress=False)
    c = PPO.load(tmp_path / "wide" / "model.zip").policy
    first = c.mlp_extractor.policy_net[0].weight
    assert first.shape[1] == 82 and torch.equal(first[:, :78], a.mlp_extractor.policy_net[0].weight) and not first[:, 78:].any()
    back = {**tuned, "init": {**tuned["init"], "model": str(tmp_path / "wide" / "model.zip")}}
    with pytest.raises(ValueError, match=r"reads observations of shape \(82,\) \(feature set 2\), this run's are \(78,\) \(feature set 1\)"):
        train(back, tmp_path / "back", progress=False)
    other = {**tuned, "algo": {**tuned["algo"], "net_arch": [32]}}
    with pytest.raises(ValueError, match="another network than"):
        train(other, tmp_path / "other", progress=False)
    with pytest.raises(ValueError, match=r"unknown \[init\] key\(s\) \['log_sd'\]"):
        load_config({**tuned, "init": {"model": tuned["init"]["model"], "log_sd": -3}})
    with pytest.raises(ValueError, match="model must be a model.zip file, got 'nowhere.zip'"):
        load_config({**tuned, "init": {"model": "nowhere.zip"}})
    with pytest.raises(ValueError, match="not with SAC"):
        load_config({**tuned, "algo": {**tuned["algo"], "name": "SAC"}})


def test_bad_imitation_tables_are_named(tmp_path):
    cfg = _scratch_tiny(tmp_path)
    with pytest.raises(ValueError, match=r"unknown \[imitate\] key\(s\) \['round'\]"):
        load_config({**cfg, "imitate": {"round": 2}})
    with pytest.raises(ValueError, match="decisions must be an integer >= 1, got 0"):
        load_config({**cfg, "imitate": {"decisions": 0}})
    with pytest.raises(ValueError, match=r"not with SAC"):
        load_config({**cfg, "algo": {**cfg["algo"], "name": "SAC"}, "imitate": {}})


def test_learning_curve_averages_seeds_with_a_ci(tmp_path):
    for k, scores in enumerate(([10, 20, 30], [12, 22, 34], [8, 18])):
        run = tmp_path / f"seed{k}"
        run.mkdir()
        lines = ["timesteps,wall_s,score"] + [f"{1000 * (j + 1)},{60.0 * (j + 1) + k},{s}" for j, s in enumerate(scores)]
        (run / "eval.csv").write_text("\n".join(lines) + "\n")
    rows = learning_curve([tmp_path / f"seed{k}" for k in range(3)])
    assert [r["timesteps"] for r in rows] == [1000, 2000]  # the third point only two runs reached
    assert rows[0]["score_mean"] == pytest.approx(10.0) and rows[0]["score_ci95"] > 0
    assert rows[1]["wall_s_mean"] == pytest.approx(121.0)
    assert curves_main([*(str(tmp_path / f"seed{k}") for k in range(3)), "--out", str(tmp_path / "c"), "--reference", "78.6"]) == 0
    assert (tmp_path / "c" / "learning_curve.png").stat().st_size > 0
    assert list(csv.DictReader((tmp_path / "c" / "learning_curve.csv").open()))[1]["score_run2"] == "18.0"


def test_central_critic_rows_carry_the_world_state_the_actor_never_reads(tmp_path):
    import torch
    from stable_baselines3 import PPO

    venvs = [FormationVectorEnv(num_worlds=2, num_robots=n, num_obstacles=m, max_cycles=10) for n, m in ((3, 0), (4, 2))]
    env = FormationSB3VecEnv(venvs, features=True, central_critic=True)
    env.seed(0)
    rows = env.reset()
    assert env.local_size == 78 and rows.shape == (2 * 3 + 2 * 4, 78 + 7 * 4 + 5 * 4 + 6 + 6 * 2 + 1)
    padded = venvs[0].state()  # the 3-robot worlds' state, padded to 4 robots, 4 nodes, 2 obstacles
    np.testing.assert_array_equal(rows[:3, 78:], np.repeat(padded[:1], 3, 0))
    for _ in range(10):
        env.step_async(np.zeros((env.num_envs, 2), np.float32))
        rows, _, dones, infos = env.step_wait()
    assert dones.all() and rows[0, -1] == 0.0  # a new episode: progress 0 in the state
    assert infos[0]["terminal_observation"][-1] == 1.0  # the ended episode's own last state

    cfg = _scratch_tiny(tmp_path)
    cfg["env"]["central_critic"] = True
    cfg["train"]["timesteps"] = 1
    del cfg["eval"]
    train(cfg, tmp_path / "mappo", progress=False)
    model = PPO.load(tmp_path / "mappo" / "model.zip")
    x = np.random.default_rng(0).uniform(-1, 1, (5, model.observation_space.shape[0])).astype(np.float32)
    y = x.copy()
    y[:, 78:] = 0.0
    np.testing.assert_array_equal(model.predict(x, deterministic=True)[0], model.predict(y, deterministic=True)[0])
    assert not np.allclose(model.policy.predict_values(torch.as_tensor(x)).detach().numpy(),
                           model.policy.predict_values(torch.as_tensor(y)).detach().numpy())
    policy = make_policy(f"sb3:{tmp_path / 'mappo' / 'model.zip'}", formation_env.parallel_env("paper_diamond"))
    obs, _ = policy._env.reset(seed=0)
    assert set(policy.act(obs)) == set(obs)
    with pytest.raises(ValueError, match="central_critic is an actor-critic for PPO, not for SAC"):
        load_config({**cfg, "algo": {**cfg["algo"], "name": "SAC"}})
