"""Kernels of the main target and node motion (structure.py)."""

from __future__ import annotations

import numpy as np

from ._numba import jit, threaded
from .world import _arc


@jit
def advance_targets(target, dt):
    """In place: each main target (B, 5) = (x, y, theta, v, omega) along its arc over dt s."""
    for b in range(target.shape[0]):
        _arc_of(target, dt, b)


@jit
def _arc_of(target, dt, b):
    """advance_targets for world b."""
    target[b, 0], target[b, 1], target[b, 2] = _arc(target[b, 0], target[b, 1], target[b, 2], target[b, 3],
                                                    target[b, 4], dt)


@jit
def _nodes_of(target, offset, pos, vel, direction, b):
    """node_motion for world b."""
    x, y, th, v, om = target[b, 0], target[b, 1], target[b, 2], target[b, 3], target[b, 4]
    c, s = np.cos(th), np.sin(th)
    for j in range(offset.shape[1]):
        rx = offset[b, j, 0] * c - offset[b, j, 1] * s
        ry = offset[b, j, 0] * s + offset[b, j, 1] * c
        pos[b, j, 0], pos[b, j, 1] = x + rx, y + ry
        vx, vy = v * c - om * ry, v * s + om * rx
        vel[b, j, 0], vel[b, j, 1] = vx, vy
        square = vx * vx + vy * vy
        if square > 1e-24:
            speed = np.sqrt(square)
            direction[b, j, 0], direction[b, j, 1] = vx / speed, vy / speed
        else:
            direction[b, j, 0], direction[b, j, 1] = c, s


@threaded
def node_motion(target, offset, pos, vel, direction, first, stop):
    """Node positions pos (B, K, 2) m, velocities vel (B, K, 2) m/s and heading directions
    direction (B, K, 2) (cos, sin), from the main target (B, 5) and the nodes' offsets in its
    frame (B, K, 2) m, operation for operation as structure.node_states. Worlds first..stop-1."""
    for b in range(first, stop):
        _nodes_of(target, offset, pos, vel, direction, b)
