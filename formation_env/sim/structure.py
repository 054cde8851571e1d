"""Dynamical virtual structures: formation shapes (D_i, Phi_i) and the main target's motion.

A node i sits at distance D_i (m) and angle Phi_i (rad, from the main target's heading) from
the main target T:  p_i = p_T + D_i (cos(theta_T + Phi_i), sin(theta_T + Phi_i)).
Its velocity is the rigid-body one, v_T (cos theta_T, sin theta_T) + omega_T D_i
(-sin(theta_T + Phi_i), cos(theta_T + Phi_i)): the second term is the extra node velocity
that appears when the structure turns.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .jit import arc, jit
from .world import wrap_angle

SHAPES = ("line", "column", "triangle", "diamond", "wedge", "square", "polygon", "circle", "grid")
TRAJECTORIES = ("stationary", "line", "arc", "waypoints")
WAYPOINT_GAIN = 1.0  # 1/s: heading gain of the waypoint follower before the turn-rate bound
WAYPOINT_REACHED = 0.05  # m: a waypoint closer than this counts as passed


def shape_nodes(shape, num_nodes, spacing):
    """(D, Phi) arrays (K,) in m and rad for a named shape with `spacing` (m) between neighbours.

    triangle/diamond are the paper's: nodes at distance `spacing` in front, left, right (and
    behind for the diamond), so a triangle grows into a diamond without moving its nodes.
    line (abreast), column and wedge are centred on the main target; square has side `spacing`;
    polygon/circle puts `num_nodes` nodes on a circle around the target, neighbours `spacing` apart.
    grid (a swarm's block, `_grid`) fills rows of ceil(sqrt(K)) nodes, `spacing` apart both ways.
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
    elif shape == "grid":
        offsets = _grid(num_nodes, s)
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


def _grid(num_nodes, s):
    """(x, y) m of K = num_nodes nodes in rows of c = ceil(sqrt(K)) across the heading, s apart
    both ways: node i in row r = i // c (row 0 in front) at x_i = s ((R - 1) / 2 - r), R the
    number of rows, and at y_i = s ((m_r - 1) / 2 - i % c) across it, m_r the nodes in its row
    (a short last row is centred too), so D_i = |(x_i, y_i)|, Phi_i = atan2(y_i, x_i)."""
    cols = max(math.ceil(math.sqrt(num_nodes)), 1)
    rows = -(-num_nodes // cols)
    i = np.arange(num_nodes)
    row, col = i // cols, i % cols
    in_row = np.minimum(num_nodes - row * cols, cols)
    return list(zip(s * ((rows - 1) / 2 - row), s * ((in_row - 1) / 2 - col)))


def node_offsets(distance, angle):
    """Node positions (..., K, 2) m in the main target's frame (x along its heading): the
    shape's (D_i cos Phi_i, D_i sin Phi_i) for distance D and angle Phi (..., K) m, rad."""
    out = np.empty((*np.shape(distance), 2))
    out[..., 0], out[..., 1] = distance * np.cos(angle), distance * np.sin(angle)
    return out


class Nodes(NamedTuple):
    """The nodes of B worlds: pos (B, K, 2) m, vel (B, K, 2) m/s, dir (B, K, 2) (cos, sin) of
    each node's heading."""

    pos: np.ndarray
    vel: np.ndarray
    dir: np.ndarray

    @classmethod
    def empty(cls, b, k):
        """Uninitialized nodes of b worlds of k nodes (views of one (3, b, k, 2) block)."""
        block = np.empty((3, b, k, 2))
        return cls(block[0], block[1], block[2])


@jit
def move_target(target, dt, b):
    """The main target (B, 5) = (x, y, theta, v, omega) of world b along its arc over dt s."""
    target[b, 0], target[b, 1], target[b, 2] = arc(target[b, 0], target[b, 1], target[b, 2], target[b, 3],
                                                   target[b, 4], dt)


@jit
def place_nodes(target, offset, nodes, b):
    """Nodes of world b from the main target (B, 5) and the offsets (B, K, 2) m in its frame: the
    offset turned by theta_T, the rigid-body velocity v_T + omega_T x offset, and the heading
    along that velocity (along theta_T when the node does not move, |v| <= 1e-12 m/s)."""
    x, y, th, v, om = target[b, 0], target[b, 1], target[b, 2], target[b, 3], target[b, 4]
    c, s = math.cos(th), math.sin(th)
    for j in range(offset.shape[1]):
        rx = offset[b, j, 0] * c - offset[b, j, 1] * s
        ry = offset[b, j, 0] * s + offset[b, j, 1] * c
        nodes.pos[b, j, 0], nodes.pos[b, j, 1] = x + rx, y + ry
        vx, vy = v * c - om * ry, v * s + om * rx
        nodes.vel[b, j, 0], nodes.vel[b, j, 1] = vx, vy
        square = vx * vx + vy * vy
        if square > 1e-24:
            speed = math.sqrt(square)
            nodes.dir[b, j, 0], nodes.dir[b, j, 1] = vx / speed, vy / speed
        else:
            nodes.dir[b, j, 0], nodes.dir[b, j, 1] = c, s


@jit
def nodes_of(t):
    """t (`Nodes`, its `plain` tuple or the (3, B, K, 2) block of pos, vel, dir) as `Nodes`."""
    return Nodes(t[0], t[1], t[2])


@jit
def _place_all(target, offset, nodes):
    nodes = nodes_of(nodes)
    for b in range(target.shape[0]):
        place_nodes(target, offset, nodes, b)


@jit
def _move_all(target, dt):
    for b in range(target.shape[0]):
        move_target(target, dt, b)


def node_states(target, offset):
    """`Nodes` (B, K) of main targets (B, 5) = (x, y, theta, v, omega) and node offsets
    (B, K, 2) m in their frames (`node_offsets`); see `place_nodes`."""
    nodes = Nodes.empty(*offset.shape[:2])
    _place_all(target, offset, tuple(nodes))
    return nodes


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
    _move_all(target, dt)
    if follow:
        b = np.arange(len(target))
        goal = waypoints[b, np.minimum(waypoint_index, waypoints.shape[1] - 1)]
        reached = np.hypot(*(goal - target[:, :2]).T) < WAYPOINT_REACHED
        waypoint_index += (is_waypoints & reached & (waypoint_index < waypoints.shape[1])).astype(
            waypoint_index.dtype
        )
        target[:, 4] = target_turn_rate(target, waypoints, waypoint_index, is_waypoints, max_turn_rate)
