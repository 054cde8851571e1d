"""Reward terms on hand-placed robots: each term is what docs/rewards.md says."""

import numpy as np
import pytest

import formation_env
from formation_env.scenarios import ObstacleSpec, RewardWeights, RobotSpec, Scenario

R = 0.065  # Khepera III radius (m)


def _env(reward, obstacles=()):
    # Two robots heading +x, centres 0.2 m apart (surface gap 0.07 m); an obstacle near robot 0.
    sc = Scenario(robots=[RobotSpec(x=0.0, y=0.0, heading=0.0), RobotSpec(x=0.0, y=0.2, heading=0.0)],
                  obstacles=list(obstacles), reward=reward, allow_reverse=True)
    return formation_env.parallel_env(sc)


def _step(env):
    env.reset(seed=0)
    stop = {a: np.zeros(2, np.float32) for a in env.agents}  # v = 0, omega = 0 with reverse allowed
    _, rewards, _, _, infos = env.step(stop)
    return rewards, infos


def test_distance_term_is_minus_the_node_error():
    rewards, infos = _step(_env(RewardWeights(distance=1.0, collision=0.0, contact=0.0)))
    for a in rewards:
        assert rewards[a] == pytest.approx(-infos[a]["distance_error"])


def test_precision_bonus_peaks_on_the_node():
    w = RewardWeights(distance=0.0, collision=0.0, contact=0.0, precision=2.0, precision_scale=0.1)
    rewards, infos = _step(_env(w))
    for a in rewards:
        assert rewards[a] == pytest.approx(2.0 * np.exp(-infos[a]["distance_error"] / 0.1))


def test_proximity_ramps_from_the_margin_to_contact():
    # robot 0: obstacle surface 0.02 m away; robot 1: nearest body is robot 0, 0.07 m away.
    obstacle = ObstacleSpec(x=R + 0.02 + 0.05, y=0.0, radius=0.05)
    w = RewardWeights(distance=0.0, collision=0.0, contact=0.0, proximity=3.0, proximity_margin=0.05)
    rewards, _ = _step(_env(w, [obstacle]))
    assert rewards["robot_0"] == pytest.approx(-3.0 * (1 - 0.02 / 0.05))
    assert rewards["robot_1"] == 0.0  # 0.07 m is beyond the margin
    wide = RewardWeights(distance=0.0, collision=0.0, contact=0.0, proximity=1.0, proximity_margin=0.1)
    rewards, _ = _step(_env(wide, [obstacle]))
    assert rewards["robot_1"] == pytest.approx(-(1 - 0.07 / 0.1))


def test_zero_weights_leave_the_reward_unchanged():
    base = RewardWeights()
    off = RewardWeights(proximity=0.0, precision=0.0, turning=0.0)
    a, _ = _step(_env(base))
    b, _ = _step(_env(off))
    assert a == b


def test_approach_bonus_has_the_scores_mean_error_scale():
    w = RewardWeights(distance=0.0, collision=0.0, contact=0.0, approach=1.5)
    rewards, infos = _step(_env(w))
    for a in rewards:
        e = infos[a]["distance_error"]
        assert e > 0.01  # off the node, where the scale shows
        assert rewards[a] == pytest.approx(1.5 * np.exp(-e / 0.1))


def test_approach_weight_defaults_to_off():
    assert RewardWeights().approach == 0.0
    a, _ = _step(_env(RewardWeights()))
    b, _ = _step(_env(RewardWeights(approach=0.0)))
    assert a == b
