"""Residual actions (Silver et al. 2018, arXiv:1812.06298; Johannink et al., ICRA 2019): a learner
starts from a working controller instead of from noise. The applied unit action is
clip(base(obs) + scale * a, -1, 1), `base` any registered policy (the shipped residual PPO
corrects `potential_field`; over `go_to_target` what is learned is the avoidance). The learner
sees the observation with the base action appended (2 more fields).
"""

from __future__ import annotations

import numpy as np

DEFAULT_BASE, DEFAULT_SCALE = "go_to_target", 2.0
BASE_FIELDS = (("base_a0", "1", "the base policy's unit linear-speed action"),
               ("base_a1", "1", "the base policy's unit turn-rate action"))


def with_base(obs, base_actions):
    """Observations (..., obs_dim) with the base unit actions (..., 2) appended: (..., obs_dim + 2) float32."""
    return np.concatenate([obs, base_actions], axis=-1).astype(np.float32)


def apply_residual(base_actions, residual, scale):
    """Applied unit actions clip(base + scale * residual, -1, 1), float32, same shape."""
    return np.clip(base_actions + scale * np.asarray(residual, np.float32), -1.0, 1.0).astype(np.float32)
