"""The decision period (`action_repeat`): one env step = k engine steps of dt under the same actions."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import formation_env
from formation_env.evaluation import evaluate
from formation_env.evaluation.plots import CURVE_PERIOD
from formation_env.policies import make_policy
from formation_env.training.train import load_config, make_env, new_model

STILL = np.array([-1.0, 0.0], np.float32)  # v = 0, omega = 0 without allow_reverse


def _plain_period(env, actions, k):
    """k engine steps of the plain env under `actions` (a robot that joins meanwhile stands still),
    merged as one decision step: rewards and contact counts summed, terminations or-ed, the rest as
    last reported; also the engine steps run and whether the agent set changed before the last."""
    steps, changed = [], False
    for j in range(k):
        steps.append(env.step({a: actions.get(a, STILL) for a in env.agents}))
        changed |= j < k - 1 and bool(env.agents) and set(env.agents) != set(actions)
        if not env.agents:
            break
    obs, _, _, trunc, infos = ({a: v for out in steps for a, v in out[m].items()} for m in range(5))
    rew = {a: sum(out[1].get(a, 0.0) for out in steps) for a in obs}
    term = {a: any(out[2].get(a, False) for out in steps) for a in obs}
    counts = {a: [sum(out[4][a]["collisions"][c] for out in steps if a in out[4]) for c in ("robot", "obstacle", "wall")]
              for a in obs}
    return (obs, rew, term, trunc, infos), counts, len(steps), changed


@pytest.mark.parametrize("scenario, cycles", [("paper_diamond", 810), ("breakdown", 620)])
def test_repeat_equals_engine_steps_of_the_plain_env(scenario, cycles):
    """k = 7 with constant actions is 7 plain steps: poses, observations, summed rewards and contacts,
    through a robot joining (paper_diamond, 40 s = step 800) or leaving (breakdown, 30 s = step 600)
    and the truncation at `cycles`, both inside a period (none of them is a multiple of 7)."""
    k = 7
    plain = formation_env.parallel_env(scenario, max_cycles=cycles)
    held = formation_env.parallel_env(scenario, max_cycles=cycles, action_repeat=k)
    assert held.control_period == pytest.approx(k * held.dt)
    plain.reset(seed=4)
    held.reset(seed=4)
    rng, changes, engine_steps = np.random.default_rng(0), 0, 0
    while held.agents:
        assert plain.agents == held.agents
        actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in held.agents}
        (obs, rew, term, trunc, infos), counts, n, changed = _plain_period(plain, actions, k)
        h_obs, h_rew, h_term, h_trunc, h_infos = held.step(actions)
        engine_steps, changes = engine_steps + n, changes + changed
        assert sorted(h_obs) == sorted(obs)
        for a in obs:
            np.testing.assert_array_equal(h_obs[a], obs[a])
            assert (h_rew[a], h_term[a], h_trunc[a]) == (rew[a], term[a], trunc[a])
            assert [h_infos[a]["collisions"][c] for c in ("robot", "obstacle", "wall")] == counts[a]
            if a in held.agents:
                assert (h_infos[a]["pose"], h_infos[a]["t"]) == (infos[a]["pose"], infos[a]["t"])
    assert not plain.agents and engine_steps == cycles and n < k  # the episode ended on the same engine step
    assert changes == 1  # the join or leave fell inside a period


def test_robot_joins_inside_a_period():
    """paper_diamond's robot_3 joins at step 800, which k = 7 puts inside a period: it appears at the
    period's end (step 805) having stood still at its spawn pose."""
    env = formation_env.parallel_env("paper_diamond", action_repeat=7)
    env.reset(seed=0)
    steps = 0
    while "robot_3" not in env.agents:
        obs, *_, infos = env.step({a: np.array([0.2, 0.0], np.float32) for a in env.agents})
        steps += 7
    assert steps == 805 and infos["robot_3"]["t"] == pytest.approx(805 * env.dt)
    spawn = env.sim.spawn_pose[0, 3]
    np.testing.assert_allclose(infos["robot_3"]["pose"], spawn, atol=1e-12)


def test_action_repeat_1_is_the_default_bit_for_bit():
    """action_repeat=1 runs exactly the episodes of an env without the option (parallel and vector)."""
    episodes = []
    for kw in ({}, {"action_repeat": 1}):
        env = formation_env.parallel_env("paper_diamond", max_cycles=820, **kw)
        env.reset(seed=2)
        rng, trace = np.random.default_rng(1), []
        while env.agents:
            out = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
            trace.append(repr([{a: (v.tobytes() if isinstance(v, np.ndarray) else v) for a, v in d.items()} for d in out]))
        venv = formation_env.vector_env("random", num_worlds=2, seed=5, max_cycles=100, **kw)
        venv.reset()
        for _ in range(150):
            o, r, te, tr, info = venv.step(rng.uniform(-1, 1, (2, venv.num_slots, 2)))
            trace.append(b"".join(np.ascontiguousarray(x).tobytes() for x in (o, r, te, tr, info["done"])))
        episodes.append(trace)
    assert episodes[0] == episodes[1]


