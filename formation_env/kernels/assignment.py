"""Kernels of the priority assignment and the distance error (assignment.py, simulation.py)."""

from __future__ import annotations

import numpy as np

from ._numba import jit, threaded


@jit
def _node_distance(pose, node_pos, b, i, k):
    """|robot i - node k| m in world b, as Simulation's robot-node distances (world.length)."""
    dx, dy = pose[b, i, 0] - node_pos[b, k, 0], pose[b, i, 1] - node_pos[b, k, 1]
    return np.sqrt(dx * dx + dy * dy)


@jit
def _assign_world(pose, node_pos, node_mask, present, priority, previous, hysteresis, out, order, taken, b):
    """priority_assignment for world b; order (N,) int64 and taken (K,) bool are scratch."""
    n, k = present.shape[1], node_mask.shape[1]
    count = 0
    for i in range(n):  # present robots in priority order (insertion sort; priorities distinct)
        out[b, i] = -1
        if present[b, i]:
            pos = count
            while pos > 0 and priority[b, order[pos - 1]] > priority[b, i]:
                order[pos] = order[pos - 1]
                pos -= 1
            order[pos] = i
            count += 1
    taken[:] = False
    for r in range(count):
        i = order[r]
        best, best_cost = -1, np.inf
        for j in range(k):
            if node_mask[b, j] and not taken[j]:
                cost = _node_distance(pose, node_pos, b, i, j)
                if hysteresis > 0.0 and previous[b, i] == j:
                    cost = cost - hysteresis
                if best < 0 or cost < best_cost:
                    best, best_cost = j, cost
        if best >= 0:
            out[b, i] = best
            taken[best] = True


@threaded
def priority_assignment(pose, node_pos, node_mask, present, priority, previous, hysteresis, out, first, stop):
    """The paper's Algorithm 1 into out (B, N) int64 (-1: no node), equal to
    assignment.priority_assignment: present robots, best priority (lowest value) first, take
    their nearest free node, ties to the lower node index; a robot's previous node counts
    `hysteresis` m nearer. Serial dictatorship, which the numpy code computes as the unique
    stable matching. pose (B, N, 3), node_pos (B, K, 2), node_mask (B, K), present (B, N),
    priority, previous (B, N). Worlds first..stop-1."""
    order, taken = np.empty(present.shape[1], np.int64), np.empty(node_mask.shape[1], np.bool_)
    for b in range(first, stop):
        _assign_world(pose, node_pos, node_mask, present, priority, previous, hysteresis, out, order, taken, b)


@jit
def _distance_errors_of(pose, node_pos, assigned, out, b):
    """distance_error for world b."""
    for i in range(assigned.shape[1]):
        a = assigned[b, i]
        out[b, i] = _node_distance(pose, node_pos, b, i, a) if a >= 0 else 0.0


@jit
def distance_error(pose, node_pos, assigned, out):
    """Distance out (B, N) m of each robot to its assigned node, 0 without one."""
    for b in range(assigned.shape[0]):
        _distance_errors_of(pose, node_pos, assigned, out, b)
