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
ONE_CELL = 16  # live nodes up to which the grid is a single cell (`node_grid`)
_SLACK = 1e-9  # m: a ring is left unseen only when it is this much farther than the best cost (rounding)
SCAN = 16  # a robot that has looked into more than (free nodes / SCAN) cells looks at every free node instead


# Rows of the work array of `serial_dictatorship` (`scratch`): robots in priority order; per node
# 1 if taken, its cell (-1: not live) and its place in MEMBERS; per cell its first member and its
# number of free nodes; the live nodes by cell, the free ones of a cell first; the free nodes in
# one list (LEFT) and each one's place in it (LEFT_AT).
ORDER, TAKEN, CELL, PLACE, START, FREE, MEMBERS, LEFT, LEFT_AT = range(9)


@jit
def scratch(n, k):
    """The (9, max(N, 3K + 2)) int64 work array of `serial_dictatorship` for n robots and k nodes
    (one array, indexed by row: a tuple of arrays would cost reference counting per world)."""
    return np.empty((9, max(n, 3 * k + 2)), np.int64)


class Grid(NamedTuple):
    """Square cells of side `size` m, gx x gy of them from (x0, y0) m; cell c = cy gx + cx holds
    the free nodes work[MEMBERS, work[START, c]:work[START, c] + work[FREE, c]]."""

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
def node_grid(node_xy, node_mask, work, b):
    """The `Grid` of world b's L live nodes (node_xy (B, K, 2) m, node_mask (B, K)) for
    `serial_dictatorship`, into work (TAKEN cleared, CELL,
    and a counting sort of the live nodes by cell, in node order: START, FREE, MEMBERS, PLACE). The
    cell side gives about one node per cell: sqrt(area / L) over their bounding box, at least
    its longer side / L (nodes on a line), so there are at most 3 L + 1 cells; up to ONE_CELL
    nodes one cell holds them all (a scan of every free node, as cheap as cells for so few)."""
    x0, y0, x1, y1, live = np.inf, np.inf, -np.inf, -np.inf, 0
    for j in range(node_mask.shape[1]):
        work[TAKEN, j], work[CELL, j] = 0, -1
        if node_mask[b, j]:
            x0, x1 = min(x0, node_xy[b, j, 0]), max(x1, node_xy[b, j, 0])
            y0, y1 = min(y0, node_xy[b, j, 1]), max(y1, node_xy[b, j, 1])
            live += 1
    w, h = x1 - x0, y1 - y0
    size = max(math.sqrt(w * h / live), max(w, h) / live) if live > ONE_CELL else max(w, h) + 1.0
    grid = Grid(x0, y0, size if size > 0.0 else 1.0, 1, 1)
    if live > ONE_CELL:
        gx, gy = _cell_of(grid, x1, y1)
        grid = Grid(x0, y0, grid.size, min(gx, 3 * live) + 1, min(gy, 3 * live) + 1)
    work[START, 0], work[FREE, 0] = 0, 0
    for c in range(1, grid.gx * grid.gy):
        work[FREE, c] = 0
    for j in range(node_mask.shape[1]):
        if node_mask[b, j]:
            cx, cy = _cell_of(grid, node_xy[b, j, 0], node_xy[b, j, 1]) if live > ONE_CELL else (0, 0)
            c = min(max(cy, 0), grid.gy - 1) * grid.gx + min(max(cx, 0), grid.gx - 1)
            work[CELL, j] = c
            work[FREE, c] += 1
    for c in range(grid.gx * grid.gy):
        work[START, c + 1] = work[START, c] + work[FREE, c]
        work[FREE, c] = 0
    live = 0
    for j in range(node_mask.shape[1]):
        if node_mask[b, j]:
            c = work[CELL, j]
            work[PLACE, j] = work[START, c] + work[FREE, c]
            work[MEMBERS, work[PLACE, j]] = j
            work[FREE, c] += 1
            work[LEFT, live], work[LEFT_AT, j] = j, live
            live += 1
    return grid


@jit
def _cost(x, y, node_x, node_y, previous, hysteresis):
    """Algorithm 1's cost (m) of the node at (node_x, node_y) for the robot at (x, y) m: the
    distance, `hysteresis` less if it is the robot's previous node (previous: bool)."""
    dx, dy = x - node_x, y - node_y
    return math.sqrt(dx * dx + dy * dy) - (hysteresis if hysteresis > 0.0 and previous else 0.0)


