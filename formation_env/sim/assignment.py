"""Target assignment: which robot follows which node of the virtual structure.

The functions take robot positions (B, N, 2) m (further columns, such as a pose's heading, are
ignored), node positions (B, K, 2) m, masks of present robots (B, N) and existing nodes (B, K),
and return the node index per robot (B, N) int, -1 for none; `optimal_assignment` takes the
distances (B, N, K) m of robot i to node k instead.

Algorithm 1 (`serial_dictatorship`) looks for each robot's nearest free node in a grid of the
nodes, ring of cells by ring outwards, and stops as soon as no node left unseen can be nearer: a
robot within the hysteresis of its previous node looks at no other, so a settled formation costs
O(N + K) per step instead of the N x K distances of a dense pass, for the same assignment.
"""

from __future__ import annotations

import math
from functools import lru_cache
from itertools import permutations
from typing import NamedTuple

import numpy as np

from .jit import jit

METHODS = ("priority", "optimal", "fixed")
_BRUTE_FORCE_MAX = 6  # up to 6! = 720 permutations the optimal matching is one numpy pass
_SLACK = 1e-9  # m: a ring is left unseen only when it is this much farther than the best cost (rounding)


class Scratch(NamedTuple):
    """Work arrays of `serial_dictatorship` for N robots and K nodes (`scratch`), int64 unless
    said: order (N,) robots by priority; taken (K,) bool; the node grid's cell (K,) of each node,
    cell starts (3K + 2,), free counts (3K + 1,), members (K,) and each node's place in members (K,)."""

    order: np.ndarray
    taken: np.ndarray
    cell: np.ndarray
    start: np.ndarray
    free: np.ndarray
    members: np.ndarray
    place: np.ndarray


@jit
def scratch(n, k):
    """`Scratch` for n robots and k nodes."""
    return Scratch(np.empty(n, np.int64), np.empty(k, np.bool_), np.empty(k, np.int64), np.empty(3 * k + 2, np.int64),
                   np.empty(3 * k + 1, np.int64), np.empty(k, np.int64), np.empty(k, np.int64))


class Grid(NamedTuple):
    """Square cells of side `size` m, gx x gy of them from (x0, y0) m; cell c = cy gx + cx holds
    the free nodes members[start[c]:start[c] + free[c]] (`Scratch`)."""

    x0: float
    y0: float
    size: float
    gx: int
    gy: int


@jit
def _cell_of(grid, x, y):
    """(cx, cy) of the cell holding (x, y) m, unclipped (a robot may lie outside the grid)."""
    return int(math.floor((x - grid.x0) / grid.size)), int(math.floor((y - grid.y0) / grid.size))


@jit
def _build_grid(node_xy, node_mask, sc):
    """The `Grid` of the live nodes, into `Scratch` sc (taken cleared), and how many there are.
    The cell side gives about one node per cell: sqrt(area / L) for L nodes over their bounding
    box, at least its longer side / L (nodes on a line), so there are at most 3 L + 1 cells."""
    x0, y0, x1, y1, live = np.inf, np.inf, -np.inf, -np.inf, 0
    for j in range(node_mask.shape[0]):
        sc.taken[j], sc.cell[j] = False, -1  # cell -1: not a live node
        if node_mask[j]:
            x0, x1 = min(x0, node_xy[j, 0]), max(x1, node_xy[j, 0])
            y0, y1 = min(y0, node_xy[j, 1]), max(y1, node_xy[j, 1])
            live += 1
    if live == 0:
        return Grid(0.0, 0.0, 1.0, 1, 1), 0
    w, h = x1 - x0, y1 - y0
    size = max(math.sqrt(w * h / live), max(w, h) / live)
    grid = Grid(x0, y0, size if size > 0.0 else 1.0, 1, 1)
    gx, gy = _cell_of(grid, x1, y1)
    grid = Grid(x0, y0, grid.size, min(gx, 3 * live) + 1, min(gy, 3 * live) + 1)
    cells = grid.gx * grid.gy
    sc.free[:cells] = 0
    for j in range(node_mask.shape[0]):
        if node_mask[j]:
            cx, cy = _cell_of(grid, node_xy[j, 0], node_xy[j, 1])
            c = min(max(cy, 0), grid.gy - 1) * grid.gx + min(max(cx, 0), grid.gx - 1)
            sc.cell[j] = c
            sc.free[c] += 1
    sc.start[0] = 0
    for c in range(cells):
        sc.start[c + 1] = sc.start[c] + sc.free[c]
        sc.free[c] = 0
    for j in range(node_mask.shape[0]):  # members of a cell in node order
        if node_mask[j]:
            c = sc.cell[j]
            sc.place[j] = sc.start[c] + sc.free[c]
            sc.members[sc.place[j]] = j
            sc.free[c] += 1
    return grid, live


