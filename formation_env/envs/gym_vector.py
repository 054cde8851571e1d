"""The vector env as a gymnasium.vector.VectorEnv (gymnasium >= 1.1): one sub-environment per
world, so that Gymnasium's vector wrappers of observations and actions apply."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .vector import FormationVectorEnv


class GymnasiumVectorEnv(VectorEnv):
    """A `FormationVectorEnv` (given, or built from its arguments) whose B worlds are the
    sub-environments: `num_envs` = B; `single_observation_space` Box (N, obs_dim) and
    `single_action_space` Box(-1, 1, (N, 2)), one world's N robot slots; `observation_space`
    (B, N, obs_dim) and `action_space` (B, N, 2) those batched. A world is reset in the step its
    episode ends (metadata["autoreset_mode"] = AutoresetMode.SAME_STEP): info["done"] (B,) marks
    it, info["final_observation"] (B, N, obs_dim) holds its last observation. Rewards,
    terminations and truncations stay per robot, (B, N) rather than Gymnasium's (B,): a world
    has no one reward. Hence Gymnasium's vector wrappers of actions apply (ClipAction,
    RescaleAction); its observation wrappers refuse same-step autoreset (gymnasium 1.4), and
    those that add up a reward per sub-environment (RecordEpisodeStatistics, NormalizeReward)
    do not fit."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, venv=None, **vector_env_kwargs):
        self.venv = venv if venv is not None else FormationVectorEnv(**vector_env_kwargs)
        worlds, robot = self.venv.num_worlds, self.venv.single_observation_space
        shape = (self.venv.num_slots, *robot.shape)
        self.num_envs = worlds
        self.single_observation_space = spaces.Box(np.broadcast_to(robot.low, shape),
                                                   np.broadcast_to(robot.high, shape), dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (self.venv.num_slots, 2), np.float32)
        self.observation_space = batch_space(self.single_observation_space, worlds)
        self.action_space = batch_space(self.single_action_space, worlds)

    def reset(self, *, seed=None, options=None):
        """Reset every world (world w from seed + w); returns obs (B, N, obs_dim) and info."""
        if options:
            raise ValueError(f"reset options are not supported, got {options!r}")
        super().reset(seed=seed)
        return self.venv.reset(seed=seed)

    def step(self, actions):
        """Advance every world by actions (B, N, 2); returns obs, rewards (B, N), terminated
        (B, N), truncated (B, N) and info, as `FormationVectorEnv.step`."""
        return self.venv.step(actions)

    def state(self):
        """Global state (B, S) of every world (`FormationVectorEnv.state`)."""
        return self.venv.state()