@jit
def serial_dictatorship(robot_xy, node_xy, grid, present, priority, previous, hysteresis, out, work, b):
    """The paper's Algorithm 1 in world b, into out (B, N) int64 (-1: no node): present robots,
    best priority (lowest value) first, take their nearest free node, ties to the lower node
    index; a robot's previous node counts `hysteresis` m nearer (against swap chatter between
    equidistant nodes). robot_xy (B, N, >= 2), node_xy (B, K, 2) m; grid: `node_grid` of world
    b's nodes into work (`scratch`); present (B, N) bool; priority, previous (B, N) int
    (priorities distinct among present robots). Whole arrays and b, not views of world b: a view
    costs a reference count each way, per world.

    Each robot looks at its previous node first, then at the rings of the node grid's cells
    (`node_grid`) around its own cell, outwards, until the next ring is farther than its best
    cost: before ring r every node unseen is at least (r - 1) cell sides away. Once it has looked
    into more than 1 / `SCAN` as many cells as there are free nodes (a late robot whose near nodes
    are taken, rings of empty cells around it), it looks at every free node instead. One loop that
    calls only on numbers: an array handed to a call costs a reference count each way, more
    than a small world's whole search (hence the grid is built by the caller)."""
    count = 0
    for i in range(present.shape[1]):  # present robots in priority order (insertion sort: O(N) when slots are in order)
        out[b, i] = -1
        if present[b, i]:
            pos = count
            while pos > 0 and priority[b, work[ORDER, pos - 1]] > priority[b, i]:
                work[ORDER, pos] = work[ORDER, pos - 1]
                pos -= 1
            work[ORDER, pos] = i
            count += 1
    left = work[START, grid.gx * grid.gy]  # live nodes
    for q in range(count if left > 0 else 0):
        i, best, best_cost = work[ORDER, q], -1, np.inf
        x, y, p = robot_xy[b, i, 0], robot_xy[b, i, 1], previous[b, i]
        if 0 <= p < node_xy.shape[1] and work[CELL, p] >= 0 and work[TAKEN, p] == 0:
            best, best_cost = p, _cost(x, y, node_xy[b, p, 0], node_xy[b, p, 1], True, hysteresis)
        # one cell: ring 0, at distance >= 0, is the whole grid wherever the robot is
        cx, cy = _cell_of(grid, x, y) if grid.gx * grid.gy > 1 else (0, 0)
        first = max(0, cx - (grid.gx - 1), -cx, cy - (grid.gy - 1), -cy)  # the nearest ring holding cells
        seen = 0  # cells looked into
        for r in range(first, max(cx, grid.gx - 1 - cx, cy, grid.gy - 1 - cy) + 1):
            if best >= 0 and max(r - 1, 0) * grid.size > best_cost + _SLACK:
                break
            if SCAN * seen > left:  # few free nodes for the cells already searched: look at each one
                for m in range(left):
                    j = work[LEFT, m]
                    cost = _cost(x, y, node_xy[b, j, 0], node_xy[b, j, 1], j == p, hysteresis)
                    if best < 0 or cost < best_cost or (cost == best_cost and j < best):
                        best, best_cost = j, cost
                break
            for ry in range(max(cy - r, 0), min(cy + r, grid.gy - 1) + 1):
                row = ry == cy - r or ry == cy + r  # a full row of the ring, else its two ends
                lo, hi = (max(cx - r, 0), min(cx + r, grid.gx - 1) + 1) if row else (0, 2)
                for t in range(lo, hi):
                    rx = t if row else cx - r + 2 * r * t
                    if 0 <= rx < grid.gx:
                        c = ry * grid.gx + rx
                        seen += 1
                        for m in range(work[START, c], work[START, c] + work[FREE, c]):
                            j = work[MEMBERS, m]
                            cost = _cost(x, y, node_xy[b, j, 0], node_xy[b, j, 1], j == p, hysteresis)
                            if best < 0 or cost < best_cost or (cost == best_cost and j < best):
                                best, best_cost = j, cost
        if best >= 0:  # best is taken: behind the free members of its cell
            out[b, i], work[TAKEN, best], c = best, 1, work[CELL, best]
            last = work[START, c] + work[FREE, c] - 1
            other = work[MEMBERS, last]
            work[MEMBERS, work[PLACE, best]], work[MEMBERS, last] = other, best
            work[PLACE, other], work[PLACE, best] = work[PLACE, best], last
            work[FREE, c] -= 1
            last = work[LEFT, left - 1]  # out of the free list, the last one in its place
            work[LEFT, work[LEFT_AT, best]], work[LEFT_AT, last] = last, work[LEFT_AT, best]
            left -= 1
            if left == 0:  # the rest keep -1
                break


@jit
def heard_dictatorship(dist, node_mask, present, priority, previous, hysteresis, out, order, taken, heard, known):
    """Algorithm 1 in one world with a communication range (docs/sensing.md), on dense dist
    (N, K) m: robot i treats as taken only the nodes it last heard the robots before it choose,
    heard (N, N) bool (robot i hears robot j now), known (N, N) int64 (the node i last heard j
    choose, -1 none; updated here); two robots may then take the same node. N x K by nature."""
    for r in range(_priority_order(present, priority, out, order)):
        i = order[r]
        taken[:] = False
        for q in range(r):
            j = order[q]
            if heard[i, j]:
                known[i, j] = out[j]
            if known[i, j] >= 0:
                taken[known[i, j]] = True
        out[i] = _nearest_free(dist, node_mask, previous, hysteresis, taken, i)


@jit
def _priority_order(present, priority, out, order):
    """The number of present (N,) robots, their indices into order (N,) best priority (lowest
    value) first (insertion sort: N is small); out (N,) set to -1."""
    count = 0
    for i in range(present.shape[0]):
        out[i] = -1
        if present[i]:
            pos = count
            while pos > 0 and priority[order[pos - 1]] > priority[i]:
                order[pos] = order[pos - 1]
                pos -= 1
            order[pos] = i
            count += 1
    return count


@jit
def _nearest_free(dist, node_mask, previous, hysteresis, taken, i):
    """Robot i's nearest node not taken (its previous node `hysteresis` m nearer; ties to the
    lower index), -1 if none."""
    best, best_cost = -1, np.inf
    for j in range(node_mask.shape[0]):
        if node_mask[j] and not taken[j]:
            cost = dist[i, j] - (hysteresis if hysteresis > 0.0 and previous[i] == j else 0.0)
            if best < 0 or cost < best_cost:
                best, best_cost = j, cost
    return best


@jit
def _priority_all(robot_xy, node_xy, node_mask, present, priority, previous, hysteresis, out):
    work = scratch(present.shape[1], node_mask.shape[1])
    for b in range(robot_xy.shape[0]):
        serial_dictatorship(robot_xy, node_xy, node_grid(node_xy, node_mask, work, b), present, priority, previous,
                            hysteresis, out, work, b)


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
