"""Episode returns under chosen reward weights, next to the episode's score and contact events.

A return depends on the weights and the score does not, so comparing the two tells whether a
reward ranks policies as the score does (docs/rewards.md, "Score-aligned weights").
"""

from __future__ import annotations

from dataclasses import dataclass

from .harness import play_episode
from .metrics import episode_metrics
from ..scenarios import RewardWeights


@dataclass(frozen=True)
class EpisodeReturn:
    """One episode: `ret` the mean over robots of each robot's summed reward (reward units, e.g.
    s with `per_second` bonuses), `contacts` its contact events (robot-robot pairs once, plus
    obstacle and wall events), `score` in [0, 100] (docs/scoring.md)."""

    ret: float
    contacts: int
    score: float


def episode_return(policy_name, scenario, seed, reward, **overrides):
    """Run one episode of `scenario` (name, path or Scenario, with `overrides`) with policy
    `policy_name` (`formation_env.policies.make_policy`) under RewardWeights `reward`, seeded as
    the harness seeds it (`harness.play_episode`); returns an `EpisodeReturn`."""
    if not isinstance(reward, RewardWeights):
        raise TypeError(f"reward must be a RewardWeights, got {type(reward).__name__}: {reward!r}")
    _, trace, totals = play_episode(policy_name, scenario, seed, reward=reward, **overrides)
    m = episode_metrics(trace)
    contacts = int(m["collisions_robot"] + m["collisions_obstacle"] + m["collisions_wall"])
    return EpisodeReturn(sum(totals.values()) / len(totals), contacts, float(m["score"]))
