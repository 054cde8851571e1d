"""Kinematics and collisions of the batched world."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_env.sim.jit import arc
from formation_env.sim.world import World, wrap_angle


def make_world(xy, radius=0.065, obstacles=(), arena=None, heading=None):
    xy = np.asarray(xy, float).reshape(1, -1, 2)
    n = xy.shape[1]
    obs = np.asarray(obstacles, float).reshape(1, -1, 3)
    pose = np.concatenate([xy, np.zeros((1, n, 1)) if heading is None else np.asarray(heading, float).reshape(1, n, 1)], -1)
    w = World(
        pose=pose, velocity=np.zeros((1, n, 2)), radius=np.full((1, n), radius), active=np.ones((1, n), bool),
        obstacle_pos=obs[..., :2].copy(), obstacle_vel=np.zeros_like(obs[..., :2]), obstacle_radius=obs[..., 2].copy(),
        obstacle_mask=np.ones(obs.shape[:2], bool),
        arena=np.array([arena if arena is not None else (-np.inf, np.inf, -np.inf, np.inf)], float), t=np.zeros(1),
    )
    w.refresh_contacts()
    return w


def test_straight_line_is_exact():
    pose = np.array([1.0, -2.0, 0.3])
    out = arc(*pose, 0.1, 0.0, 2.0)
    np.testing.assert_allclose(out, [1.0 + 0.2 * np.cos(0.3), -2.0 + 0.2 * np.sin(0.3), 0.3], atol=1e-15)


def test_circle_matches_closed_form_over_many_steps():
    v, omega, dt, steps = 0.1, 0.7, 0.05, 400
    pose = np.array([0.0, 0.0, 0.0])
    for _ in range(steps):
        pose = arc(*pose, v, omega, dt)
    t = steps * dt
    r = v / omega
    expected = [r * np.sin(omega * t), r * (1 - np.cos(omega * t)), wrap_angle(omega * t)]
    np.testing.assert_allclose(pose, expected, atol=1e-12)


def test_tiny_turn_rate_has_no_cancellation():
    out = arc(0.0, 0.0, 0.0, 1.0, 1e-12, 1.0)
    np.testing.assert_allclose(out[:2], [1.0, 5e-13], rtol=1e-9, atol=1e-20)
    assert abs(out[2] - 1e-12) < 1e-15


def test_wrap_angle_range():
    a = wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi, 0.0, -3 * np.pi + 1e-3]))
    assert np.all(a > -np.pi) and np.all(a <= np.pi)
    np.testing.assert_allclose(a[:2], [np.pi, np.pi])


def test_head_on_collision_counted_once_and_resolved():
    w = make_world([[0.0, 0.0], [0.2, 0.0]], heading=[0.0, np.pi])
    controls = np.array([[[0.1, 0.0], [0.1, 0.0]]])
    counts = []
    for _ in range(40):
        ev = w.step(controls, 0.05)
        counts.append(ev[..., 0].copy())
        assert not w.overlaps().any()
    total = np.sum(counts, axis=0)
    np.testing.assert_array_equal(total, [[1, 1]])  # one contact, seen by each robot once


def test_obstacle_contact_then_leave_then_again_counts_twice():
    w = make_world([[0.0, 0.0]], obstacles=[[0.3, 0.0, 0.1]])
    fwd, back = np.array([[[0.1, 0.0]]]), np.array([[[0.1, np.pi / 0.05]]])
    total = 0
    for _ in range(30):
        total += w.step(fwd, 0.05)[..., 1].sum()
    assert total == 1 and not w.overlaps().any()
    w.step(back, 0.05)  # turn around in one step (pi rad)
    for _ in range(10):
        total += w.step(fwd, 0.05)[..., 1].sum()
    w.step(back, 0.05)
    for _ in range(30):
        total += w.step(fwd, 0.05)[..., 1].sum()
    assert total == 2


def test_walls_hold_robots_inside():
    w = make_world([[0.0, 0.0]], arena=(-0.5, 0.5, -0.5, 0.5))
    total = 0
    for _ in range(100):
        total += w.step(np.array([[[0.2, 0.0]]]), 0.05)[..., 2].sum()
    assert w.pose[0, 0, 0] <= 0.5 - 0.065 + 1e-12
    assert total == 1


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(2, 7),
    m=st.integers(0, 5),
)
def test_bodies_never_interpenetrate(seed, n, m):
    rng = np.random.default_rng(seed)
    # Non-overlapping start by rejection, in a small box so that contacts are frequent.
    obstacles, robots = [], []
    while len(obstacles) < m:
        c, r = rng.uniform(-0.6, 0.6, 2), rng.uniform(0.03, 0.15)
        if all(np.hypot(*(c - q[:2])) > r + q[2] for q in obstacles):
            obstacles.append([*c, r])
    tries = 0
    while len(robots) < n and tries < 10000:
        tries += 1
        c = rng.uniform(-0.7, 0.7, 2)
        if all(np.hypot(*(c - q[:2])) > 0.065 + q[2] for q in obstacles) and all(np.hypot(*(c - p)) > 0.13 for p in robots):
            robots.append(c)
    w = make_world(robots, obstacles=obstacles, arena=(-0.8, 0.8, -0.8, 0.8), heading=rng.uniform(-np.pi, np.pi, len(robots)))
    touching_before = w.touch.rr.copy()
    for _ in range(30):
        controls = np.stack([rng.uniform(0, 0.5, (1, len(robots))), rng.uniform(-4, 4, (1, len(robots)))], -1)
        ev = w.step(controls, 0.1)
        assert not w.overlaps().any()
        # an event is only ever counted for a pair that was not touching the step before
        new = w.touch.rr & ~touching_before
        np.testing.assert_array_equal(ev[..., 0], new.sum(-1))
        touching_before = w.touch.rr.copy()
