"""stable-baselines3 `VecEnv` over the vector env: every robot slot of every world is one
sub-environment (parameter sharing), B * N of them. Needs the `rl` extra.

Absent slots (a robot not yet joined, or departed) cannot be dropped from SB3's fixed-size
batch; they are served as one-step episodes with an all-zero observation and reward 0. Their
advantage then does not depend on the action taken, so they add zero-mean noise, not bias, to
the policy gradient, and the value net learns V = 0 on the all-zero observation (radius 0 never
occurs for a present robot). `infos[i]["active"]` says which transitions were real.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from .vector import FormationVectorEnv


class FormationSB3VecEnv(VecEnv):
    """SB3 view of a `FormationVectorEnv` (or of the arguments that build one)."""

    def __init__(self, venv=None, **vector_env_kwargs):
        self.venv = venv if venv is not None else FormationVectorEnv(**vector_env_kwargs)
        self.num_worlds, self.num_slots = self.venv.num_worlds, self.venv.num_slots
        self.render_mode = None
        super().__init__(self.num_worlds * self.num_slots, self.venv.single_observation_space,
                         self.venv.single_action_space)
        self._actions = None

    def reset(self):
        """Reset every world (seeded by `seed()` if called); returns obs (B*N, obs_dim)."""
        seed = self._seeds[0]
        obs, info = self.venv.reset(seed=seed)
        self._reset_seeds()
        self.reset_infos = [{"active": bool(a)} for a in info["active"].reshape(-1)]
        return obs.reshape(self.num_envs, -1)

    def step_async(self, actions):
        self._actions = np.asarray(actions, np.float32).reshape(self.num_worlds, self.num_slots, 2)

    def step_wait(self):
        was_active = self.venv.sim.present.copy()
        obs, rew, term, trunc, info = self.venv.step(np.clip(self._actions, -1.0, 1.0))
        world_done = info["done"][:, None]
        real = was_active  # a transition is real when the robot was there to act
        dones = world_done | term | ~real
        final = info.get("final_observation", obs)
        terminal = np.where(world_done[..., None], final, obs)
        infos = []
        flat_done, flat_real = dones.reshape(-1), real.reshape(-1)
        flat_trunc = (trunc & ~term).reshape(-1)
        flat_terminal = terminal.reshape(self.num_envs, -1)
        for i in range(self.num_envs):
            d = {"active": bool(flat_real[i])}
            if flat_done[i]:
                d["terminal_observation"] = flat_terminal[i]
                d["TimeLimit.truncated"] = bool(flat_trunc[i])
            infos.append(d)
        rewards = np.where(real, rew, 0.0).reshape(-1).astype(np.float32)
        return obs.reshape(self.num_envs, -1), rewards, flat_done, infos

    def close(self):
        """Nothing to release."""

    def get_attr(self, attr_name, indices=None):
        """The attribute of the underlying vector env, once per selected sub-env."""
        return [getattr(self, attr_name) if attr_name == "render_mode" else getattr(self.venv, attr_name)
                for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        """Sub-envs share one simulation: setting an attribute sets it for all of them."""
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        """Call a vector-env method once (sub-envs share it); the result is repeated per index."""
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        """Sub-envs are never gymnasium-wrapped."""
        return [False for _ in self._get_indices(indices)]
