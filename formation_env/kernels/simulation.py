"""Kernels that run several stages of Simulation.step per world in one call: on small batches
the calls and the Python around them, not the arithmetic, are what a step costs."""

from __future__ import annotations

import numpy as np

from ._numba import threaded
from .assignment import _assign_world, _distance_errors_of
from .observations import observe_worlds
from .step import reward_worlds
from .structure import _arc_of, _nodes_of


@threaded
def after_events(target, offset, node_pos, node_vel, node_dir, pose, velocity, radius, active, node_mask, present,
                 priority, previous, assigned, error, contacts, touching, controls, observed, rewards, out, step_count,
                 obstacle_pos, obstacle_vel, obstacle_radius, obstacle_mask, weights, arc, hysteresis, omega_max, dt,
                 per_second, max_cycles, obstacles, obstacle_start, robots, robot_start, first, stop):
    """Simulation.step after its events, for worlds first..stop-1, with the operations of the
    kernels it stands for (so the same bits): if arc, each main target (B, 5) along its arc over
    dt s (advance_targets); the nodes (node_motion) into node_pos, node_vel, node_dir (B, K, 2);
    the priority assignment (priority_assignment) into assigned (B, N) int64; each robot's
    distance to its node (distance_error) into error (B, N) m; the reward (reward) into rewards
    (B, N), unless rewards has no rows (its precision and proximity terms are for numpy's exp and
    clip, computed after); the observations (observe) into out (B, N, size) float32, unless out
    has no rows. Other arguments as those kernels take them."""
    order, taken = np.empty(present.shape[1], np.int64), np.empty(node_mask.shape[1], np.bool_)
    for b in range(first, stop):
        if arc:
            _arc_of(target, dt, b)
        _nodes_of(target, offset, node_pos, node_vel, node_dir, b)
        _assign_world(pose, node_pos, node_mask, present, priority, previous, hysteresis, assigned, order, taken, b)
        _distance_errors_of(pose, node_pos, assigned, error, b)
    if rewards.shape[0]:  # the precision and proximity terms are off here: error stands in for them
        reward_worlds(weights, error, contacts, touching, controls, omega_max, error, error, dt, per_second, observed,
                      rewards, first, stop)
    if out.shape[0]:
        observe_worlds(out, pose, velocity, radius, active, step_count, max_cycles, assigned, node_pos, node_vel,
                       node_dir, obstacles, obstacle_start, obstacle_pos, obstacle_vel, obstacle_radius,
                       obstacle_mask, robots, robot_start, observed, first, stop)
