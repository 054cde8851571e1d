"""The Policy protocol and a base class that serves the dict API through the batched one.
A policy maps observations to unit actions in [-1, 1]^2 (the env scales them: v = (a0 + 1)/2
v_max, or a0 v_max with reverse allowed; omega = a1 omega_max). Agent `robot_i` is slot i of
the batched arrays, following `env.possible_agents`.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """reset(seed) starts an episode; act maps {agent: obs} to {agent: action}; act_batch maps
    observations (B, N, obs_dim) to unit actions (B, N, 2), absent slots having zero rows."""

    def reset(self, seed: int | None = None) -> None: ...
    def act(self, observations: dict) -> dict: ...
    def act_batch(self, obs: np.ndarray) -> np.ndarray: ...


class BatchPolicy:
    """Base for policies written batched over `env`, the PettingZoo env or the vector env: `act`
    packs the dict into a (1, N, obs_dim) array (zero rows for agents not present), calls
    `act_batch` and unpacks the present agents."""

    def __init__(self, env):
        self._env = env
        if hasattr(env, "possible_agents"):  # the PettingZoo env
            self.possible_agents = list(env.possible_agents)
            obs_space = env.observation_space(self.possible_agents[0])
            self.action_space = env.action_space(self.possible_agents[0])
        else:  # the vector env: slots and single-robot spaces
            self.possible_agents = [f"robot_{i}" for i in range(env.num_slots)]
            obs_space, self.action_space = env.single_observation_space, env.single_action_space
        self.slots = {agent: i for i, agent in enumerate(self.possible_agents)}
        self.obs_dim = int(np.prod(obs_space.shape))

    def reset(self, seed=None):
        """Start a new episode; subclasses drop their memory here."""

    def act_batch(self, obs):
        raise NotImplementedError

    def act(self, observations):
        """{agent: obs (obs_dim,)} -> {agent: action (2,) float32} for the agents still live: a
        robot that has just left is reported once more but the env rejects an action for it."""
        live = getattr(self._env, "agents", None)
        agents = [a for a in observations if live is None or a in live]
        batch = np.zeros((1, len(self.possible_agents), self.obs_dim))
        for agent in agents:
            batch[0, self.slots[agent]] = observations[agent]
        actions = self.act_batch(batch)[0]
        return {agent: actions[self.slots[agent]] for agent in agents}


def unit_action(v, omega, v_max, omega_max, allow_reverse=False):
    """Physical (v m/s, omega rad/s) (B, N) to unit actions (B, N, 2) float32, the inverse of the
    env's scaling, clipped to [-1, 1] because the env rejects anything outside."""
    a0 = v / v_max if allow_reverse else 2.0 * v / v_max - 1.0
    return np.clip(np.stack([a0, omega / omega_max], -1), -1.0, 1.0).astype(np.float32)
