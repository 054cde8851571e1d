"""Kernels of the action scaling (Simulation.controls) and the reward (rewards.py)."""

from __future__ import annotations

import numpy as np

from ._numba import jit


@jit
def controls(actions, present, v_max, omega_max, allow_reverse, out):
    """Simulation.controls into out (B, N, 2): actions (B, N, 2) in [-1, 1] to (v m/s, omega
    rad/s), zero where present (B, N) is False."""
    controls_worlds(actions, present, v_max, omega_max, allow_reverse, out, 0, present.shape[0])


@jit
def controls_worlds(actions, present, v_max, omega_max, allow_reverse, out, first, stop):
    """`controls` for worlds first..stop-1."""
    half = 0.5 * v_max
    for b in range(first, stop):
        for i in range(present.shape[1]):
            a0, a1 = actions[b, i, 0], actions[b, i, 1]
            v = a0 * v_max if allow_reverse else (a0 + 1.0) * half
            w = a1 * omega_max
            out[b, i, 0] = v if present[b, i] else 0.0
            out[b, i, 1] = w if present[b, i] else 0.0


@jit
def action_bound(actions, present):
    """max |a| (>= 0) over the actions (B, N, 2) of present (B, N) slots; NaN if one is NaN."""
    a, live = actions.reshape(-1), present.reshape(-1)  # C-contiguous, as np.asarray gives them
    top, nan = 0.0, False
    for q in range(len(live)):  # no early exit, no branch: the loop vectorizes (2x faster)
        x0, x1 = abs(float(a[2 * q])), abs(float(a[2 * q + 1]))
        nan |= live[q] & ((x0 != x0) | (x1 != x1))
        x = max(x0, x1) if live[q] else 0.0
        top = x if x > top else top
    return np.nan if nan else top


@jit
def reward(weights, error, contacts, touching, controls, omega_max, precision_term, proximity_term, dt, per_second,
           counted, out):
    """`reward_worlds` over every world."""
    reward_worlds(weights, error, contacts, touching, controls, omega_max, precision_term, proximity_term, dt,
                  per_second, counted, out, 0, out.shape[0])


@jit
def reward_worlds(weights, error, contacts, touching, controls, omega_max, precision_term, proximity_term, dt,
                  per_second, counted, out, first, stop):
    """rewards.reward into out (B, N), operation for operation: weights (6,) = (distance,
    collision, contact, turning, precision, proximity); error (B, N) m; contacts (B, N, 3) int
    event counts (robot, obstacle, wall); touching (B, N) bool; controls (B, N, 2) (v m/s,
    omega rad/s); precision_term = where(has node, exp(-e / scale), 0) and proximity_term =
    clip(1 - gap / margin, 0, 1) (B, N), from numpy, read only when
    their weight is nonzero; counted (B, N): present or just terminated (others get 0). Worlds
    first..stop-1."""
    w_distance, w_collision, w_contact, w_turning, w_precision, w_proximity = (weights[0], weights[1], weights[2],
                                                                           weights[3], weights[4], weights[5])
    n = error.shape[1]
    for b in range(first, stop):
        for i in range(n):
            r = -w_distance * error[b, i]
            if w_collision:
                r = r - w_collision * (contacts[b, i, 0] + contacts[b, i, 1] + contacts[b, i, 2])
            if w_contact:
                r = r - w_contact * (1.0 if touching[b, i] else 0.0)
            if w_turning:
                r = r - w_turning * abs(controls[b, i, 1]) / omega_max
            if w_precision:
                r = r + w_precision * precision_term[b, i]
            if w_proximity:
                r = r - w_proximity * proximity_term[b, i]
            if per_second:
                r = r * dt
            out[b, i] = r if counted[b, i] else 0.0
