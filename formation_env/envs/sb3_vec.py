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
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from ..policies.features import env_features, feature_size, feature_version
from ..sim.observations import state_size
from .vector import FormationVectorEnv


class FormationSB3VecEnv(VecEnv):
    """SB3 view of one or several `FormationVectorEnv`s (or of the arguments that build one):
    sub-envs are every robot slot of every world, env after env, so a list of vector envs of
    different scenarios (robot counts, obstacle densities, shapes) trains one network on their
    mixture; their observations must have one size.

    `features=True` (or 2, the feature set with the signed node offset) serves `policies.features`
    (fixed scales, in [-1, 1]) instead of the raw observation. `central_critic=True` appends the world's `state()` to each row (padded to the
    largest scenario's robots, obstacles and nodes: `policies.central_critic` reads it in the
    critic only); `local_size` is the length of the rows' observation part. `stagger=True` ends each world's first episode early, after a uniform number of
    decisions drawn from the reset seed, so that later episodes start out of phase and each
    rollout sees every phase of an episode (the cut is a truncation, as a time limit is)."""

    def __init__(self, venv=None, features=False, stagger=False, central_critic=False, **vector_env_kwargs):
        venvs = list(venv) if isinstance(venv, (list, tuple)) else [venv]
        self.venvs = [v if v is not None else FormationVectorEnv(**vector_env_kwargs) for v in venvs]
        self.venv = self.venvs[0]
        self.features, self.stagger = feature_version(features), bool(stagger)
        if self.stagger and not all(isinstance(v, FormationVectorEnv) for v in self.venvs):
            raise ValueError("stagger needs plain FormationVectorEnvs (a residual env's base would miss the restart)")
        sizes = {v.single_observation_space.shape for v in self.venvs}
        if len(sizes) != 1:
            raise ValueError(f"mixed vector envs must share one observation size, got {sorted(sizes)}")
        self._bounds = np.cumsum([0] + [v.num_worlds * v.num_slots for v in self.venvs])
        self.render_mode = None
        space = self.venv.single_observation_space
        if self.features:
            extra = space.shape[0] - self.venv.observation_layout.size
            space = spaces.Box(-1.0, 1.0, (feature_size(self.venv.observation_layout, self.features) + extra,), np.float32)
        self.local_size, self.central = space.shape[0], bool(central_critic)
        if self.central:
            pad = tuple(max(v.scenario.dims()[j] for v in self.venvs) for j in range(3))
            for v in self.venvs:
                v.state_pad, v.keep_final_state = pad, True
            wide = np.full(state_size(pad), np.inf, np.float32)
            space = spaces.Box(np.concatenate([space.low, -wide]), np.concatenate([space.high, wide]), dtype=np.float32)
        super().__init__(int(self._bounds[-1]), space, self.venv.single_action_space)
        self._actions, self._cuts = None, None

    @property
    def num_worlds(self):
        """Worlds in all (a single vector env's num_worlds)."""
        return sum(v.num_worlds for v in self.venvs)

    @property
    def num_slots(self):
        """Robot slots per world of a single vector env."""
        return self.venv.num_slots

    def _encode(self, venv, obs, state=None):
        """obs (B, N, d) of `venv` as the flat (B*N, d') rows the network reads; `state` (B, S):
        the worlds' states for central-critic rows (default: `venv.state()` now)."""
        if self.features:
            obs = env_features(venv, obs, self.features)
        if self.central:
            state = venv.state() if state is None else state
            present = obs.any(-1, keepdims=True)  # absent slots stay all-zero rows
            obs = np.concatenate([obs, np.where(present, state[:, None, :], 0.0)], -1).astype(np.float32)
        return obs.reshape(-1, obs.shape[-1])

    def reset(self):
        """Reset every world (seeded by `seed()` if called: env k's world w gets seed + worlds
        before env k + w); returns obs (num_envs, obs_dim)."""
        seed, first, rows, active = self._seeds[0], 0, [], []
        for venv in self.venvs:
            obs, info = venv.reset(seed=None if seed is None else seed + first)
            first += venv.num_worlds
            rows.append(self._encode(venv, obs))
            active.append(info["active"].reshape(-1))
        self._reset_seeds()
        self._cuts = self._draw_cuts(seed)
        self.reset_infos = [{"active": bool(a)} for a in np.concatenate(active)]
        return np.concatenate(rows)

    def _draw_cuts(self, seed):
        """Per env, the engine step (B,) at which each world's first episode is cut, or None."""
        if not self.stagger:
            return [None] * len(self.venvs)
        rng = np.random.default_rng(None if seed is None else [seed, 1])  # apart from the worlds' own streams
        return [rng.integers(1, venv.sim.max_cycles + 1, venv.num_worlds) for venv in self.venvs]

    def step_async(self, actions):
        self._actions = np.asarray(actions, np.float32)

    def step_wait(self):
        parts = [self._step_one(k, venv, self._actions[lo:hi])
                 for k, (venv, lo, hi) in enumerate(zip(self.venvs, self._bounds[:-1], self._bounds[1:]))]
        obs, rew, dones, infos = zip(*parts)
        return np.concatenate(obs), np.concatenate(rew), np.concatenate(dones), [i for part in infos for i in part]

    def _step_one(self, k, venv, actions):
        """Step vector env k with its (B*N, 2) actions; its rows of SB3's four outputs."""
        real = venv.sim.present.copy()  # a transition is real when the robot was there to act
        obs, rew, term, trunc, info = venv.step(np.clip(actions.reshape(venv.num_worlds, venv.num_slots, 2), -1.0, 1.0))
        world_done, final = info["done"], info.get("final_observation", obs)
        final_state = info.get("final_state")
        if self._cuts[k] is not None:
            cut = ~world_done & (venv.sim.step_count >= self._cuts[k])
            if cut.any():  # a staggered first episode ends here: truncated, restarted at once
                worlds = np.flatnonzero(cut)
                final = final.copy()
                final[worlds] = obs[worlds]
                if self.central:  # their last state, before the restart
                    current = venv.state()
                    final_state = current if final_state is None else np.where(cut[:, None], current, final_state)
                trunc = trunc | (cut[:, None] & real)
                world_done = world_done | cut
                obs[worlds] = venv.restart(worlds)
            self._cuts[k] = np.where(world_done, np.iinfo(np.int64).max, self._cuts[k])
        dones = (world_done[:, None] | term | ~real).reshape(-1)
        now = venv.state() if self.central else None
        ended = final_state if final_state is not None else now
        terminal = self._encode(venv, np.where(world_done[:, None, None], final, obs),
                                None if now is None else np.where(world_done[:, None], ended, now))
        flat_real, flat_trunc = real.reshape(-1), (trunc & ~term).reshape(-1)
        infos = [{"active": bool(a)} for a in flat_real]
        for i in np.flatnonzero(dones):
            infos[i].update({"terminal_observation": terminal[i], "TimeLimit.truncated": bool(flat_trunc[i])})
        return self._encode(venv, obs, now), np.where(real, rew, 0.0).reshape(-1).astype(np.float32), dones, infos

    def close(self):
        """Nothing to release."""

    def _owner(self, index):
        """The vector env that serves sub-env `index`."""
        return self.venvs[int(np.searchsorted(self._bounds, index, side="right")) - 1]

    def get_attr(self, attr_name, indices=None):
        """The attribute of the vector env that serves each selected sub-env."""
        return [getattr(self, attr_name) if attr_name == "render_mode" else getattr(self._owner(i), attr_name)
                for i in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        """Sub-envs share their simulations: setting an attribute sets it on every vector env."""
        for venv in self.venvs:
            setattr(venv, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        """Call a vector-env method once per vector env; each sub-env gets its env's result."""
        results = [getattr(v, method_name)(*method_args, **method_kwargs) for v in self.venvs]
        return [results[self.venvs.index(self._owner(i))] for i in self._get_indices(indices)]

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