@jit
def _take(j, sc):
    """Mark node j taken and move it behind the free members of its cell."""
    sc.taken[j] = True
    c = sc.cell[j]
    last = sc.start[c] + sc.free[c] - 1
    other = sc.members[last]
    sc.members[sc.place[j]], sc.members[last] = other, j
    sc.place[other], sc.place[j] = sc.place[j], last
    sc.free[c] -= 1


@jit
def _cost(robot_xy, node_xy, i, j, previous, hysteresis):
    """Algorithm 1's cost (m) of node j for robot i: the distance, `hysteresis` less for its previous node."""
    dx, dy = robot_xy[i, 0] - node_xy[j, 0], robot_xy[i, 1] - node_xy[j, 1]
    return math.sqrt(dx * dx + dy * dy) - (hysteresis if hysteresis > 0.0 and previous[i] == j else 0.0)


@jit
def _scan_cell(robot_xy, node_xy, i, previous, hysteresis, sc, c, best, best_cost):
    """(best, best_cost) after the free nodes of cell c: the lowest cost, ties to the lower node index."""
    for m in range(sc.start[c], sc.start[c] + sc.free[c]):
        j = sc.members[m]
        cost = _cost(robot_xy, node_xy, i, j, previous, hysteresis)
        if best < 0 or cost < best_cost or (cost == best_cost and j < best):
            best, best_cost = j, cost
    return best, best_cost


@jit
def _nearest_free(robot_xy, node_xy, i, previous, hysteresis, sc, grid):
    """Robot i's node in Algorithm 1: the free node of least `_cost`, ties to the lower index (-1
    if none is free). Rings of cells around the robot's cell, outwards; before ring r every node
    unseen is at least (r - 1) size away, so the search ends once that exceeds the best cost. The
    previous node, looked at first, often ends it before any ring."""
    best, best_cost = -1, np.inf
    p = previous[i]
    if 0 <= p < sc.taken.shape[0] and sc.cell[p] >= 0 and not sc.taken[p]:
        best, best_cost = p, _cost(robot_xy, node_xy, i, p, previous, hysteresis)
    cx, cy = _cell_of(grid, robot_xy[i, 0], robot_xy[i, 1])
    first = max(0, cx - (grid.gx - 1), -cx, cy - (grid.gy - 1), -cy)  # the nearest ring holding cells
    last = max(cx, grid.gx - 1 - cx, cy, grid.gy - 1 - cy)  # the farthest
    for r in range(first, last + 1):
        if best >= 0 and max(r - 1, 0) * grid.size > best_cost + _SLACK:
            break
        for y in range(max(cy - r, 0), min(cy + r, grid.gy - 1) + 1):
            if y == cy - r or y == cy + r:  # a full row of the ring
                for x in range(max(cx - r, 0), min(cx + r, grid.gx - 1) + 1):
                    best, best_cost = _scan_cell(robot_xy, node_xy, i, previous, hysteresis, sc, y * grid.gx + x,
                                                 best, best_cost)
            else:  # its two ends
                for x in (cx - r, cx + r):
                    if 0 <= x < grid.gx:
                        best, best_cost = _scan_cell(robot_xy, node_xy, i, previous, hysteresis, sc,
                                                     y * grid.gx + x, best, best_cost)
    return best


@jit
def serial_dictatorship(robot_xy, node_xy, node_mask, present, priority, previous, hysteresis, out, sc):
    """The paper's Algorithm 1 in one world, into out (N,) int64 (-1: no node): present robots,
    best priority (lowest value) first, take their nearest free node, ties to the lower node
    index; a robot's previous node counts `hysteresis` m nearer (against swap chatter between
    equidistant nodes). robot_xy (N, >= 2), node_xy (K, 2) m; node_mask (K,), present (N,)
    bool; priority, previous (N,) int (priorities distinct among present robots); sc `Scratch`."""
    n = present.shape[0]
    count = 0
    for i in range(n):  # present robots in priority order (insertion sort: O(N) when slots are in order)
        out[i] = -1
        if present[i]:
            pos = count
            while pos > 0 and priority[sc.order[pos - 1]] > priority[i]:
                sc.order[pos] = sc.order[pos - 1]
                pos -= 1
            sc.order[pos] = i
            count += 1
    grid, left = _build_grid(node_xy, node_mask, sc)
    for r in range(count):
        if left == 0:  # the rest keep -1
            break
        i = sc.order[r]
        best = _nearest_free(robot_xy, node_xy, i, previous, hysteresis, sc, grid)
        if best >= 0:
            out[i] = best
            _take(best, sc)
            left -= 1


