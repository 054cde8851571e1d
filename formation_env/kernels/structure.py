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
def node_motion(target, distance, angle, pos, vel, direction, first, stop):
    """Node positions pos (B, K, 2) m, velocities vel (B, K, 2) m/s and heading directions
    direction (B, K, 2) (cos, sin), from the main target (B, 5) and the shape distance, angle
    (B, K), operation for operation as structure.node_states. Worlds first..stop-1."""
    k = distance.shape[1]
    for b in range(first, stop):
        x, y, th, v, om = target[b, 0], target[b, 1], target[b, 2], target[b, 3], target[b, 4]
        cos_th, sin_th = np.cos(th), np.sin(th)
        vc, vs = v * cos_th, v * sin_th
        for j in range(k):
            a = th + angle[b, j]
            c, s = np.cos(a), np.sin(a)
            d = distance[b, j]
            pos[b, j, 0], pos[b, j, 1] = x + d * c, y + d * s
            w = om * d
            vx, vy = vc - w * s, vs + w * c
            vel[b, j, 0], vel[b, j, 1] = vx, vy
            square = vx * vx + vy * vy
            if square > 1e-24:
                speed = np.sqrt(square)
                direction[b, j, 0], direction[b, j, 1] = vx / speed, vy / speed
            else:
                direction[b, j, 0], direction[b, j, 1] = cos_th, sin_th
