"""Virtual structure: node poses and velocities, shapes, main-target trajectories."""

import numpy as np
import pytest

from formation_env.scenarios import ScenarioError
from formation_env.sim.structure import advance_target, node_offsets, node_states, shape_nodes


def test_node_velocity_matches_finite_difference_while_turning():
    target = np.array([[0.3, -0.2, 0.4, 0.05, 0.1]])
    d, phi = shape_nodes("diamond", 4, 0.25)
    d, phi = d[None], phi[None]
    wp, idx, is_wp = np.zeros((1, 1, 2)), np.zeros(1, np.int64), np.array([False])
    dt = 1e-4
    pos0, vel0, head0 = node_states(target, node_offsets(d, phi))
    t2 = target.copy()
    advance_target(t2, wp, idx, is_wp, np.array([0.1]), dt)
    pos1, _, _ = node_states(t2, node_offsets(d, phi))
    np.testing.assert_allclose((pos1 - pos0) / dt, vel0, atol=1e-5)
    # the outer node moves faster than the target when the structure turns
    speeds = np.hypot(vel0[..., 0], vel0[..., 1])
    assert speeds.max() > 0.05 + 0.1 * 0.25 * 0.99
    np.testing.assert_allclose(head0, vel0 / speeds[..., None])  # unit vectors along the velocity


def test_arc_trajectory_is_exact_circle():
    target = np.array([[0.0, 0.0, 0.0, 0.1, 0.5]])
    wp, idx, is_wp = np.zeros((1, 1, 2)), np.zeros(1, np.int64), np.array([False])
    for _ in range(100):
        advance_target(target, wp, idx, is_wp, np.array([0.1]), 0.05)
    r = 0.1 / 0.5
    np.testing.assert_allclose(np.hypot(target[0, 0], target[0, 1] - r), r, atol=1e-12)


def test_waypoints_are_reached_with_bounded_turn_rate():
    target = np.array([[0.0, 0.0, 0.0, 0.1, 0.0]])
    wp = np.array([[[1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
    idx, is_wp = np.zeros(1, np.int64), np.array([True])
    rates = []
    for _ in range(1200):
        advance_target(target, wp, idx, is_wp, np.array([0.3]), 0.05)
        rates.append(target[0, 4])
    assert idx[0] == 3
    assert np.max(np.abs(rates)) <= 0.3 + 1e-12


@pytest.mark.parametrize("shape,n", [("line", 4), ("column", 3), ("triangle", 3), ("diamond", 4), ("wedge", 5),
                                     ("square", 4), ("polygon", 6), ("circle", 8), ("grid", 1),
                                     ("grid", 10), ("grid", 64)])
def test_shapes_have_distinct_nodes(shape, n):
    d, phi = shape_nodes(shape, n, 0.3)
    assert len(d) == n
    xy = np.stack([d * np.cos(phi), d * np.sin(phi)], -1)
    gaps = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)) + np.eye(n) * 9
    assert gaps.min() >= 0.3 * 0.99


def test_triangle_grows_into_diamond_without_moving_nodes():
    dt, pt = shape_nodes("triangle", 3, 0.25)
    dd, pd = shape_nodes("diamond", 4, 0.25)
    np.testing.assert_allclose(dd[:3], dt)
    np.testing.assert_allclose(pd[:3], pt)


def test_unknown_shape_names_value():
    with pytest.raises(ValueError, match="hexagram"):
        shape_nodes("hexagram", 3, 0.2)


def test_structure_feedback_slows_the_main_target_by_the_formation_error():
    """structure_feedback = k: the target runs at v_T / (1 + k e), e the mean distance error of the
    robots with a node after the previous step (Ren & Beard 2004); k = 0 leaves it alone."""
    import formation_env

    still = lambda env: {a: np.array([-1.0, 0.0], np.float32) for a in env.agents}  # noqa: E731  v = 0
    for k in (0.0, 5.0):
        env = formation_env.parallel_env("paper_obstacles", structure_feedback=k)
        env.reset(seed=0)
        sim = env.sim
        for _ in range(20):
            x, e = sim.target[0, 0], sim.distance_error[0][sim.assigned[0] >= 0].mean()
            env.step(still(env))
            assert sim.target[0, 0] - x == pytest.approx(0.042 / (1.0 + k * e) * sim.dt, rel=1e-9)
    with pytest.raises(ScenarioError, match="structure_feedback"):
        formation_env.parallel_env("paper_obstacles", structure_feedback=-1.0)