@jit
def _priority_all(robot_xy, node_xy, node_mask, present, priority, previous, hysteresis, out):
    sc = scratch(present.shape[1], node_mask.shape[1])
    for b in range(robot_xy.shape[0]):
        serial_dictatorship(robot_xy[b], node_xy[b], node_mask[b], present[b], priority[b], previous[b], hysteresis,
                            out[b], sc)


def priority_assignment(robot_xy, node_xy, robot_mask, node_mask, priority, previous=None, hysteresis=0.0):
    """`serial_dictatorship` in every world: robot_xy (B, N, >= 2), node_xy (B, K, 2) m,
    robot_mask (B, N), node_mask (B, K), priority (B, N) int (lower = higher priority), previous
    (B, N) or None. Returns (B, N) int64."""
    b, n = np.shape(robot_mask)
    previous = np.full((b, n), -1, np.int64) if previous is None else np.asarray(previous, np.int64)
    out = np.empty((b, n), np.int64)
    _priority_all(np.ascontiguousarray(robot_xy, float), np.ascontiguousarray(node_xy, float),
                  np.asarray(node_mask, bool), np.asarray(robot_mask, bool), np.asarray(priority, np.int64), previous,
                  float(hysteresis), out)
    return out


def distances(robot_xy, node_xy):
    """(B, N, K) m from robot i (robot_xy (B, N, >= 2) m) to node k (node_xy (B, K, 2) m)."""
    d = np.asarray(robot_xy)[:, :, None, :2] - np.asarray(node_xy)[:, None, :, :]
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])


def optimal_assignment(dist, robot_mask, node_mask):
    """Minimum total distance matching of present robots to existing nodes (B, N) int.

    When robots outnumber nodes the matching leaves the robots that would add most cost
    unassigned. Small problems are solved by enumerating permutations for all worlds at once,
    larger ones with scipy's Hungarian solver world by world.
    """
    b, n, k = dist.shape
    out = np.full((b, n), -1, np.int64)
    big = 1e9  # finite stand-in for "not allowed" so sums stay comparable
    cost = np.where(robot_mask[:, :, None] & node_mask[:, None, :], dist, big)
    if max(n, k) <= _BRUTE_FORCE_MAX:
        size = max(n, k)
        padded = np.full((b, size, size), big)
        padded[:, :n, :k] = cost
        padded[:, n:, :] = 0.0  # dummy robots
        padded[:, :n, k:] = big / 2  # dummy nodes: unassigned, cheaper than a forbidden pair
        perms = _permutations(size)  # (P, size): robot i -> node perm[i]
        totals = padded[:, np.arange(size), perms].sum(-1)  # (B, P)
        best = perms[np.argmin(totals, axis=1)][:, :n]
    else:
        from scipy.optimize import linear_sum_assignment

        best = np.full((b, n), -1, np.int64)
        for w in range(b):
            rows, cols = linear_sum_assignment(cost[w])
            best[w, rows] = cols
    ok = (best >= 0) & (best < k)
    valid = ok & robot_mask & np.take_along_axis(node_mask, np.clip(best, 0, k - 1), 1)
    out[valid] = best[valid]
    return out


@lru_cache(maxsize=None)
def _permutations(size):
    """Every permutation of range(size) as a read-only (size!, size) array (built once)."""
    perms = np.array(list(permutations(range(size))))
    perms.flags.writeable = False
    return perms


def fixed_assignment(robot_mask, node_mask):
    """Robot slot i follows node i when both exist (B, N) int."""
    b, n = robot_mask.shape
    k = node_mask.shape[1]
    idx = np.broadcast_to(np.arange(n), (b, n))
    has = robot_mask & (idx < k)
    has &= np.take_along_axis(node_mask, np.minimum(idx, k - 1), 1)
    return np.where(has, idx, -1)


def assign(method, robot_xy, node_xy, robot_mask, node_mask, priority, previous=None, hysteresis=0.0):
    """Dispatch to the assignment `method` in METHODS; shapes as in the module docstring."""
    if method == "priority":
        return priority_assignment(robot_xy, node_xy, robot_mask, node_mask, priority, previous, hysteresis)
    if method == "optimal":
        return optimal_assignment(distances(robot_xy, node_xy), robot_mask, node_mask)
    if method == "fixed":
        return fixed_assignment(robot_mask, node_mask)
    raise ValueError(f"unknown assignment method {method!r}; expected one of {METHODS}")
