"""Sensing (issue 24, items 1-3): sensing_range, the lidar and observed walls, against hand-placed
geometry; and with every option off, episodes exactly as before."""

import math
import re

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import formation_env
from formation_env.policies.features import feature_size, features
from formation_env.scenarios import LidarSpec, ScenarioError, scenario_from_dict
from formation_env.sim.observations import ObservationLayout, observe_worlds
from formation_env.sim.structure import Nodes
from formation_env.sim.uncertainty import exact
from formation_env.sim.world import World

R = 0.065  # m, robot radius
TAU = 2.0 * math.pi
ARENA = (-1.2, 4.0, -0.75, 0.75)
SENSING = {"arena": ARENA, "lidar": LidarSpec(beams=12, range=1.5, fov=3.0), "observe_walls": True}


def observe(layout, robots, obstacles=(), arena=None, active=None):
    """Observations (N, layout.size) float64 of one world from the compiled kernel: robots
    [(x, y, theta)] of radius R, obstacles [(x, y, radius)], arena (4,) or None."""
    n, m = len(robots), max(len(obstacles), 1)
    obst = np.zeros((1, m, 3))
    obst[0, :len(obstacles)] = np.reshape(obstacles, (-1, 3))
    world = World(pose=np.array([robots], float), velocity=np.zeros((1, n, 2)), radius=np.full((1, n), R),
                  active=np.ones((1, n), bool) if active is None else np.array([active]),
                  obstacle_pos=obst[..., :2].copy(), obstacle_vel=np.zeros((1, m, 2)),
                  obstacle_radius=np.where(obst[..., 2] > 0, obst[..., 2], 1.0),
                  obstacle_mask=obst[..., 2] > 0, arena=np.array([arena or (-np.inf, np.inf, -np.inf, np.inf)], float),
                  t=np.zeros(1))
    nodes = Nodes(np.zeros((1, 1, 2)), np.zeros((1, 1, 2)), np.zeros((1, 1, 2)))
    out = np.full((1, n, layout.size), np.nan)  # float64: the kernel's values before rounding
    observe_worlds(out, world.kernel_state(), nodes, np.full((1, n), -1), np.zeros(1), layout.slots(),
                   np.ones((1, n), bool), 0, 1, world.kernel_grid(), exact(1))
    return out[0]


def beam_angle(theta, fov, beams, k):
    """The documented direction (rad, world frame) of beam k (docs/sensing.md)."""
    if fov == TAU:
        return theta + TAU * k / beams
    return theta + (-fov / 2 + fov * k / (beams - 1) if beams > 1 else 0.0)


# --- lidar ----------------------------------------------------------------------------------

@pytest.mark.parametrize("theta", [0.0, 0.7, -2.9, math.pi])
@pytest.mark.parametrize("fov,beams,k", [(TAU, 8, 0), (TAU, 8, 3), (TAU, 7, 6), (math.pi / 2, 5, 0), (math.pi / 2, 5, 4),
                                         (1.0, 1, 0), (0.3, 2, 1)])
@pytest.mark.parametrize("offset", [0.0, 0.05, -0.09])
def test_a_beam_meets_a_circle_where_geometry_says(theta, fov, beams, k, offset):
    """A circle of radius 0.1 m centred 1.2 m along beam k, offset sideways: the reading is
    1.2 - sqrt(r^2 - offset^2); every other beam misses it and reads the range."""
    phi, x0, y0 = beam_angle(theta, fov, beams, k), 0.3, -0.2
    u, n = np.array([math.cos(phi), math.sin(phi)]), np.array([-math.sin(phi), math.cos(phi)])
    cx, cy = np.array([x0, y0]) + 1.2 * u + offset * n
    lay = ObservationLayout(0, 0, beams=beams, lidar_range=2.0, lidar_fov=fov)
    row = observe(lay, [(x0, y0, theta)], [(cx, cy, 0.1)])[0]
    expect = np.full(beams, 2.0)
    expect[k] = 1.2 - math.sqrt(0.1 ** 2 - offset ** 2)
    np.testing.assert_allclose(row[lay.lidar_slice], expect, rtol=0, atol=1e-9)


