"""Per-robot reward (docs/rewards.md). Weights come from the scenario's `RewardWeights`."""

from __future__ import annotations

import functools

import numpy as np

from . import kernels


def reward(sim, controls):
    """Rewards (B, N) for the step just taken by `sim` under physical `controls` (B, N, 2).

    r_i = -w_distance * e_i                      e_i: distance to the assigned node (m)
          - w_collision * (contact events of i that started this step)
          - w_contact * [i touches a robot, an obstacle or a wall]
          - w_turning * |omega_i| / omega_max
          + w_precision * exp(-e_i / precision_scale)   (a bonus peaked on the node, for RL)
          - w_proximity * max(0, 1 - g_i / proximity_margin)   g_i: smallest surface gap (m)
    multiplied by dt when `per_second` (a return then integrates over time). Robots without a
    node get no distance term; absent robots get 0.
    """
    w = sim.scenario.reward
    if kernels.enabled:
        return _compiled(sim, controls, w)
    r = -w.distance * sim.distance_error
    # A term with weight 0 is skipped: subtracting 0 * x would leave r bit-for-bit unchanged.
    if w.collision:
        r = r - w.collision * (sim.contacts_robot + sim.contacts_obstacle + sim.contacts_wall)
    if w.contact:
        r = r - w.contact * sim.world.touching
    if w.turning:
        r = r - w.turning * np.abs(controls[..., 1]) / sim.scenario.omega_max
    if w.precision:
        has_node = sim.assigned >= 0
        r = r + w.precision * np.where(has_node, np.exp(-sim.distance_error / w.precision_scale), 0.0)
    if w.proximity:
        r = r - w.proximity * np.clip(1.0 - sim.world.nearest_gap() / w.proximity_margin, 0.0, 1.0)
    if w.per_second:
        r = r * sim.dt
    return np.where(sim.observed, r, 0.0)


@functools.lru_cache(maxsize=64)
def reward_weights(w):
    """The weights of RewardWeights w as the kernels take them: (distance, collision, contact,
    turning, precision, proximity) float64, read-only (the array is shared)."""
    out = np.array([w.distance, w.collision, w.contact, w.turning, w.precision, w.proximity], float)
    out.flags.writeable = False
    return out


def _compiled(sim, controls, w):
    """`reward` through kernels.reward; exp and the gap clip (when weighted) come from numpy."""
    e = sim.distance_error
    precision = np.where(sim.assigned >= 0, np.exp(-e / w.precision_scale), 0.0) if w.precision else e
    proximity = np.clip(1.0 - sim.world.nearest_gap() / w.proximity_margin, 0.0, 1.0) if w.proximity else e
    out = np.empty(e.shape)
    kernels.reward(reward_weights(w), e, sim.contacts, sim.world.touching, controls, sim.scenario.omega_max, precision,
                   proximity, sim.dt, w.per_second, sim.observed, out)
    return out
