"""Kernels that run several stages of Simulation.step per world in one call: on small batches
the calls and the Python around them, not the arithmetic, are what a step costs."""

from __future__ import annotations

import numpy as np

from ._numba import threaded
from .assignment import _assign_world, _distance_errors_of
from .observations import observe_worlds
from .step import controls_worlds, reward_worlds
from .structure import _arc_of, _nodes_of
from .world import step_world


@threaded
def after_events(previous, observed, nodes, assigned, error, rewards, out, touching, contacts, v_max, allow_reverse,
                 target, offset, node_mask, present, priority, step_count, obstacle_vel, weights, arc, hysteresis,
                 omega_max, per_second, max_cycles, obstacles, obstacle_start, robots, robot_start, controls, dt, pose,
                 velocity, t, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls, passes, tol,
                 gap, first, stop):
    """Simulation.step after its events, for worlds first..stop-1, with the operations of the
    kernels it stands for (so the same bits): if arc, each main target (B, 5) along its arc over
    dt s (advance_targets); the nodes (node_motion) into nodes (3, B, K, 2) = (node_pos,
    node_vel, node_dir); the priority assignment (priority_assignment, from the previous one)
    into assigned (B, N) int64; each robot's distance to its node (distance_error) into error
    (B, N) m; the reward (reward) of the observed (B, N) robots into rewards (B, N), unless
    rewards has no rows (its precision and proximity terms are for numpy's exp and clip,
    computed after); the observations (observe) into out (B, N, size) float32, unless out has no
    rows. touching and contacts are the world step's. The arguments from v_max on are
    `Simulation._fixed_args()` then `World.kernel_state()` (v_max, allow_reverse, t, lo, hi,
    walls, passes, tol and gap unused here), as the other kernels take them."""
    node_pos, node_vel, node_dir = nodes[0], nodes[1], nodes[2]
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


_step_world, _after_events = step_world.serial, after_events.serial


@threaded
def quiet_step(actions, previous, observed, nodes, assigned, error, rewards, out, prev_rr, prev_ro, prev_rw, rr, ro, rw,
               touching, contacts, v_max, allow_reverse, target, offset, node_mask, present, priority, step_count,
               obstacle_vel, weights, arc, hysteresis, omega_max, per_second, max_cycles, obstacles, obstacle_start,
               robots, robot_start, controls, dt, pose, velocity, t, radius, active, obstacle_pos, obstacle_radius,
               obstacle_mask, lo, hi, walls, passes, tol, gap, first, stop):
    """Simulation.step on a step with no event due in any world, for worlds first..stop-1, stage
    by stage as its separate kernels run (so the same bits): the action scaling (controls) of
    actions (B, N, 2) into controls (B, N, 2), the world step (step_world: its arguments from
    prev_rr to contacts), step_count (B,) + 1, then after_events (its own arguments first, then
    those from v_max on, the same objects from step to step)."""
    controls_worlds(actions, present, v_max, omega_max, allow_reverse, controls, first, stop)
    _step_world(prev_rr, prev_ro, prev_rw, rr, ro, rw, touching, contacts, controls, dt, pose, velocity, t, radius, active,
                obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls, passes, tol, gap, first, stop)
    for b in range(first, stop):
        step_count[b] += 1
    _after_events(previous, observed, nodes, assigned, error, rewards, out, touching, contacts, v_max, allow_reverse,
                  target, offset, node_mask, present, priority, step_count, obstacle_vel, weights, arc, hysteresis,
                  omega_max, per_second, max_cycles, obstacles, obstacle_start, robots, robot_start, controls, dt, pose,
                  velocity, t, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls, passes, tol,
                  gap, first, stop)