def test_a_tangent_ray_hits_and_a_ray_just_past_misses():
    lay = ObservationLayout(0, 0, beams=4, lidar_range=5.0)
    # beam 0 along +x from the origin; circles tangent to it at x = 2 (above) and x = 3 (below)
    row = observe(lay, [(0.0, 0.0, 0.0)], [(2.0, 0.5, 0.5), (3.0, -0.25, 0.25)])[0]
    assert row[lay.lidar_slice][0] == 2.0
    row = observe(lay, [(0.0, 0.0, 0.0)], [(2.0, 0.5 + 1e-9, 0.5)])[0]
    assert row[lay.lidar_slice][0] == 5.0
    narrow = ObservationLayout(0, 0, beams=3, lidar_range=5.0, lidar_fov=1.0)  # the middle beam straight ahead
    assert observe(narrow, [(0.0, 0.0, 0.0)], [(2.0, 0.5, 0.5)])[0][narrow.lidar_slice][1] == 2.0


def test_bodies_beyond_the_range_or_behind_a_narrow_fov_are_not_seen():
    lay = ObservationLayout(0, 0, beams=5, lidar_range=1.0, lidar_fov=math.pi / 2)
    behind = [(-0.5, 0.0, 0.1), (0.0, -0.6, 0.1), (0.0, 0.6, 0.1), (-0.4, 0.4, 0.1)]  # outside +-45 degrees
    far = [(1.2, 0.0, 0.1), (0.9, 0.9, 0.1)]  # along beams 2 and 4, surfaces at 1.1 and 1.17 m
    row = observe(lay, [(0.0, 0.0, 0.0)], behind + far)[0]
    np.testing.assert_array_equal(row[lay.lidar_slice], 1.0)
    row = observe(lay, [(0.0, 0.0, 0.0)], behind + [(1.05, 0.0, 0.1)])[0]  # now in range
    np.testing.assert_allclose(row[lay.lidar_slice], [1.0, 1.0, 0.95, 1.0, 1.0], rtol=0, atol=1e-12)


def _ray_to_segment(p, u, a, b):
    """Distance along the ray p + t u (t >= 0) to segment a-b, inf if it misses: solve
    p + t u = a + s (b - a) for (t, s)."""
    m = np.array([u, a - b]).T
    if abs(np.linalg.det(m)) < 1e-15:
        return math.inf
    t, s = np.linalg.solve(m, a - p)
    return t if t >= 0 and 0 <= s <= 1 else math.inf


@pytest.mark.parametrize("x,y,theta", [(0.0, 0.0, 0.0), (3.9, 0.7, 2.0), (-1.1, -0.6, -0.4), (1.5, 0.2, math.pi / 2)])
def test_beams_end_on_the_arena_walls(x, y, theta):
    lay = ObservationLayout(0, 0, beams=16, lidar_range=10.0)
    row = observe(lay, [(x, y, theta)], arena=ARENA)[0]
    x0, x1, y0, y1 = ARENA
    sides = [((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))]
    for k in range(16):
        phi = beam_angle(theta, TAU, 16, k)
        u, p = np.array([math.cos(phi), math.sin(phi)]), np.array([x, y])
        expect = min(min(_ray_to_segment(p, u, np.array(a), np.array(b)) for a, b in sides), 10.0)
        assert abs(row[lay.lidar_slice][k] - expect) < 1e-9, k


