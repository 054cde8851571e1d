"""Target assignment: which robot follows which node of the virtual structure.

All functions take distances (B, N, K) m from robot i to node k, masks of present robots
(B, N) and existing nodes (B, K), and return the node index per robot (B, N) int, -1 for none.
"""

from __future__ import annotations

from functools import lru_cache
from itertools import permutations

import numpy as np

from .jit import jit

METHODS = ("priority", "optimal", "fixed")
_BRUTE_FORCE_MAX = 6  # up to 6! = 720 permutations the optimal matching is one numpy pass


@jit
def serial_dictatorship(dist, node_mask, present, priority, previous, hysteresis, out, order, taken):
    """The paper's Algorithm 1 in one world, into out (N,) int64 (-1: no node): present robots,
    best priority (lowest value) first, take their nearest free node, ties to the lower node
    index; a robot's previous node counts `hysteresis` m nearer (against swap chatter between
    equidistant nodes). dist (N, K) m robot to node; node_mask (K,), present (N,) bool;
    priority, previous (N,) int (priorities distinct among present robots); order (N,) int64
    and taken (K,) bool are scratch."""
    count = _priority_order(present, priority, out, order)
    taken[:] = False
    for r in range(count):
        i = order[r]
        best = _nearest_free(dist, node_mask, previous, hysteresis, taken, i)
        if best >= 0:
            out[i] = best
            taken[best] = True


@jit
def heard_dictatorship(dist, node_mask, present, priority, previous, hysteresis, out, order, taken, heard, known):
    """`serial_dictatorship` with a communication range (docs/sensing.md): robot i treats as
    taken only the nodes it last heard the robots before it choose, heard (N, N) bool (robot i
    hears robot j now) and known (N, N) int64 (the node i last heard j choose, -1 none; updated
    here); two robots may then take the same node."""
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
def _priority_all(dist, node_mask, present, priority, previous, hysteresis, out):
    order, taken = np.empty(present.shape[1], np.int64), np.empty(node_mask.shape[1], np.bool_)
    for b in range(dist.shape[0]):
        serial_dictatorship(dist[b], node_mask[b], present[b], priority[b], previous[b], hysteresis, out[b], order,
                            taken)


def priority_assignment(dist, robot_mask, node_mask, priority, previous=None, hysteresis=0.0):
    """`serial_dictatorship` in every world: dist (B, N, K) m, robot_mask (B, N), node_mask
    (B, K), priority (B, N) int (lower = higher priority), previous (B, N) or None. Returns
    (B, N) int64."""
    b, n, _ = np.shape(dist)
    previous = np.full((b, n), -1, np.int64) if previous is None else np.asarray(previous, np.int64)
    out = np.empty((b, n), np.int64)
    _priority_all(np.ascontiguousarray(dist, float), np.asarray(node_mask, bool), np.asarray(robot_mask, bool),
                  np.asarray(priority, np.int64), previous, float(hysteresis), out)
    return out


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


def assign(method, dist, robot_mask, node_mask, priority, previous=None, hysteresis=0.0):
    """Dispatch to the assignment `method` in METHODS; shapes as in the module docstring."""
    if method == "priority":
        return priority_assignment(dist, robot_mask, node_mask, priority, previous, hysteresis)
    if method == "optimal":
        return optimal_assignment(dist, robot_mask, node_mask)
    if method == "fixed":
        return fixed_assignment(robot_mask, node_mask)
    raise ValueError(f"unknown assignment method {method!r}; expected one of {METHODS}")
