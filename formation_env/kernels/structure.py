"""Kernels of the main target and node motion (structure.py)."""

from __future__ import annotations

import numpy as np

from ._numba import jit, threaded
from .world import _arc


@jit
def advance_targets(target, dt):
    """In place: each main target (B, 5) = (x, y, theta, v, omega) along its arc over dt s."""
    for b in range(target.shape[0]):
        target[b, 0], target[b, 1], target[b, 2] = _arc(target[b, 0], target[b, 1], target[b, 2], target[b, 3],
                                                        target[b, 4], dt)


@threaded
def node_motion(target, distance, angle, pos, vel, moving, first, stop):
    """Node positions pos (B, K, 2) m, velocities vel (B, K, 2) m/s and whether each moves
    (B, K) bool, from the main target (B, 5) and the shape distance, angle (B, K), operation
    for operation as structure.node_states (whose headings need numpy's arctan2). Worlds
    first..stop-1."""
    k = distance.shape[1]
    for b in range(first, stop):
        x, y, th, v, om = target[b, 0], target[b, 1], target[b, 2], target[b, 3], target[b, 4]
        vc, vs = v * np.cos(th), v * np.sin(th)
        for j in range(k):
            a = th + angle[b, j]
            c, s = np.cos(a), np.sin(a)
            d = distance[b, j]
            pos[b, j, 0], pos[b, j, 1] = x + d * c, y + d * s
            w = om * d
            vx, vy = vc - w * s, vs + w * c
            vel[b, j, 0], vel[b, j, 1] = vx, vy
            moving[b, j] = vx * vx + vy * vy > 1e-24
