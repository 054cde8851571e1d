"""Target assignment: which robot follows which node of the virtual structure.

The functions take robot positions (B, N, 2) m (further columns, such as a pose's heading, are
ignored), node positions (B, K, 2) m, masks of present robots (B, N) and existing nodes (B, K),
and return the node index per robot (B, N) int, -1 for none; `optimal_assignment` takes the
distances (B, N, K) m of robot i to node k instead.

Algorithm 1 (`serial_dictatorship`) finds each robot's nearest free node in a k-d tree of the
nodes built once a step (`node_tree`), whose branches count their free nodes: a robot looks only
into branches that hold a free node and may hold one nearer than its best so far, so a step
costs O((N + K) log K) wherever the robots are (a robot within the hysteresis of its previous
node looks at no other), for the same assignment as the N x K distances of a dense pass.
"""

from __future__ import annotations

import math
from functools import lru_cache
from itertools import permutations

import numpy as np

from .jit import inline, jit

METHODS = ("priority", "optimal", "fixed")
_BRUTE_FORCE_MAX = 6  # up to 6! = 720 permutations the optimal matching is one numpy pass
LEAF = 12  # live nodes up to which a branch of the tree is not split (a small world's tree is one leaf)
_SLACK = 1e-9  # m: a branch is left unseen only when it is this much farther than the best cost (rounding)


# Rows of the int64 work array of `serial_dictatorship` (`scratch`): robots in priority order;
# per node 1 if taken and the branch (leaf) that holds it (-1: not live); the live nodes in the
# tree's order; per branch its first and past-the-last place in that order (first -1: no such
# branch) and its number of free nodes; the search's stack of branches.
ORDER, TAKEN, LEAF_OF, MEMBERS, FIRST, STOP, FREE, STACK = range(8)
_DEPTH = 64  # branches on the search's stack at most: each level down adds one, and trees are < 63 levels deep


@jit
def scratch(n, k):
    """The work arrays of `serial_dictatorship` for n robots and k nodes: (8, max(N, K + 1, 64))
    int64 (rows above) and (4, K + 1) m the branches' bounding boxes (x_lo, x_hi, y_lo, y_hi)."""
    return np.empty((8, max(n, k + 1, _DEPTH)), np.int64), np.empty((4, k + 1))


