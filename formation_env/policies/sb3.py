"""A trained stable-baselines3 model as a Policy: `make_policy("sb3:path/to/model.zip", env)`.
Observations reach the network as in training: as features (policies.features) when the
config's [env] says `features = true` (or 2: that feature set), else normalized with the checkpoint's `vecnormalize.pkl`
(its observation statistics, if it kept any); a model trained with residual actions (`config.json` has a `residual` table) acts through the same base
policy and scale (formation_env.policies.residual). Needs the `rl` extra.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import stable_baselines3

from .residual import BASE_FIELDS, DEFAULT_BASE, DEFAULT_SCALE, apply_residual, with_base
from .base import BatchPolicy
from .features import env_features, feature_size, feature_version

ALGORITHMS = ("PPO", "SAC")


class SB3Policy(BatchPolicy):
    """Deterministic actions of an SB3 model (PPO or SAC, named in the sidecar `config.json`
    or guessed) for observations (B, N, obs_dim); absent slots get zero actions."""

    def __init__(self, env, path, deterministic=True, make_base=None):
        super().__init__(env)
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"no SB3 checkpoint at {path}")
        sidecar = path.parent / "config.json"  # written by training
        config = json.loads(sidecar.read_text()) if sidecar.exists() else {}
        self.model = getattr(stable_baselines3, _algorithm(config, path)).load(str(path), device="cpu")
        residual = config.get("config", {}).get("residual")
        self.base, self.scale = None, 0.0
        if residual:
            self.base = make_base(residual.get("base", DEFAULT_BASE), env)
            self.scale = float(residual.get("scale", DEFAULT_SCALE))
        extra = len(BASE_FIELDS) if self.base is not None else 0
        self.features = feature_version(config.get("config", {}).get("env", {}).get("features", False))
        size = feature_size(env.observation_layout, self.features) if self.features else self.obs_dim
        expected, given = self.model.observation_space.shape, (size + extra,)
        # a central critic's rows end in the world state, which its actor never reads: zeros stand in
        self.state_pad = expected[0] - given[0] if config.get("config", {}).get("env", {}).get("central_critic") else 0
        given = (given[0] + self.state_pad,)
        if expected != given:
            raise ValueError(f"checkpoint {path} expects observations of shape {expected}, the env gives {given}: "
                             "the scenario's observed_obstacles / observed_robots must match training")
        self.obs_rms, self.clip_obs, self.epsilon = None, 10.0, 1e-8
        stats = path.parent / "vecnormalize.pkl"
        if stats.exists():
            vn = pickle.loads(stats.read_bytes())
            if getattr(vn, "norm_obs", False):
                self.obs_rms, self.clip_obs, self.epsilon = vn.obs_rms, vn.clip_obs, vn.epsilon
        self.deterministic = deterministic

    def reset(self, seed=None):
        """Start an episode (the base policy of a residual model forgets its memory)."""
        if self.base is not None:
            self.base.reset(seed)

    def act_batch(self, obs):
        """Unit actions (B, N, 2) float32."""
        obs = np.asarray(obs)
        base = self.base.act_batch(obs) if self.base is not None else None
        full = with_base(obs, base) if base is not None else obs
        if self.features:
            full = env_features(self._env, full, self.features)
        if self.state_pad:
            full = np.concatenate([full, np.zeros((*full.shape[:2], self.state_pad), full.dtype)], -1)
        b, n, d = full.shape
        x = full.reshape(b * n, d).astype(np.float32)
        if self.obs_rms is not None:
            x = np.clip((x - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon), -self.clip_obs, self.clip_obs)
        actions, _ = self.model.predict(x.astype(np.float32), deterministic=self.deterministic)
        actions = np.clip(actions, -1.0, 1.0).reshape(b, n, 2).astype(np.float32)
        if base is not None:
            actions = apply_residual(base, actions, self.scale)
        present = obs[..., 2] > 0  # the radius field is zero only for absent slots
        return np.where(present[..., None], actions, 0.0).astype(np.float32)


def _algorithm(config, path):
    if config:
        algo = config.get("algorithm", "PPO").upper()
        if algo not in ALGORITHMS:
            raise ValueError(f"{path.parent / 'config.json'}: algorithm must be one of {ALGORITHMS}, got {algo!r}")
        return algo
    return "SAC" if "sac" in path.stem.lower() else "PPO"
