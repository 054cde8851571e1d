"""Baseline policies to compare the reference controller against."""

from __future__ import annotations

import numpy as np

from .base import BatchPolicy
from .reference import ReferencePolicy


class RandomPolicy(BatchPolicy):
    """Uniform actions over the action box from a generator seeded by `reset(seed)` (same seed,
    same actions); absent slots get samples too, which the env ignores."""

    def __init__(self, env, seed=None):
        super().__init__(env)
        self.low = np.asarray(self.action_space.low, dtype=np.float32)
        self.high = np.asarray(self.action_space.high, dtype=np.float32)
        self.rng = np.random.default_rng(seed)

    def reset(self, seed=None):
        self.rng = np.random.default_rng(seed)

    def act_batch(self, obs):
        b, n = np.shape(obs)[:2]
        return self.rng.uniform(self.low, self.high, (b, n) + self.low.shape).astype(np.float32)


class GoToTargetPolicy(ReferencePolicy):
    """The paper's attraction controller and control law with obstacle avoidance switched off:
    the reference policy fed observations whose obstacle and robot blocks are emptied, so it
    never sees anything to avoid (the baseline that shows what avoidance buys)."""

    def act_batch(self, obs):
        blind = np.array(obs, dtype=float, copy=True)
        lay = self.layout
        blind[..., lay.obstacle_slice.start: lay.robot_slice.stop] = 0.0
        return super().act_batch(blind)
