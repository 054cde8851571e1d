"""Target assignment: which robot follows which node of the virtual structure.

All functions take distances (B, N, K) m from robot i to node k, masks of present robots
(B, N) and existing nodes (B, K), and return the node index per robot (B, N) int, -1 for none.
"""

from __future__ import annotations

from functools import lru_cache
from itertools import permutations

import numpy as np

METHODS = ("priority", "optimal", "fixed")
_BRUTE_FORCE_MAX = 6  # up to 6! = 720 permutations the optimal matching is one numpy pass


_NO_RANK = np.iinfo(np.int64).max


def priority_assignment(dist, robot_mask, node_mask, priority, previous=None, hysteresis=0.0):
    """The paper's Algorithm 1: robots in priority order take their nearest node still free.

    priority (B, N) int, lower = higher priority (distinct among present robots). With
    `previous` (B, N) and `hysteresis` h (m), a robot keeps its previous node while that node
    is within h of its nearest free one (against swap chatter between equidistant nodes).

    Serial dictatorship equals the unique stable matching when every node ranks robots by the
    same priority, so it is computed here by deferred acceptance: all robots propose at once,
    each node keeps its best proposer, rejected robots propose to their next node. The loop is
    over proposal rounds, never over robots.

    Because that stable matching is unique, a `previous` assignment that is still stable under
    the new distances *is* the answer: worlds where it is (most worlds on most steps) skip
    deferred acceptance, which then runs only on the others.
    """
    if previous is None:
        b, n, k = dist.shape
        cost = np.where(node_mask[:, None, :], dist, np.inf)
        rank = np.where(robot_mask, priority, _NO_RANK).astype(np.int64)
        return _deferred_acceptance(cost, robot_mask, node_mask, rank)
    # Batch-last (N, K, B) from here on: numpy's inner loops then run over the B worlds. A
    # Simulation passes a transposed view of batch-last distances, so this is not a copy.
    d = np.ascontiguousarray(np.asarray(dist, float).transpose(1, 2, 0))
    n, k, b = d.shape
    a = np.asarray(previous).T  # (N, B)
    present = robot_mask.T
    world = np.arange(b)
    node_flat = np.maximum(a, 0) * b + world  # (N, B) index into (K, B) arrays
    if hysteresis > 0.0:
        keep = (a >= 0) & present
        held = (a[:, None, :] == np.arange(k)[:, None]) & keep[:, None, :]
        cost = d - hysteresis * held  # subtracting 0.0 elsewhere leaves d bit-for-bit unchanged
    else:
        cost = d.copy()
    if not node_mask.all():
        cost[np.broadcast_to(~node_mask.T[None], cost.shape)] = np.inf
    rank = np.where(present, np.asarray(priority).T, _NO_RANK).astype(np.int64)  # (N, B)
    candidate = np.where((a >= 0) & present & node_mask.T.ravel()[node_flat], a, -1)
    first = _first_blocked(cost, present, rank, candidate, node_flat)
    unstable = first < _NO_RANK
    if unstable.any():
        # Robots ranked better than the first one in a blocking pair already hold their final
        # node (see _first_blocked): keep them and their nodes, match the others afresh.
        w = np.flatnonzero(unstable)
        sub = np.ascontiguousarray(cost[..., w].transpose(2, 0, 1))  # (W, N, K)
        rank_w, cand_w = rank[:, w].T, candidate[:, w].T
        keep = robot_mask[w] & (rank_w < first[w, None]) & (cand_w >= 0)
        taken = np.zeros((len(w), k), bool)
        kb, kr = np.nonzero(keep)
        taken[kb, cand_w[kb, kr]] = True
        sub[np.broadcast_to(taken[:, None, :], sub.shape)] = np.inf
        redo = _deferred_acceptance(sub, robot_mask[w] & ~keep, node_mask[w] & ~taken, rank_w)
        candidate[:, w] = np.where(keep, cand_w, redo).T
    return np.ascontiguousarray(candidate.T)


