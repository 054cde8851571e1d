"""Episode returns under chosen reward weights, next to the episode's score and contact events.

A return depends on the weights and the score does not, so comparing the two tells whether a
reward ranks policies as the score does (docs/rewards.md, "Score-aligned weights").
"""

from __future__ import annotations

from dataclasses import dataclass

from .metrics import EpisodeRecorder, episode_metrics
from ..envs.parallel import FormationParallelEnv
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
    the harness seeds it (env and policy `reset(seed)`); returns an `EpisodeReturn`."""
    from ..policies import make_policy  # the policies' kernels load only when an episode runs

    if not isinstance(reward, RewardWeights):
        raise TypeError(f"reward must be a RewardWeights, got {type(reward).__name__}: {reward!r}")
    env = FormationParallelEnv(scenario, reward=reward, **overrides)
    policy = make_policy(policy_name, env)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    rec = EpisodeRecorder(env)
    rec.record(None)
    env.on_engine_step = lambda: rec.record(None)
    totals = dict.fromkeys(env.possible_agents, 0.0)
    while env.agents:
        obs, rewards, *_ = env.step(policy.act(obs))
        for agent, r in rewards.items():
            totals[agent] += float(r)
    env.close()
    m = episode_metrics(rec.trace())
    contacts = int(m["collisions_robot"] + m["collisions_obstacle"] + m["collisions_wall"])
    return EpisodeReturn(sum(totals.values()) / len(totals), contacts, float(m["score"]))
