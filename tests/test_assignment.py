"""Target assignment: Algorithm 1 (priority), optimal and fixed."""

from itertools import permutations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_env.sim.assignment import fixed_assignment, optimal_assignment, priority_assignment


def serial_dictatorship(dist, priority):
    """Reference: the paper's loop, robot by robot in priority order."""
    taken, out = set(), [-1] * dist.shape[0]
    for i in np.argsort(priority):
        for k in np.argsort(dist[i], kind="stable"):
            if k not in taken:
                out[i] = int(k)
                taken.add(k)
                break
    return out


def test_priority_resolves_a_constructed_conflict():
    # Both robots are nearest to node 0; robot 1 has the higher priority and wins it.
    dist = np.array([[[1.0, 2.0], [1.1, 3.0]]])
    got = priority_assignment(dist, np.ones((1, 2), bool), np.ones((1, 2), bool), np.array([[2, 1]]))
    np.testing.assert_array_equal(got, [[1, 0]])


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(1, 7), k=st.integers(1, 7))
def test_priority_equals_the_sequential_algorithm(seed, n, k):
    rng = np.random.default_rng(seed)
    dist = rng.uniform(0, 1, (3, n, k))
    prio = np.stack([rng.permutation(n) + 1 for _ in range(3)])
    got = priority_assignment(dist, np.ones((3, n), bool), np.ones((3, k), bool), prio)
    for b in range(3):
        assert list(got[b]) == serial_dictatorship(dist[b], prio[b])
        mine = got[b][got[b] >= 0]
        assert len(set(mine)) == len(mine) == min(n, k)  # every robot a distinct node


def test_hysteresis_keeps_the_previous_node():
    dist = np.array([[[1.00, 1.03]]])
    mask_r, mask_n = np.ones((1, 1), bool), np.ones((1, 2), bool)
    prio = np.array([[1]])
    assert priority_assignment(dist, mask_r, mask_n, prio, np.array([[1]]), 0.05)[0, 0] == 1
    assert priority_assignment(dist, mask_r, mask_n, prio, np.array([[1]]), 0.0)[0, 0] == 0


def test_absent_robots_and_nodes_are_skipped():
    dist = np.zeros((1, 3, 3))
    got = priority_assignment(dist, np.array([[True, False, True]]), np.array([[False, True, True]]), np.array([[1, 2, 3]]))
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