def _first_blocked(cost, present, rank, assigned, node_flat):
    """Per world (B,): the best rank of a robot in a blocking pair of `assigned`, _NO_RANK when
    it is stable (then it is the answer), -1 when it is not even a matching. Batch-last inputs:
    cost (N, K, B), present, rank, assigned (N, B), node_flat (N, B) = node * B + world.

    A pair (robot i, node k) blocks when i is present, prefers k to its node (lower cost, ties
    to the lower node index, as the stable argsort orders them; any node beats none) and k is
    free or held by a robot of worse rank. Serial dictatorship gives the robot of rank r its
    best node among those left by better robots; so every robot ranked better than the first
    robot whose node differs from the answer keeps its node, and that robot itself blocks with
    its answer node (which it prefers, and which no better robot holds). The returned rank is
    therefore where the answer can first differ.
    """
    n, k, b = cost.shape
    on = assigned >= 0
    held = node_flat[on]  # flat (node, world) of every assigned robot
    matching = np.bincount(held, minlength=k * b).reshape(k, b).max(axis=0) <= 1
    holder = np.full(k * b, _NO_RANK)
    holder[held] = rank[on]  # the rank of each node's holder (a matching: one per node)
    holder = holder.reshape(k, b)
    flat = _robot_base(n, k, b) + np.maximum(assigned, 0) * b
    # cost of the robot's own node: +inf without one; -inf for absent robots (they never block)
    own = np.where(on, cost.ravel()[flat], np.inf)
    own = np.where(present, own, -np.inf)[:, None, :]
    # Comparisons and bool ops only on the (N, K, B) arrays: a float np.where is 10x slower.
    prefers = (cost < own) | ((cost == own) & (np.arange(k)[:, None] < assigned[:, None, :]))
    blocked = (prefers & (holder[None] > rank[:, None, :])).any(axis=1)  # (N, B)
    first = np.where(blocked, rank, _NO_RANK).min(axis=0)
    return np.where(matching, first, -1)


@lru_cache(maxsize=16)
def _robot_base(n, k, b):
    """(N, B) int: flat index of (robot i, node 0, world b) in an (N, K, B) array."""
    base = np.arange(n)[:, None] * (k * b) + np.arange(b)
    base.flags.writeable = False
    return base


def _deferred_acceptance(cost, robot_mask, node_mask, rank):
    """Robot-proposing deferred acceptance on cost (B, N, K) (inf = no node); returns (B, N).

    Each round every free robot proposes to its most preferred node that would take it now:
    an existing node that is free or held by a robot of worse rank. A node held by a better
    robot only ever trades up, so proposing there would be rejected anyway; skipping those
    proposals is one valid order of the same algorithm, whose result does not depend on the
    order of proposals. Each node keeps its best proposer; the robots it drops propose again.
    Rounds work on the rows of the free robots only, over flat (world, node) indices.
    """
    b, n, k = cost.shape
    # Preference lists, ties to the lower node index (stable sort), as flat (world, node).
    order = np.argsort(cost, axis=-1, kind="stable").reshape(b * n, k)
    exists = np.take_along_axis(np.broadcast_to(node_mask[:, None, :], (b, n, k)).reshape(b * n, k), order, 1)
    order += np.repeat(np.arange(b) * k, n)[:, None]
    rank = rank.reshape(-1)
    holder = np.full(b * k, -1, np.int64)  # flat robot (world * N + i) holding each node
    holder_rank = np.full(b * k, _NO_RANK)
    assigned = np.full(b * n, -1, np.int64)
    free = np.flatnonzero(robot_mask.reshape(-1))  # flat robots still proposing
    for _ in range(n * max(k, 1) + 1):
        # the nodes, in order of preference, that would take each free robot now
        takes = exists[free] & (holder_rank[order[free]] > rank[free, None])
        can = takes.any(axis=1)
        free, takes = free[can], takes[can]  # no node would take the others: nodes only trade up
        if not len(free):
            break
        target = order[free, takes.argmax(axis=1)]
        best = np.full(b * k, _NO_RANK)
        np.minimum.at(best, target, rank[free])  # each node keeps its best proposer...
        wins = rank[free] == best[target]
        wins &= rank[free] < holder_rank[target]  # ...if it beats the holder
        won, robot = target[wins], free[wins]
        dropped = holder[won]
        dropped = dropped[dropped >= 0]
        assigned[dropped] = -1
        holder[won], holder_rank[won], assigned[robot] = robot, rank[robot], won % k
        free = np.concatenate([free[~wins], dropped])
    return assigned.reshape(b, n)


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
