"""A vector env whose actions are residual corrections to a base policy's (policies.residual)."""

from __future__ import annotations

import copy

import numpy as np
from gymnasium import spaces

from ..policies.registry import make_policy
from ..policies.residual import BASE_FIELDS, DEFAULT_BASE, DEFAULT_SCALE, apply_residual, with_base


class ResidualVectorEnv:
    """A `FormationVectorEnv` whose actions (B, N, 2) in [-1, 1] are corrections to `base`, with
    observations (B, N, obs_dim + 2): the env's, then the base action for them. `scale` is the
    reach of a correction in unit actions (2 can reverse any base action). The base policy runs
    batched on the same observations, so its per-slot memory follows every world, auto-resets
    included. Everything else (sim, num_worlds, num_slots, dt, ...) is the wrapped env's."""

    def __init__(self, venv, base=DEFAULT_BASE, scale=DEFAULT_SCALE):
        if not scale > 0:
            raise ValueError(f"residual scale must be > 0, got {scale!r}")
        self.venv, self.scale = venv, float(scale)
        self.base = make_policy(base, venv)
        size = venv.single_observation_space.shape[0] + len(BASE_FIELDS)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (size,), np.float32)
        self.single_action_space = venv.single_action_space
        self._base_actions = None

    def __getattr__(self, name):
        return getattr(self.venv, name)

    def reset(self, seed=None):
        """Reset every world; returns augmented obs (B, N, obs_dim + 2) and the env's info."""
        obs, info = self.venv.reset(seed=seed)
        self.base.reset(seed)
        self._base_actions = self.base.act_batch(obs)
        return with_base(obs, self._base_actions), info

    def step(self, actions):
        """Apply base + scale * actions; returns the env's five outputs with augmented observations
        (info["final_observation"] augmented too, with the base action for that final state)."""
        if self._base_actions is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(actions)
        if a.shape != self._base_actions.shape or not np.isfinite(a).all():
            raise ValueError(f"residual actions must be finite with shape {self._base_actions.shape}, got {a.shape}")
        obs, rew, term, trunc, info = self.venv.step(apply_residual(self._base_actions, a, self.scale))
        if "final_observation" in info:
            # The base must see the final state of an ended world and then the first state of its
            # next episode; acting twice must not advance the memory of the other worlds twice.
            before = copy.deepcopy(self.base, memo={id(self.base._env): self.base._env})
            info["final_observation"] = with_base(info["final_observation"], self.base.act_batch(info["final_observation"]))
            self.base = before
        self._base_actions = self.base.act_batch(obs)
        return with_base(obs, self._base_actions), rew, term, trunc, info
