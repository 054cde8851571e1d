"""The score-aligned reward (docs/rewards.md): its returns rank policies as the score does."""

import pytest

from formation_env.evaluation.returns import episode_return
from formation_env.scenarios import SCORE_ALIGNED, RewardWeights, get_scenario, scenario_names


def test_one_contact_event_costs_more_than_any_episode_can_pay_on_the_bundled_scenarios():
    w = SCORE_ALIGNED
    for name in scenario_names():
        sc = get_scenario(name)
        span = (w.precision + w.approach + w.proximity) * sc.cycles * sc.dt  # bonuses in [0, 1], proximity in [-1, 0]
        assert w.collision * sc.dt > span, name


@pytest.mark.parametrize("scenario, overrides", [
    ("paper_obstacles", {"duration": 20.0}),
    ("random", {"num_robots": 4, "num_obstacles": 10, "min_gap": 0.25, "max_cycles": 400}),  # the dense entry, 20 s
])
def test_reference_out_returns_the_policies_that_collide(scenario, overrides):
    ref = episode_return("reference", scenario, 0, SCORE_ALIGNED, **overrides)
    assert ref.contacts == 0
    for name in ("go_to_target", "random"):
        other = episode_return(name, scenario, 0, SCORE_ALIGNED, **overrides)
        assert other.contacts > 0, name  # the comparison is about a policy that collides
        assert ref.ret > other.ret, (name, ref, other)
        assert ref.score > other.score, (name, ref, other)


def test_episode_return_names_a_bad_reward():
    with pytest.raises(TypeError, match="RewardWeights"):
        episode_return("reference", "paper_obstacles", 0, {"collision": 1.0})


def test_same_seed_same_return_and_the_weights_reach_the_env():
    # Only the distance term: the robots start off their nodes, so the return is negative.
    w = RewardWeights(distance=1.0, collision=0.0, contact=0.0)
    a = episode_return("reference", "paper_obstacles", 3, w, duration=2.0)
    b = episode_return("reference", "paper_obstacles", 3, w, duration=2.0)
    assert a == b
    assert a.ret < 0
    off = episode_return("reference", "paper_obstacles", 3, RewardWeights(distance=0.0, collision=0.0, contact=0.0),
                         duration=2.0)
    assert off.ret == 0.0 and off.score == a.score  # the weights change the return, never the episode


def test_the_shipped_config_trains_on_score_aligned():
    from formation_env.training.train import load_config

    cfg = load_config("baselines/configs/score_aligned.toml")
    assert RewardWeights(**cfg["env"]["reward"]) == SCORE_ALIGNED
