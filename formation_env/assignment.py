"""Target assignment: which robot follows which node of the virtual structure.

All functions take distances (B, N, K) m from robot i to node k, masks of present robots
(B, N) and existing nodes (B, K), and return the node index per robot (B, N) int, -1 for none.
"""

from __future__ import annotations

from itertools import permutations

import numpy as np

METHODS = ("priority", "optimal", "fixed")
_BRUTE_FORCE_MAX = 6  # up to 6! = 720 permutations the optimal matching is one numpy pass


def priority_assignment(dist, robot_mask, node_mask, priority, previous=None, hysteresis=0.0):
    """The paper's Algorithm 1: robots in priority order take their nearest node still free.

    priority (B, N) int, lower = higher priority (distinct among present robots). With
    `previous` (B, N) and `hysteresis` h (m), a robot keeps its previous node while that node
    is within h of its nearest free one (against swap chatter between equidistant nodes).

    Serial dictatorship equals the unique stable matching when every node ranks robots by the
    same priority, so it is computed here by deferred acceptance: all robots propose at once,
    each node keeps its best proposer, rejected robots propose to their next node. The loop is
    over proposal rounds (at most N), never over robots.
    """
    b, n, k = dist.shape
    cost = np.where(node_mask[:, None, :], dist, np.inf)
    if previous is not None and hysteresis > 0.0:
        keep = (previous >= 0) & robot_mask
        prev = np.clip(previous, 0, None)
        bi, ri = np.nonzero(keep)
        cost = cost.copy()
        cost[bi, ri, prev[bi, ri]] -= hysteresis
    # Ties go to the lower node index: argsort is stable.
    order = np.argsort(cost, axis=-1, kind="stable")
    n_choices = node_mask.sum(-1)[:, None]
    rank = np.where(robot_mask, priority, np.iinfo(np.int64).max).astype(np.int64)
    holder = np.full((b, k), -1, np.int64)
    assigned = np.full((b, n), -1, np.int64)
    pointer = np.zeros((b, n), np.int64)
    for _ in range(n * max(k, 1) + 1):
        free = robot_mask & (assigned < 0) & (pointer < n_choices)
        if not free.any():
            break
        choice = np.take_along_axis(order, np.minimum(pointer, k - 1)[..., None], axis=-1)
        proposal = free[..., None] & (choice == np.arange(k))  # (B,N,K)
        best_rank = np.where(proposal, rank[..., None], np.iinfo(np.int64).max).min(axis=1)
        holder_rank = np.where(holder >= 0, np.take_along_axis(rank, np.clip(holder, 0, None), 1), np.iinfo(np.int64).max)
        wins_node = best_rank < holder_rank  # (B,K)
        # Evict the holders that lost their node, seat the winners.
        evicted = wins_node & (holder >= 0)
        eb, ek = np.nonzero(evicted)
        assigned[eb, holder[eb, ek]] = -1
        pointer[eb, holder[eb, ek]] += 1
        winner = proposal & (rank[..., None] == best_rank[:, None, :]) & wins_node[:, None, :]
        wb, wr, wk = np.nonzero(winner)
        holder[wb, wk] = wr
        assigned[wb, wr] = wk
        lost = free & ~winner.any(-1)
        pointer += lost
    return assigned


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
        perms = np.array(list(permutations(range(size))))  # (P, size): robot i -> node perm[i]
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
