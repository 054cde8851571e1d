"""PettingZoo's own conformance suite on every bundled scenario."""

import sys

import numpy as np
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
    state_test,
)

import formation_env

SCENARIOS = formation_env.scenario_names()
SHORT = {"max_cycles": 120}


@pytest.mark.parametrize("name", SCENARIOS)
def test_parallel_api(name):
    parallel_api_test(formation_env.parallel_env(name, **SHORT), num_cycles=120)


@pytest.mark.parametrize("name", SCENARIOS)
def test_aec_api(name):
    api_test(formation_env.env(name, **SHORT), num_cycles=120)


@pytest.mark.parametrize("name", SCENARIOS)
def test_seeding(name):
    parallel_seed_test(lambda: formation_env.parallel_env(name, **SHORT), num_cycles=60)
    seed_test(lambda: formation_env.env(name, **SHORT), num_cycles=60)


@pytest.mark.parametrize("name", SCENARIOS)
def test_state(name):
    state_test(formation_env.env(name, **SHORT), formation_env.parallel_env(name, **SHORT), num_cycles=10)


def test_max_cycles():
    max_cycles_test(sys.modules["formation_env"])


@pytest.mark.parametrize("name", ["paper_diamond", "paper_obstacles"])
def test_render(name):
    render_test(lambda render_mode=None: formation_env.env(name, render_mode=render_mode, **SHORT))


def test_joining_robot_appears_in_agents_and_passes_api():
    env = formation_env.parallel_env("paper_diamond", max_cycles=900)
    env.reset(seed=3)
    assert env.agents == ["robot_0", "robot_1", "robot_2"]
    seen_join = None
    for k in range(900):
        _, _, term, trunc, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
        if "robot_3" in env.agents and seen_join is None:
            seen_join = infos["robot_3"]["t"]
        if not env.agents:
            break
    assert seen_join is not None and seen_join >= 40.0
    # the whole suite over the join (the default 1800-step episode includes it)
    parallel_api_test(formation_env.parallel_env("paper_diamond", max_cycles=850), num_cycles=850)
    api_test(formation_env.env("paper_diamond", max_cycles=850), num_cycles=850)


def test_leaving_robot_terminates_and_never_returns():
    env = formation_env.parallel_env("breakdown")
    env.reset(seed=0)
    terminated_at = None
    while env.agents:
        _, _, term, _, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
        if term.get("robot_1"):
            terminated_at = infos["robot_1"]["t"]
        if terminated_at is not None:
            assert "robot_1" not in env.agents
    assert terminated_at == pytest.approx(30.0)


def test_action_dict_order_does_not_matter():
    def run(order):
        env = formation_env.parallel_env("paper_obstacles")
        env.reset(seed=2)
        out = []
        for k in range(30):
            acts = {a: np.array([0.5, 0.3 * np.sin(k + i)], np.float32) for i, a in enumerate(env.agents)}
            obs, rew, *_ = env.step(dict(order(list(acts.items()))))
            out += [obs[a].tobytes() for a in sorted(obs)] + [rew[a] for a in sorted(rew)]
        return out

    assert run(list) == run(lambda items: items[::-1])
