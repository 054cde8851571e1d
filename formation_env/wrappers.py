"""SuperSuit's `black_death_v3` for the SuperSuit tutorial route (black_death_v3 +
pettingzoo_env_to_vec_env_v1 + concat_vec_envs_v1), with its upstream fix and robots that join."""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import aec_to_parallel, parallel_to_aec
from pettingzoo.utils.wrappers import BaseParallelWrapper


def black_death_v3(env):
    """SuperSuit's `black_death_v3(env)`: every possible agent is in `agents` from `reset` until
    the episode ends, an absent one with an all-zero observation, reward 0 and info {}; actions
    for absent agents are dropped. Each agent's termination and truncation flag are both the
    episode's end (as SuperSuit's). Takes and returns a parallel env (an AEC env too, converted
    both ways, as SuperSuit does). Observation spaces must be Box.

    Two differences from SuperSuit 3.11.0's, which SuperSuit's vector envs need for our env:
    - the episode ends when every agent reported is terminated *or* truncated (SuperSuit PR #265;
      3.11.0 requires both, so after a max_cycles truncation it steps an env with no agents);
    - robots that have not joined yet are absent agents too (`_Joiners`), where SuperSuit
      presents only the agents at reset and `pettingzoo_env_to_vec_env_v1` then fails.
    Once an installed SuperSuit has the fix its own wrapper does the black death, over
    `_Joiners`. The fix is detected by behaviour, not version (no release number was known to
    carry it): `_supersuit_fixed()` runs SuperSuit's wrapper on a one-agent env that truncates on
    its first step and checks that the episode ends (`_ends_on_truncation`), once per process.
    """
    if not isinstance(env, ParallelEnv):
        return parallel_to_aec(black_death_v3(aec_to_parallel(env)))
    upstream = _supersuit_fixed()
    return upstream(_Joiners(env)) if upstream is not None else _BlackDeath(_Joiners(env))


def _absent(env, agents, truncated=False):
    """The five step dicts of `agents` absent from `env`'s world: zero observation, reward 0,
    not terminated, `truncated`, info {} (one dict each)."""
    return ({a: np.zeros(env.observation_space(a).shape, env.observation_space(a).dtype) for a in agents},
            dict.fromkeys(agents, 0.0), dict.fromkeys(agents, False), dict.fromkeys(agents, truncated),
            {a: {} for a in agents})


def _merged(got, pads):
    """Each of the dicts `got` (what the env reported) over the matching one of `pads`."""
    return tuple({**pad, **dicts} for dicts, pad in zip(got, pads))


class _Joiners(BaseParallelWrapper):
    """Agents that have not appeared yet are in `agents` from reset on, with zero observation,
    reward 0, info {}, never terminated, truncated when the episode ends; their actions are
    dropped. Agents that leave are passed on as the env reports them."""

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self._seen = set(obs)
        self.agents = list(self.possible_agents)
        pads = _absent(self, [a for a in self.agents if a not in obs])
        return _merged((obs, infos), (pads[0], pads[4]))

    def step(self, actions):
        got = self.env.step({a: actions[a] for a in self.env.agents})
        self._seen.update(got[0])
        waiting = [a for a in self.possible_agents if a not in self._seen]
        over = not self.env.agents
        self.agents = [] if over else [a for a in self.possible_agents if a in self.env.agents or a in waiting]
        return _merged(got, _absent(self, waiting, over))


class _BlackDeath(BaseParallelWrapper):
    """SuperSuit's black death with PR #265's fix: agents that leave stay in `agents` with zero
    observation, reward 0 and info {}, until every agent reported is terminated or truncated."""

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.agents)
        pads = _absent(self, [a for a in self.agents if a not in obs])
        return _merged((obs, infos), (pads[0], pads[4]))

    def step(self, actions):
        got = self.env.step({a: actions[a] for a in self.env.agents})
        done = all(got[2][a] or got[3][a] for a in got[2])  # `or` where SuperSuit 3.11.0 has `and`
        obs, rewards, _, _, infos = _merged(got, _absent(self, [a for a in self.agents if a not in got[0]]))
        flags = dict.fromkeys(self.agents, done)
        if done:
            self.agents = []
        return obs, rewards, flags, dict(flags), infos


class _TruncatesAtOnce(ParallelEnv):
    """One agent, one step, then truncation: the probe of `_supersuit_fixed`."""

    metadata = {"name": "truncates_at_once"}
    possible_agents = ["probe"]
    _box = spaces.Box(0.0, 1.0, (1,), np.float32)

    def observation_space(self, agent):
        return self._box

    def action_space(self, agent):
        return self._box

    def reset(self, seed=None, options=None):
        self.agents = ["probe"]
        obs, _, _, _, infos = _absent(self, self.agents)
        return obs, infos

    def step(self, actions):
        self.agents = []
        return _absent(self, self.possible_agents, truncated=True)


def _ends_on_truncation(wrapper):
    """Whether the black-death `wrapper` ends the episode of an env whose one agent is truncated."""
    probe = wrapper(_TruncatesAtOnce())
    probe.reset()
    truncated = probe.step({"probe": np.zeros(1, np.float32)})[3]["probe"]
    return bool(truncated) and not probe.agents


@functools.cache
def _supersuit_fixed():
    """SuperSuit's black death wrapper if it is installed and `_ends_on_truncation`, else None.
    A release with the fix may call it black_death_v4 and deprecate v3."""
    try:
        import supersuit
    except ImportError:
        return None
    for name in ("black_death_v4", "black_death_v3"):
        try:
            wrapper = getattr(supersuit, name)
        except (AttributeError, ImportError):  # SuperSuit raises ImportError for unknown names
            continue
        return wrapper if _ends_on_truncation(wrapper) else None
    return None
