"""stable-baselines3 `VecEnv` over the vector env: every robot slot of every world is one
sub-environment (parameter sharing), B * N of them. Needs the `rl` extra. The vector env's
arguments build it, `action_repeat` (engine steps per decision) included.
Absent slots (a robot not yet joined, or departed) cannot leave SB3's fixed-size batch: they are
served as one-step episodes with an all-zero observation and reward 0, `infos[i]["active"]`
saying which transitions were real. The value net learns V = 0 on the all-zero observation,
which a present robot never produces (radius > 0).
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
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
        obs, info = self.venv.reset(seed=self._seeds[0])
        self._reset_seeds()
        self.reset_infos = [{"active": bool(a)} for a in info["active"].reshape(-1)]
        return obs.reshape(self.num_envs, -1)

    def step_async(self, actions):
        self._actions = np.asarray(actions, np.float32).reshape(self.num_worlds, self.num_slots, 2)

    def step_wait(self):
        real = self.venv.sim.present.copy()  # a transition is real when the robot was there to act
        obs, rew, term, trunc, info = self.venv.step(np.clip(self._actions, -1.0, 1.0))
        world_done = info["done"][:, None]
        dones = (world_done | term | ~real).reshape(-1)
        terminal = np.where(world_done[..., None], info.get("final_observation", obs), obs).reshape(self.num_envs, -1)
        flat_real, flat_trunc = real.reshape(-1), (trunc & ~term).reshape(-1)
        infos = [{"active": bool(a)} for a in flat_real]
        for i in np.flatnonzero(dones):
            infos[i].update({"terminal_observation": terminal[i], "TimeLimit.truncated": bool(flat_trunc[i])})
        return obs.reshape(self.num_envs, -1), np.where(real, rew, 0.0).reshape(-1).astype(np.float32), dones, infos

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


class MaskAbsentSlots(BaseCallback):
    """On-policy callback (PPO, A2C): transitions of absent slots (infos["active"] False) do not
    train the policy. After each rollout their advantages are set to 0 (no policy gradient) and
    the rest normalized over the present transitions (mean 0, std 1), the model's per-minibatch
    normalization being off for that update since it would move the zeros. A rollout without
    absent slots is left exactly as SB3 makes it."""

    def _on_training_start(self):
        self._normalize = getattr(self.model, "normalize_advantage", False)

    def _on_rollout_start(self):
        self._active = []

    def _on_training_end(self):
        if hasattr(self.model, "normalize_advantage"):  # a saved or resumed model keeps its setting
            self.model.normalize_advantage = self._normalize

    def _on_step(self):
        self._active.append([info.get("active", True) for info in self.locals["infos"]])
        return True

    def _on_rollout_end(self):
        buffer = self.model.rollout_buffer
        active = np.array(self._active[-buffer.buffer_size:], bool)  # (n_steps, n_envs)
        self.absent_fraction = 1.0 - active.mean()
        if hasattr(self.model, "normalize_advantage"):
            self.model.normalize_advantage = self._normalize
        if active.all():
            return
        adv = buffer.advantages
        if self._normalize and active.sum() > 1:
            present = adv[active]
            adv[active] = (present - present.mean()) / (present.std() + 1e-8)
            self.model.normalize_advantage = False
        adv[~active] = 0.0