def test_other_robots_are_circles_to_the_lidar_and_absent_ones_are_not():
    lay = ObservationLayout(0, 0, beams=4, lidar_range=3.0)
    robots = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, -2.0, 0.0)]
    rows = observe(lay, robots)
    np.testing.assert_allclose(rows[0][lay.lidar_slice], [1.0 - R, 3.0, 3.0, 2.0 - R], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[1][lay.lidar_slice], [3.0, 3.0, 1.0 - R, 3.0], rtol=0, atol=1e-12)
    rows = observe(lay, robots, active=[True, False, True])
    np.testing.assert_allclose(rows[0][lay.lidar_slice], [3.0, 3.0, 3.0, 2.0 - R], rtol=0, atol=1e-12)
    # a circle nearer than the wall hides the wall, the wall hides what is behind it
    rows = observe(lay, [(0.0, 0.0, 0.0)], [(0.5, 0.0, 0.1), (0.0, 1.0, 0.1)], arena=(-1.0, 1.0, -0.5, 0.5))
    np.testing.assert_allclose(rows[0][lay.lidar_slice], [0.4, 0.5, 1.0, 0.5], rtol=0, atol=1e-12)


# --- walls ----------------------------------------------------------------------------------

@pytest.mark.parametrize("x,y,theta,gap,direction", [
    (0.0, 0.6, 0.0, 0.75 - 0.6 - R, (0.0, 1.0)),  # y_max nearest, heading +x: wall to the left
    (3.8, 0.0, math.pi, 4.0 - 3.8 - R, (-1.0, 0.0)),  # x_max nearest, heading -x: wall behind
    (-1.0, -0.1, math.pi / 2, 0.2 - R, (0.0, 1.0)),  # x_min nearest, heading +y: wall to the left
    (1.0, -0.7, 0.3, 0.0, (math.sin(0.3) * -1, math.cos(0.3) * -1)),  # centre 0.05 m from y_min: touching, gap 0
])
def test_the_nearest_wall_is_observed_in_the_robot_frame(x, y, theta, gap, direction):
    lay = ObservationLayout(0, 0, walls=True)
    y = -0.75 + R if gap == 0.0 else y  # a robot resting against the wall
    row = observe(lay, [(x, y, theta)], arena=ARENA)[0]
    np.testing.assert_allclose(row[lay.wall_slice], [gap, *direction], rtol=0, atol=1e-12)


# --- sensing range --------------------------------------------------------------------------

def test_sensing_range_empties_exactly_the_slots_beyond_it():
    robots = [(0.0, 0.0, 0.4), (0.0, 0.2 + 2 * R, 0.0), (-0.6 - 2 * R, 0.0, 0.0)]  # gaps 0.2 and 0.6 m
    obstacles = [(0.1 + R + 0.1, 0.0, 0.1), (0.0, -(0.45 + R + 0.05), 0.05), (0.7 + R + 0.1, 0.3, 0.1)]
    every = observe(ObservationLayout(4, 3), robots, obstacles)
    limited = observe(ObservationLayout(4, 3, sensing_range=0.5), robots, obstacles)
    lay = ObservationLayout(4, 3)
    o_all, o_lim = (r[0][lay.obstacle_slice].reshape(4, 6) for r in (every, limited))
    r_all, r_lim = (r[0][lay.robot_slice].reshape(3, 6) for r in (every, limited))
    np.testing.assert_array_equal(o_all[:, 0], [1, 1, 1, 0])  # gaps 0.1, 0.45, then beyond 0.5
    np.testing.assert_array_equal(o_lim[:2], o_all[:2])
    np.testing.assert_array_equal(o_lim[2:], 0.0)
    np.testing.assert_array_equal(r_lim[0], r_all[0])
    np.testing.assert_array_equal(r_lim[1:], 0.0)
    np.testing.assert_array_equal(limited[0][:lay.obstacle_slice.start], every[0][:lay.obstacle_slice.start])