def test_vector_env_repeats_and_auto_resets_like_parallel_envs():
    """A 2-world vector env with k = 7 matches two parallel envs with k = 7 (seeds s, s + 1), through
    a truncation inside a period (810 engine steps) and the auto-reset into the next episode."""
    k, cycles, seed = 7, 810, 3
    venv = formation_env.vector_env("paper_diamond", num_worlds=2, seed=seed, max_cycles=cycles, action_repeat=k)
    envs = [formation_env.parallel_env("paper_diamond", max_cycles=cycles, action_repeat=k) for _ in range(2)]
    obs, _ = venv.reset()
    for w, env in enumerate(envs):
        env.reset(seed=seed + w)
    rng, ends = np.random.default_rng(0), 0
    for _ in range(cycles // k + 3):
        actions = rng.uniform(-1, 1, (2, venv.num_slots, 2)).astype(np.float32)
        obs, rew, term, trunc, info = venv.step(actions)
        for w, env in enumerate(envs):
            o, r, te, tr, _ = env.step({a: actions[w, env._slot[a]] for a in env.agents})
            final = info["final_observation"][w] if info["done"][w] else obs[w]
            for a, i in env._slot.items():
                if a in o:
                    np.testing.assert_array_equal(final[i], o[a])
                    assert rew[w, i] == np.float32(r[a]) and term[w, i] == te[a] and trunc[w, i] == tr[a]
            if not env.agents:
                first, _ = env.reset()
                ends += 1
                for a, i in env._slot.items():
                    if a in first:
                        np.testing.assert_array_equal(obs[w, i], first[a])
    assert ends == 2


def test_parallel_api_test_with_action_repeat():
    parallel_api_test(formation_env.parallel_env("paper_diamond", max_cycles=300, action_repeat=3), num_cycles=120)


@pytest.mark.parametrize("bad", [0, -2, 2.5, True, "3", None])
def test_bad_action_repeat_is_named(bad):
    for make in (formation_env.parallel_env, formation_env.env, formation_env.vector_env):
        with pytest.raises(ValueError, match=f"action_repeat must be an integer >= 1.*got {bad!r}"):
            make("paper_diamond", action_repeat=bad)
    with pytest.raises(ValueError, match="action_repeat"):
        evaluate(["reference"], "paper", episodes=1, action_repeat=bad)


def test_reference_sees_the_decision_period():
    env = formation_env.parallel_env("paper_obstacles", action_repeat=2)
    assert make_policy("reference", env).params.dt == pytest.approx(2 * env.dt)


def test_harness_scores_the_reference_with_action_repeat_2():
    """The paper suite with --action-repeat 2: the reference stays contact-free and converges on
    paper_obstacles, and the metrics still sample every engine step (the e(t) curve is as long as
    with every step decided)."""
    rows, _ = evaluate(["reference"], "paper", episodes=1, seed=0, action_repeat=2, progress=False)
    by = {r["scenario"]: r for r in rows}
    ob = by["paper_obstacles"]
    assert ob["collision_free"] and ob["converge_time"] is not None and ob["success"]
    env = formation_env.parallel_env("paper_obstacles")
    assert ob["duration"] == pytest.approx(env.max_cycles * env.dt)
    assert len(ob["error_curve"]) == len(range(0, env.max_cycles + 1, int(round(CURVE_PERIOD / env.dt))))


def test_training_config_gamma_per_decision():
    """[algo] horizon_s sets gamma = exp(-dt * action_repeat / horizon_s); gamma alone is kept."""
    base = {"env": {"scenario": "random", "action_repeat": 5}, "algo": {"name": "PPO", "horizon_s": 10.0}, "train": {}}
    assert load_config(base)["algo"]["gamma"] == pytest.approx(np.exp(-0.05 * 5 / 10.0))
    kept = {**base, "algo": {"name": "PPO", "gamma": 0.99}}
    assert load_config(kept)["algo"] == {"name": "PPO", "gamma": 0.99}
    with pytest.raises(ValueError, match="both gamma and horizon_s"):
        load_config({**base, "algo": {"name": "PPO", "gamma": 0.9, "horizon_s": 3.0}})
    with pytest.raises(ValueError, match="horizon_s must be a number > 0 s, got -1"):
        load_config({**base, "algo": {"name": "PPO", "horizon_s": -1}})
    with pytest.raises(ValueError, match=r"\[env\] action_repeat must be an integer >= 1.*got 0"):
        load_config({**base, "env": {"scenario": "random", "action_repeat": 0}})


def test_training_config_anneals_the_learning_rate():
    """[algo] learning_rate_final: SB3 gets a schedule from learning_rate at the start of the
    budget to learning_rate_final at its end; bad values are named."""
    base = {"env": {"scenario": "random"}, "algo": {"name": "PPO", "learning_rate": 3e-4, "learning_rate_final": 0.0},
            "train": {}}
    rate = new_model(load_config(base)["algo"], make_env({"scenario": "random", "num_worlds": 1}, 0), 0).lr_schedule
    assert rate(1.0) == pytest.approx(3e-4) and rate(0.5) == pytest.approx(1.5e-4) and rate(0.0) == 0.0
    with pytest.raises(ValueError, match="learning_rate_final must be a number >= 0.*got -1"):
        load_config({**base, "algo": {"name": "PPO", "learning_rate_final": -1}})


def test_a_checkpoint_deployed_at_another_period_is_scored_there(tmp_path):
    """config.json's "deploy" table sets the period a checkpoint acts at, over its training's."""
    import json

    from formation_env.evaluation.harness import decision_period

    meta = {"config": {"env": {"action_repeat": 4}}}
    for name, extra, scored in (("trained", {}, 4), ("every_dt", {"deploy": {"action_repeat": 1}}, 1),
                                ("every_2", {"deploy": {"action_repeat": 2}}, 2)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "config.json").write_text(json.dumps({**meta, **extra}))
        assert decision_period(f"sb3:{tmp_path / name / 'model.zip'}") == scored
    with pytest.raises(ValueError, match=r"acts at action_repeat 2 \(its config.json\): it is scored at that period, not at action_repeat 4"):
        decision_period(f"sb3:{tmp_path / 'every_2' / 'model.zip'}", 4)
