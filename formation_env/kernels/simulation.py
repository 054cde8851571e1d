"""Kernels that run several stages of Simulation.step per world in one call: on small batches
the calls and the Python around them, not the arithmetic, are what a step costs."""

from __future__ import annotations

import numpy as np

from ._numba import threaded
from .assignment import _assign_world, _distance_errors_of
from .structure import _nodes_of


@threaded
def nodes_assignment_errors(target, offset, node_pos, node_vel, node_dir, pose, node_mask, present, priority,
                            previous, hysteresis, assigned, error, first, stop):
    """Simulation.step after its events, per world first..stop-1: the nodes (node_motion) into
    node_pos, node_vel, node_dir (B, K, 2), the priority assignment (priority_assignment) into
    assigned (B, N) int64, and each robot's distance to its node (distance_error) into error
    (B, N) m. The same operations as those three kernels, so the same bits."""
    order, taken = np.empty(present.shape[1], np.int64), np.empty(node_mask.shape[1], np.bool_)
    for b in range(first, stop):
        _nodes_of(target, offset, node_pos, node_vel, node_dir, b)
        _assign_world(pose, node_pos, node_mask, present, priority, previous, hysteresis, assigned, order, taken, b)
        _distance_errors_of(pose, node_pos, assigned, error, b)
