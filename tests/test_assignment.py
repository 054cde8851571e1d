"""Target assignment: Algorithm 1 (priority), optimal and fixed."""

import hashlib
from itertools import permutations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_env.sim.assignment import distances, fixed_assignment, optimal_assignment, priority_assignment


def serial_dictatorship(dist, priority, previous=None, hysteresis=0.0):
    """Reference: the paper's loop, robot by robot in priority order."""
    cost = dist.copy()
    if previous is not None and hysteresis > 0:
        for i, p in enumerate(previous):
            if 0 <= p < dist.shape[1]:
                cost[i, p] -= hysteresis
    taken, out = set(), [-1] * dist.shape[0]
    for i in np.argsort(priority):
        for k in np.argsort(cost[i], kind="stable"):
            if k not in taken:
                out[i] = int(k)
                taken.add(k)
                break
    return out


def test_priority_resolves_a_constructed_conflict():
    # Both robots are nearest to node 0; robot 1 has the higher priority and wins it.
    robots, nodes = np.array([[[1.0, 0.0], [1.1, 0.0]]]), np.array([[[0.0, 0.0], [3.0, 0.5]]])
    got = priority_assignment(robots, nodes, np.ones((1, 2), bool), np.ones((1, 2), bool), np.array([[2, 1]]))
    np.testing.assert_array_equal(got, [[1, 0]])


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(1, 7), k=st.integers(1, 7))
def test_priority_equals_the_sequential_algorithm(seed, n, k):
    rng = np.random.default_rng(seed)
    robots, nodes = rng.uniform(0, 1, (3, n, 2)), rng.uniform(0, 1, (3, k, 2))
    prio = np.stack([rng.permutation(n) + 1 for _ in range(3)])
    got = priority_assignment(robots, nodes, np.ones((3, n), bool), np.ones((3, k), bool), prio)
    dist = distances(robots, nodes)
    for b in range(3):
        assert list(got[b]) == serial_dictatorship(dist[b], prio[b])
        mine = got[b][got[b] >= 0]
        assert len(set(mine)) == len(mine) == min(n, k)  # every robot a distinct node


def test_hysteresis_keeps_the_previous_node():
    robots, nodes = np.zeros((1, 1, 2)), np.array([[[1.00, 0.0], [0.0, 1.03]]])
    mask_r, mask_n = np.ones((1, 1), bool), np.ones((1, 2), bool)
    prio = np.array([[1]])
    assert priority_assignment(robots, nodes, mask_r, mask_n, prio, np.array([[1]]), 0.05)[0, 0] == 1
    assert priority_assignment(robots, nodes, mask_r, mask_n, prio, np.array([[1]]), 0.0)[0, 0] == 0


def test_absent_robots_and_nodes_are_skipped():
    got = priority_assignment(np.zeros((1, 3, 2)), np.zeros((1, 3, 2)), np.array([[True, False, True]]),
                              np.array([[False, True, True]]), np.array([[1, 2, 3]]))
    assert got[0, 1] == -1 and sorted(got[0, [0, 2]]) == [1, 2]


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(1, 5), k=st.integers(1, 5))
def test_optimal_is_minimum_total_distance(seed, n, k):
    rng = np.random.default_rng(seed)
    dist = rng.uniform(0, 1, (1, n, k))
    got = optimal_assignment(dist, np.ones((1, n), bool), np.ones((1, k), bool))[0]
    total = sum(dist[0, i, got[i]] for i in range(n) if got[i] >= 0)
    best = min(sum(dist[0, i, p[i]] for i in range(min(n, k))) if n <= k else
               sum(dist[0, p[j], j] for j in range(k)) for p in permutations(range(max(n, k))))
    assert total == np.float64(best) or abs(total - best) < 1e-12
    assert (got >= 0).sum() == min(n, k)


def test_optimal_large_uses_hungarian():
    rng = np.random.default_rng(0)
    dist = rng.uniform(0, 1, (2, 9, 9))
    got = optimal_assignment(dist, np.ones((2, 9), bool), np.ones((2, 9), bool))
    assert all(sorted(g) == list(range(9)) for g in got)


def test_fixed():
    got = fixed_assignment(np.array([[True, True, False]]), np.array([[True, False, True]]))
    np.testing.assert_array_equal(got, [[0, -1, -1]])


# Algorithm 1 on seeded worlds, step after step with the previous assignment fed back (drifting,
# turning nodes; jittering robots; exact ties on a lattice; robots and nodes coming and going;
# a few of 200-400 robots): the digest of main's dense N x K pass (recorded before the node
# grid replaced it), which the engine must reproduce exactly.
MAIN_DIGEST = "aa883b989453289d"


