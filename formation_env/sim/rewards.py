"""Per-robot reward (docs/rewards.md). Weights come from the scenario's `RewardWeights`.

r_i = -w_distance * e_i                      e_i: distance to the assigned node (m)
      - w_collision * (contact events of i that started this step)
      - w_contact * [i touches a robot, an obstacle or a wall]
      - w_turning * |omega_i| / omega_max
      + w_precision * exp(-e_i / precision_scale)   (a bonus peaked on the node, for RL)
      + w_approach * exp(-e_i / APPROACH_SCALE)     (the same bonus at the score's 0.1 m scale)
      - w_proximity * max(0, 1 - g_i / proximity_margin)   g_i: smallest surface gap (m)
multiplied by dt when `per_second` (a return then integrates over time). Robots without a node
get neither the distance nor the precision and approach terms; robots not observed this step get 0.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .jit import jit

# The length scale of the score's mean-error term (docs/scoring.md): the approach bonus mirrors it
# so that a return rewards what the score rewards, where the precision bonus mirrors the final one.
APPROACH_SCALE = 0.1  # m


@functools.lru_cache(maxsize=64)
def reward_weights(w):
    """The weights of RewardWeights w as the kernels take them: (distance, collision, contact,
    turning, precision, proximity, precision_scale m, proximity_margin m, approach) float64,
    read-only."""
    out = np.array([w.distance, w.collision, w.contact, w.turning, w.precision, w.proximity, w.precision_scale,
                    w.proximity_margin, w.approach], float)
    out.flags.writeable = False
    return out


@jit
def reward_world(out, w, error, assigned, counts, touching, controls, settings, observed, gaps, b):
    """The rewards of world b into out (B, N). w: `WorldState`; error (B, N) m; assigned (B, N)
    node or -1; counts (B, N, 3) contact events; touching (B, N) bool; controls (B, N, 2) (v m/s,
    omega rad/s); settings: the Simulation's `Settings` (weights, omega_max, dt, per_second);
    observed (B, N) bool; gaps (3, B, N) m: `world.gaps` of world b (read only with a proximity
    weight). A term with weight 0 is skipped."""
    k = settings.weights
    for i in range(out.shape[1]):
        r = -k[0] * error[b, i]
        if k[1]:
            r -= k[1] * (counts[b, i, 0] + counts[b, i, 1] + counts[b, i, 2])
        if k[2]:
            r -= k[2] * (1.0 if touching[b, i] else 0.0)
        if k[3]:
            r -= k[3] * abs(controls[b, i, 1]) / settings.omega_max
        if k[4] and assigned[b, i] >= 0:
            r += k[4] * math.exp(-error[b, i] / k[6])
        if k[8] and assigned[b, i] >= 0:
            r += k[8] * math.exp(-error[b, i] / APPROACH_SCALE)
        if k[5] and w.active[b, i]:
            nearest = min(gaps[0, b, i], min(gaps[1, b, i], gaps[2, b, i]))
            r -= k[5] * min(max(1.0 - nearest / k[7], 0.0), 1.0)
        if settings.per_second:
            r *= settings.dt
        out[b, i] = r if observed[b, i] else 0.0