def test_sensing_range_in_episodes_keeps_only_the_bodies_within_it():
    venv = formation_env.vector_env("corridor", num_worlds=2, seed=5, sensing_range=0.3)
    lay, rng = venv.observation_layout, np.random.default_rng(0)
    obs, _ = venv.reset()
    for _ in range(40):
        obs, *_ = venv.step(rng.uniform(-1, 1, (2, venv.num_slots, 2)).astype(np.float32))
        wd = venv.sim.world
        for b in range(2):
            for i in np.flatnonzero(wd.active[b]):
                d = np.hypot(*(wd.obstacle_pos[b] - wd.pose[b, i, :2]).T) - wd.obstacle_radius[b] - R
                slots = obs[b, i][lay.obstacle_slice].reshape(-1, 6)
                assert slots[:, 0].sum() == min(lay.obstacles, (d <= 0.3).sum())
                seen = np.hypot(slots[:, 1], slots[:, 2]) - slots[:, 3] - R
                assert (seen[slots[:, 0] > 0] <= 0.3 + 1e-6).all()


# --- every option off: the episodes of before -------------------------------------------------

def _episode(name, steps=30, **overrides):
    venv = formation_env.vector_env(name, num_worlds=2, seed=7, **overrides)
    rng = np.random.default_rng(1)
    obs, _ = venv.reset()
    seen = [obs]
    for _ in range(steps):
        obs, rew, *_ = venv.step(rng.uniform(-1, 1, (2, venv.num_slots, 2)).astype(np.float32))
        seen += [obs, rew, venv.sim.world.pose.copy()]
    return venv.observation_layout, seen


@pytest.mark.parametrize("name", formation_env.scenario_names())
def test_options_off_or_out_of_reach_change_no_episode(name):
    layout, base = _episode(name)
    sc = formation_env.get_scenario(name)
    assert layout.size == 12 + 6 * (sc.observed_obstacles + sc.observed_robots) == layout.robot_slice.stop
    assert layout.lidar_slice.stop - layout.lidar_slice.start == 0 and layout.wall_slice.stop == layout.size
    for overrides in ({"sensing_range": math.inf, "lidar": None, "observe_walls": False}, {"sensing_range": 1e9}):
        other_layout, other = _episode(name, **overrides)
        assert other_layout.size == layout.size
        for a, b in zip(base, other):
            np.testing.assert_array_equal(a, b)


def test_the_options_add_their_fields_after_the_robot_blocks_and_nothing_else_moves():
    plain_env = formation_env.parallel_env("corridor", arena=ARENA)
    env = formation_env.parallel_env("corridor", **SENSING)
    a, b = plain_env.reset(seed=3)[0]["robot_1"], env.reset(seed=3)[0]["robot_1"]
    lay = env.observation_layout
    assert lay.size == a.size + 12 + 3 and lay.lidar_slice == slice(a.size, a.size + 12)
    np.testing.assert_array_equal(b[:a.size], a)
    assert [name for _, name, _, _ in lay.fields()][a.size:] == [f"lidar{k}" for k in range(12)] + [
        "wall_distance", "wall_cos", "wall_sin"]


# --- spaces, the API, features, validation ----------------------------------------------------

def test_observations_with_lidar_and_walls_lie_within_the_bounds():
    venv = formation_env.vector_env("corridor", num_worlds=3, seed=2, max_cycles=150, **SENSING)
    space, rng = venv.single_observation_space, np.random.default_rng(0)
    lay = venv.observation_layout
    assert (space.low[lay.lidar_slice] == 0).all() and (space.high[lay.lidar_slice] == np.float32(1.5)).all()
    assert space.high[lay.wall_slice][0] == np.float32(0.75)
    obs, _ = venv.reset()
    for _ in range(160):  # walls and obstacles touched under random actions, through an auto-reset
        obs, *_ = venv.step(rng.uniform(-1, 1, (3, venv.num_slots, 2)).astype(np.float32))
        flat = obs.reshape(-1, lay.size)
        assert ((flat >= space.low) & (flat <= space.high)).all()
        f = features(obs, lay, 0.15, 4.0)
        assert f.shape[-1] == feature_size(lay) and (np.abs(f) <= 1).all()
    assert not features(np.zeros(lay.size), lay, 0.15, 4.0).any()  # an absent robot: all zero


