"""Per-robot reward (docs/rewards.md). Weights come from the scenario's `RewardWeights`."""

from __future__ import annotations

import numpy as np


def reward(sim, controls):
    """Rewards (B, N) for the step just taken by `sim` under physical `controls` (B, N, 2).

    r_i = -w_distance * e_i                      e_i: distance to the assigned node (m)
          - w_collision * (contact events of i that started this step)
          - w_contact * [i touches a robot, an obstacle or a wall]
          - w_turning * |omega_i| / omega_max
    multiplied by dt when `per_second` (a return then integrates over time). Robots without a
    node get no distance term; absent robots get 0.
    """
    w = sim.scenario.reward
    wd = sim.world
    events = sim.contacts_robot + sim.contacts_obstacle + sim.contacts_wall
    touching = wd.touching_robot.any(-1) | wd.touching_obstacle.any(-1) | wd.touching_wall
    r = (
        -w.distance * sim.distance_error
        - w.collision * events
        - w.contact * touching
        - w.turning * np.abs(controls[..., 1]) / sim.scenario.omega_max
    )
    if w.per_second:
        r = r * sim.dt
    return np.where(sim.present | sim.terminated, r, 0.0)