def _worlds(case):
    """A seeded sequence of one world's robots and nodes: yields (robot_xy (N,2), node_xy (K,2),
    present, node_mask, priority, hysteresis) per step."""
    rng = np.random.default_rng(case)
    big = case % 10 == 9
    n = int(rng.integers(200, 400)) if big else int(rng.integers(1, 40))
    k = int(rng.integers(200, 400)) if big else int(rng.integers(1, 40))
    lattice = case % 3 == 0
    side = np.sqrt(max(n, k)) * 0.3
    if lattice:  # exact ties: robots and nodes on the same 0.125 m lattice
        nodes = rng.integers(-8, 8, (k, 2)) * 0.25
        robots = rng.integers(-16, 16, (n, 2)) * 0.125
    else:
        nodes = rng.uniform(-side, side, (k, 2))
        robots = rng.uniform(-2 * side, side, (n, 2))
    present = rng.random(n) < 0.9
    node_mask = rng.random(k) < 0.9
    priority = rng.permutation(n) + 1
    hysteresis = float(rng.choice([0.0, 0.05, 0.3]))
    step = float(rng.choice([0.0, 0.002, 0.02, 0.2]))
    drift = rng.uniform(-0.05, 0.05, 2)
    turn = float(rng.choice([0.0, 0.01]))
    for t in range(25):
        yield robots.copy(), nodes.copy(), present.copy(), node_mask.copy(), priority.copy(), hysteresis
        robots = robots + (0.0 if lattice else rng.normal(0, step, robots.shape)) + drift
        c, s = np.cos(turn), np.sin(turn)
        nodes = nodes @ np.array([[c, s], [-s, c]]) + drift
        if t == 12 and case % 4 == 1:
            present = present ^ (rng.random(n) < 0.1)
            node_mask = node_mask ^ (rng.random(k) < 0.1)

def _digest(assign_step, cases=range(60)):
    """sha256 of the assignments of every step of every case; assign_step(robot_xy, node_xy,
    present, node_mask, priority, previous, hysteresis) -> (N,) int."""
    h = hashlib.sha256()
    for case in cases:
        previous = None
        for robots, nodes, present, node_mask, priority, hyst in _worlds(case):
            if previous is None:
                previous = np.full(len(robots), -1, np.int64)
            previous = assign_step(robots, nodes, present, node_mask, priority, previous, hyst)
            h.update(np.asarray(previous, np.int64).tobytes())
    return h.hexdigest()[:16]


def _grid_step(robots, nodes, present, node_mask, priority, previous, hyst):
    return priority_assignment(robots[None], nodes[None], present[None], node_mask[None], priority[None],
                               previous[None], hyst)[0]


def test_priority_reproduces_main_on_seeded_worlds():
    assert _digest(_grid_step) == MAIN_DIGEST


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(1, 60), k=st.integers(1, 60),
       layout=st.sampled_from(["spread", "line", "point", "lattice", "far"]), hysteresis=st.sampled_from([0.0, 0.05, 1.0]))
def test_the_node_grid_finds_the_dense_passs_nodes(seed, n, k, layout, hysteresis):
    # Nodes spread, on a line (a grid one cell high), all on one point, on a lattice with the
    # robots (exact ties), or robots far outside the nodes' grid; previous nodes at random.
    rng = np.random.default_rng(seed)
    nodes = {"spread": rng.uniform(-2, 2, (k, 2)), "line": np.stack([rng.uniform(-2, 2, k), np.zeros(k)], -1),
             "point": np.full((k, 2), 0.7), "lattice": rng.integers(-3, 3, (k, 2)) * 0.5,
             "far": rng.uniform(-0.5, 0.5, (k, 2))}[layout]
    robots = (rng.integers(-6, 6, (n, 2)) * 0.25 if layout == "lattice" else
              rng.uniform(-2, 2, (n, 2)) + (np.array([40.0, -25.0]) if layout == "far" else 0.0))
    prio, previous = rng.permutation(n) + 1, rng.integers(-1, k + 1, n)
    got = priority_assignment(robots[None], nodes[None], np.ones((1, n), bool), np.ones((1, k), bool), prio[None],
                              previous[None], hysteresis)[0]
    assert list(got) == serial_dictatorship(distances(robots[None], nodes[None])[0], prio, previous, hysteresis)