def test_parallel_api_with_lidar_and_walls():
    parallel_api_test(formation_env.parallel_env("corridor", max_cycles=120, sensing_range=0.4, **SENSING),
                      num_cycles=120)


BAD = [
    ({"sensing_range": -1.0}, "scenario.sensing_range must be > 0 m (or inf), got -1.0"),
    ({"sensing_range": 0.0}, "scenario.sensing_range must be > 0 m"),
    ({"sensing_range": math.nan}, "scenario.sensing_range must be > 0 m"),
    ({"lidar": LidarSpec(beams=0, range=1.0)}, "scenario.lidar.beams must be an int >= 1, got 0"),
    ({"lidar": LidarSpec(beams=2.5, range=1.0)}, "scenario.lidar.beams must be an int >= 1, got 2.5"),
    ({"lidar": LidarSpec(beams=4, range=0.0)}, "scenario.lidar.range must be > 0 m and finite, got 0.0"),
    ({"lidar": LidarSpec(beams=4, range=math.inf)}, "scenario.lidar.range must be > 0 m and finite, got inf"),
    ({"lidar": LidarSpec(beams=4, range=1.0, fov=7.0)}, "scenario.lidar.fov must be in (0, 2 pi] rad, got 7.0"),
    ({"lidar": LidarSpec(beams=4, range=1.0, fov=0.0)}, "scenario.lidar.fov must be in (0, 2 pi] rad, got 0.0"),
    ({"lidar": {"beams": 4, "range": 1.0}}, "scenario.lidar must be a table {beams, range, fov}"),
    ({"observe_walls": True}, "scenario.observe_walls needs an arena (walls to observe), got True"),
]


@pytest.mark.parametrize("overrides,message", BAD, ids=[str(i) for i in range(len(BAD))])
def test_bad_sensing_values_are_named(overrides, message):
    for name in ("corridor", "random"):
        with pytest.raises(ScenarioError, match=re.escape(message)):
            formation_env.get_scenario(name, **overrides)


def test_the_toml_table_loads_and_rejects_unknown_keys():
    base = {"robots": [{"x": 0.0, "y": 0.0}], "arena": [-1.0, 1.0, -1.0, 1.0], "observe_walls": True}
    sc = scenario_from_dict({**base, "lidar": {"beams": 6, "range": 2.0}, "sensing_range": "inf"})
    assert sc.lidar == LidarSpec(6, 2.0, TAU) and sc.sensing_range == math.inf
    assert ObservationLayout.of(sc).size == 12 + 48 + 6 + 3
    with pytest.raises(ScenarioError, match=r"scenario.lidar: unknown field\(s\) \['rate'\]"):
        scenario_from_dict({**base, "lidar": {"beams": 6, "range": 2.0, "rate": 10.0}})
    with pytest.raises(ScenarioError, match="scenario.lidar.beams must be an integer"):
        scenario_from_dict({**base, "lidar": {"beams": 6.0, "range": 2.0}})


@pytest.mark.parametrize("policy", ["reference", "potential_field", "go_to_target"])
def test_the_controllers_drive_as_before_with_the_sensing_fields_appended(policy):
    """The readers of the head and the slots read them where they were: with lidar and wall fields
    appended, the episode under each controller is the one without them."""
    from formation_env.policies import make_policy

    runs = []
    for extra in ({}, {"lidar": SENSING["lidar"], "observe_walls": True}):
        venv = formation_env.vector_env("corridor", num_worlds=2, seed=4, arena=ARENA, **extra)
        act, (obs, _) = make_policy(policy, venv), venv.reset()
        for _ in range(60):
            obs, *_ = venv.step(act.act_batch(obs))
        runs.append(venv.sim.world.pose.copy())
    np.testing.assert_array_equal(*runs)