@jit
def _split(node_xy, members, lo, hi, axis, b):
    """Reorder members[lo:hi] (node indices of world b) so that the one at mid = (lo + hi) // 2
    has its coordinate `axis` at the median: none before it above, none after it below
    (Hoare's selection, in place)."""
    mid = (lo + hi) // 2
    lo, hi = lo, hi - 1
    while lo < hi:
        pivot = node_xy[b, members[(lo + hi) // 2], axis]
        i, j = lo, hi
        while i <= j:
            while node_xy[b, members[i], axis] < pivot:
                i += 1
            while node_xy[b, members[j], axis] > pivot:
                j -= 1
            if i <= j:
                members[i], members[j] = members[j], members[i]
                i += 1
                j -= 1
        if mid <= j:
            hi = j
        elif mid >= i:
            lo = i
        else:
            break


@jit
def node_tree(node_xy, node_mask, work, box, b):
    """The k-d tree of world b's live nodes (node_xy (B, K, 2) m, node_mask (B, K)) into the
    `scratch` arrays work and box, for `serial_dictatorship`: branch t (children 2t + 1 and
    2t + 2) holds work[MEMBERS, FIRST[t]:STOP[t]] and its bounding box, and is halved at the
    median of its longer side while it holds more than LEAF nodes. TAKEN and FREE cleared.
    Returns the number of live nodes."""
    live = 0
    for j in range(node_mask.shape[1]):
        work[TAKEN, j], work[LEAF_OF, j] = 0, -1
        if node_mask[b, j]:
            work[MEMBERS, live] = j
            live += 1
    branches = work.shape[1] if live > LEAF else 1
    for t in range(max(branches, 3)):  # the root's children too: a search reads them
        work[FIRST, t] = -1
    work[FIRST, 0], work[STOP, 0] = 0, live
    for t in range(branches):  # parents before children
        lo, hi = work[FIRST, t], work[STOP, t]
        if lo < 0:
            continue
        x0, x1, y0, y1 = np.inf, -np.inf, np.inf, -np.inf
        for m in range(lo, hi):
            j = work[MEMBERS, m]
            x0, x1 = min(x0, node_xy[b, j, 0]), max(x1, node_xy[b, j, 0])
            y0, y1 = min(y0, node_xy[b, j, 1]), max(y1, node_xy[b, j, 1])
        box[0, t], box[1, t], box[2, t], box[3, t] = x0, x1, y0, y1
        work[FREE, t] = hi - lo
        if hi - lo > LEAF:
            _split(node_xy, work[MEMBERS], lo, hi, 0 if x1 - x0 >= y1 - y0 else 1, b)
            mid = (lo + hi) // 2
            work[FIRST, 2 * t + 1], work[STOP, 2 * t + 1] = lo, mid
            work[FIRST, 2 * t + 2], work[STOP, 2 * t + 2] = mid, hi
        else:
            for m in range(lo, hi):
                work[LEAF_OF, work[MEMBERS, m]] = t
    return live


@jit
def _cost(x, y, node_x, node_y, previous, hysteresis):
    """Algorithm 1's cost (m) of the node at (node_x, node_y) for the robot at (x, y) m: the
    distance, `hysteresis` less if it is the robot's previous node (previous: bool)."""
    dx, dy = x - node_x, y - node_y
    return math.sqrt(dx * dx + dy * dy) - (hysteresis if hysteresis > 0.0 and previous else 0.0)


@inline
def _beyond(box, t, x, y, bound):
    """Whether every point of branch t's box is farther than bound m from (x, y) (a negative
    bound: anything is)."""
    dx = max(box[0, t] - x, x - box[1, t], 0.0)
    dy = max(box[2, t] - y, y - box[3, t], 0.0)
    return bound < 0.0 or dx * dx + dy * dy > bound * bound


@jit
def serial_dictatorship(robot_xy, node_xy, live, present, priority, previous, hysteresis, out, work, box, b):
    """The paper's Algorithm 1 in world b, into out (B, N) int64 (-1: no node): present robots,
    best priority (lowest value) first, take their nearest free node, ties to the lower node
    index; a robot's previous node counts `hysteresis` m nearer (against swap chatter between
    equidistant nodes). robot_xy (B, N, >= 2), node_xy (B, K, 2) m; live: the number of live
    nodes in the `node_tree` of world b in work and box (`scratch`); present (B, N) bool;
    priority, previous (B, N) int (priorities distinct among present robots). Whole arrays and
    b, not views of world b: a view costs a reference count each way, per world.

    Each robot starts from its previous node if it is free, then searches the tree depth first,
    the nearer child first, skipping branches with no free node or none nearer than its best
    cost; the node it takes leaves the free counts of its branches. One loop that calls only on
    numbers (and the boxes): an array handed to a call costs a reference count each way, more
    than a small world's whole search."""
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
    for q in range(min(count, live)):  # each takes one node: the rest keep -1
        i, best, best_cost = work[ORDER, q], -1, np.inf
        x, y, p = robot_xy[b, i, 0], robot_xy[b, i, 1], previous[b, i]
        if 0 <= p < node_xy.shape[1] and work[LEAF_OF, p] >= 0 and work[TAKEN, p] == 0:
            best, best_cost = p, _cost(x, y, node_xy[b, p, 0], node_xy[b, p, 1], True, hysteresis)
        work[STACK, 0], depth = 0, 1
        while depth > 0:
            depth -= 1
            t = work[STACK, depth]
            if work[FREE, t] == 0 or (best >= 0 and _beyond(box, t, x, y, best_cost + _SLACK)):
                continue
            near = 2 * t + 1
            if near < work.shape[1] and work[FIRST, near] >= 0:  # a split branch: both children, the nearer on top
                far = near + 1
                dx, dy = x - 0.5 * (box[0, far] + box[1, far]), y - 0.5 * (box[2, far] + box[3, far])
                ex, ey = x - 0.5 * (box[0, near] + box[1, near]), y - 0.5 * (box[2, near] + box[3, near])
                if dx * dx + dy * dy < ex * ex + ey * ey:
                    near, far = far, near
                work[STACK, depth], work[STACK, depth + 1] = far, near
                depth += 2
                continue
            for m in range(work[FIRST, t], work[STOP, t]):
                j = work[MEMBERS, m]
                if work[TAKEN, j] == 0:
                    cost = _cost(x, y, node_xy[b, j, 0], node_xy[b, j, 1], j == p, hysteresis)
                    if best < 0 or cost < best_cost or (cost == best_cost and j < best):
                        best, best_cost = j, cost
        out[b, i], work[TAKEN, best], t = best, 1, work[LEAF_OF, best]  # a free node is left: best >= 0
        while t >= 0:
            work[FREE, t] -= 1
            t = (t - 1) // 2 if t > 0 else -1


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
    work, box = scratch(present.shape[1], node_mask.shape[1])
    for b in range(robot_xy.shape[0]):
        live = node_tree(node_xy, node_mask, work, box, b)
        serial_dictatorship(robot_xy, node_xy, live, present, priority, previous, hysteresis, out, work, box, b)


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
