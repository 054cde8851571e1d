"""Dynamical virtual structures: formation shapes (D_i, Phi_i) and the main target's motion.

A node i sits at distance D_i (m) and angle Phi_i (rad, from the main target's heading) from
the main target T:  p_i = p_T + D_i (cos(theta_T + Phi_i), sin(theta_T + Phi_i)).
Its velocity is the rigid-body one, v_T (cos theta_T, sin theta_T) + omega_T D_i
(-sin(theta_T + Phi_i), cos(theta_T + Phi_i)): the second term is the extra node velocity
that appears when the structure turns.
"""

from __future__ import annotations

import numpy as np

from . import kernels
from .world import integrate_unicycle, wrap_angle

SHAPES = ("line", "column", "triangle", "diamond", "wedge", "square", "polygon", "circle")
TRAJECTORIES = ("stationary", "line", "arc", "waypoints")
WAYPOINT_GAIN = 1.0  # 1/s: heading gain of the waypoint follower before the turn-rate bound
WAYPOINT_REACHED = 0.05  # m: a waypoint closer than this counts as passed


def shape_nodes(shape, num_nodes, spacing):
    """(D, Phi) arrays (K,) in m and rad for a named shape with `spacing` (m) between neighbours.

    triangle/diamond are the paper's: nodes at distance `spacing` in front, left, right (and
    behind for the diamond), so a triangle grows into a diamond without moving its nodes.
    line (abreast), column and wedge are centred on the main target; square has side `spacing`;
    polygon/circle puts `num_nodes` nodes on a circle around the target, neighbours `spacing` apart.
    """
    s = float(spacing)
    if shape == "triangle":
        offsets = [(s, 0.0), (0.0, s), (0.0, -s)]
    elif shape == "diamond":
        offsets = [(s, 0.0), (0.0, s), (0.0, -s), (-s, 0.0)]
    elif shape == "square":
        h = s / 2
        offsets = [(h, h), (h, -h), (-h, h), (-h, -h)]
    elif shape in ("polygon", "circle"):
        a = 2 * np.pi * np.arange(num_nodes) / num_nodes
        radius = s / (2 * np.sin(np.pi / num_nodes)) if num_nodes > 1 else 0.0
        offsets = list(zip(radius * np.cos(a), radius * np.sin(a)))
    elif shape in ("line", "column", "wedge"):
        k = np.arange(num_nodes, dtype=float)
        if shape == "line":
            offsets = [(0.0, y) for y in (k - k.mean()) * s]
        elif shape == "column":
            offsets = [(x, 0.0) for x in (k.mean() - k) * s]
        else:  # leader in front, then pairs left/right on two arms 30 deg off the heading
            rank = np.ceil(k / 2)
            side = np.where(k % 2 == 1, 1.0, -1.0) * (k > 0)
            xs, ys = -rank * s * np.cos(np.pi / 6), side * rank * s * np.sin(np.pi / 6)
            offsets = list(zip(xs - xs.mean(), ys))
    else:
        raise ValueError(f"unknown formation shape {shape!r}; expected one of {SHAPES} or custom nodes")
    xy = np.asarray(offsets, dtype=float)
    return np.hypot(xy[:, 0], xy[:, 1]), np.arctan2(xy[:, 1], xy[:, 0])


def node_offsets(distance, angle):
    """Node positions (..., K, 2) m in the main target's frame (x along its heading): the
    shape's (D_i cos Phi_i, D_i sin Phi_i) for distance D and angle Phi (..., K) m, rad."""
    out = np.empty((*np.shape(distance), 2))
    out[..., 0], out[..., 1] = distance * np.cos(angle), distance * np.sin(angle)
    return out


def node_states(target, offset):
    """Node positions (B, K, 2) m, velocities (B, K, 2) m/s and heading directions (B, K, 2)
    (cos, sin) of the heading.

    target (B, 5) = (x, y, theta, v, omega) of the main target; offset (B, K, 2) m: the nodes
    in its frame (`node_offsets`), turned by theta each step, so a step takes one cos and sin
    per world. A node heads along its velocity, v / |v|, or along theta_T when it does not
    move. The direction rather than the angle: what uses it (the observations) wants cos and
    sin of the heading relative to a robot's, which are then products and sums.
    """
    b, k = offset.shape[:2]
    pos, vel, direction = np.empty((b, k, 2)), np.empty((b, k, 2)), np.empty((b, k, 2))
    if kernels.enabled:
        kernels.node_motion(target, offset, pos, vel, direction, batch=(b, k))
        return pos, vel, direction
    x, y, th, v, om = (target[:, i, None] for i in range(5))
    c, s = np.cos(th), np.sin(th)
    rx = offset[..., 0] * c - offset[..., 1] * s  # the offset turned into the world frame
    ry = offset[..., 0] * s + offset[..., 1] * c
    pos[..., 0], pos[..., 1] = x + rx, y + ry
    vx, vy = v * c - om * ry, v * s + om * rx  # target velocity + omega x offset
    vel[..., 0], vel[..., 1] = vx, vy
    # |vel| > 1e-12 compared squared (no sqrt): only the boundary rounding can differ.
    square = vx * vx + vy * vy
    moving = square > 1e-24
    speed = np.sqrt(np.where(moving, square, 1.0))
    direction[..., 0] = np.where(moving, vx / speed, c)
    direction[..., 1] = np.where(moving, vy / speed, s)
    return pos, vel, direction


def target_turn_rate(target, waypoints, waypoint_index, is_waypoints, max_turn_rate):
    """Turn rate (B,) rad/s the main target applies over the coming step.

    For waypoint trajectories it steers toward the current waypoint with |omega| <= max_turn_rate;
    other trajectories keep their constant rate target[:, 4].
    """
    b = np.arange(len(target))
    goal = waypoints[b, np.minimum(waypoint_index, waypoints.shape[1] - 1)]
    bearing = np.arctan2(goal[:, 1] - target[:, 1], goal[:, 0] - target[:, 0])
    steer = np.clip(WAYPOINT_GAIN * wrap_angle(bearing - target[:, 2]), -max_turn_rate, max_turn_rate)
    done = waypoint_index >= waypoints.shape[1]
    return np.where(is_waypoints & ~done, steer, np.where(is_waypoints, 0.0, target[:, 4]))


def advance_target(target, waypoints, waypoint_index, is_waypoints, max_turn_rate, dt, follow=None):
    """Move the main target (B, 5) in place over dt along its trajectory; updates waypoint_index.

    The pose follows an exact arc at the step's (v, omega); for waypoint trajectories omega is
    re-chosen at the start of each step (see `target_turn_rate`) and after the last waypoint
    the target carries straight on. follow: is_waypoints.any(), if the caller knows it.
    """
    follow = is_waypoints.any() if follow is None else follow
    if follow:  # otherwise every world keeps its constant rate target[:, 4]
        target[:, 4] = target_turn_rate(target, waypoints, waypoint_index, is_waypoints, max_turn_rate)
    if kernels.enabled:
        kernels.advance_targets(target, dt)
    else:
        target[:, :3] = integrate_unicycle(target[:, :3], target[:, 3], target[:, 4], dt)
    if follow:
        b = np.arange(len(target))
        goal = waypoints[b, np.minimum(waypoint_index, waypoints.shape[1] - 1)]
        reached = np.hypot(*(goal - target[:, :2]).T) < WAYPOINT_REACHED
        waypoint_index += (is_waypoints & reached & (waypoint_index < waypoints.shape[1])).astype(
            waypoint_index.dtype
        )
        target[:, 4] = target_turn_rate(target, waypoints, waypoint_index, is_waypoints, max_turn_rate)
