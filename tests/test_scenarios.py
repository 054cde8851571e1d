"""Scenario files, overrides, the random generator and bit-for-bit seeding."""

import hashlib

import numpy as np
import pytest

import formation_env
from formation_env.scenarios import get_scenario, load_scenario


def rollout(env, seed, steps=200):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    trace = [np.concatenate([obs[a] for a in env.agents])]
    for _ in range(steps):
        if not env.agents:
            break
        acts = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        obs, rew, *_ = env.step(acts)
        trace.append(np.concatenate([obs[a] for a in sorted(obs)] + [np.array([rew[a] for a in sorted(rew)])]))
    return trace


@pytest.mark.parametrize("name", formation_env.scenario_names())
def test_same_seed_same_episode_bit_for_bit(name):
    a = rollout(formation_env.parallel_env(name), seed=7)
    b = rollout(formation_env.parallel_env(name), seed=7)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    c = rollout(formation_env.parallel_env(name), seed=8)
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_toml_round_trip_and_worked_example(tmp_path):
    path = tmp_path / "two_robots.toml"
    path.write_text(
        'name = "two_robots"\nduration = 10.0\n'
        "[structure]\nformation = { shape = \"line\", spacing = 0.3, num_nodes = 2 }\n"
        "[structure.trajectory]\nkind = \"stationary\"\n"
        "[[robots]]\nx = -0.5\ny = 0.2\nheading = 0.0\n"
        "[[robots]]\nx = -0.5\ny = -0.2\nheading = 0.0\n"
        "[[obstacles]]\nx = 1.0\ny = 0.0\nradius = 0.1\n"
    )
    env = formation_env.parallel_env(str(path))
    obs, infos = env.reset(seed=0)
    assert env.max_cycles == 200 and set(env.agents) == {"robot_0", "robot_1"}
    assert load_scenario(path).structure.trajectory.kind == "stationary"


def test_overrides_and_random_parameters():
    env = formation_env.parallel_env("random", num_robots=6, num_obstacles=5, shape="wedge", trajectory="arc", dt=0.1)
    obs, _ = env.reset(seed=1)
    assert len(env.agents) == 6 and env.dt == 0.1
    assert env.scenario.num_obstacles == 5
    assert get_scenario("paper_diamond", max_cycles=10).cycles == 10


def test_random_layouts_are_valid_and_differ():
    sc = get_scenario("random", num_robots=5, num_obstacles=8, trajectory="any")
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(30):
        lay = sc.sample(rng)
        d = np.hypot(*(lay.robot_pose[:, None, :2] - lay.obstacle_pos[None]).transpose(2, 0, 1))
        assert np.all(d > lay.robot_radius[:, None] + lay.obstacle_radius[None])
        seen.add(round(float(lay.obstacle_pos[0, 0]), 6))
    assert len(seen) > 20


def test_paper_obstacles_priorities_send_robots_to_their_nodes():
    env = formation_env.parallel_env("paper_obstacles")
    _, infos = env.reset(seed=0)
    # triangle nodes: 0 front, 1 left, 2 right; R1 (y=+0.35) -> left, R3 -> right, R2 -> front
    assert [infos[a]["node"] for a in env.agents] == [1, 0, 2]


def test_diamond_reshape_keeps_first_three_nodes():
    env = formation_env.parallel_env("paper_diamond")
    env.reset(seed=0)
    assert env.sim.node_mask[0].sum() == 3
    for _ in range(800):
        env.step({a: np.zeros(2) for a in env.agents})
    assert env.sim.node_mask[0].sum() == 4 and "robot_3" in env.agents


# Digests of main's `random` layouts (seeds 0-3) before the start area grew with N: every N the fixed
# start box could place draws the same layout, seed for seed.
MAIN_LAYOUTS = [
    (dict(num_robots=1),
     ['e8814e4b5eafc4ca', '3f0114e6379bf2df', 'c2e8797c78806906', 'a3ee26d539653c20']),
    (dict(num_robots=2),
     ['fc706c8168689430', 'd97053b8caa265ad', 'b351f09ac0ef8287', '4abe0a37e6db2a52']),
    (dict(num_robots=4),
     ['a7725be1184a184f', '7ca374dc4f44eb9d', 'e3357e7d8bd1fb3a', '083709378d13cf8c']),
    (dict(num_robots=8),
     ['22b6a29ec23934a0', 'c29b19d7a2ed53d5', 'daa1c144f4b19535', 'd99c067a41bd9ab2']),
    (dict(num_robots=16),
     ['11904952dd9ba679', '8d9a61eb3e34035d', '1c633163630f3476', '66c8407b0edd712e']),
    (dict(num_robots=24),
     ['197257d33c713c4b', '9a75ac975263ff60', '4888bba35cd9bf69', '4b29368636b3d212']),
    (dict(num_robots=6, shape="wedge", trajectory="any", num_obstacles=8),
     ['f30588de4c755aab', 'e19b33b00d8c2bbd', '5b35139499ee89d2', 'a92467978deced1b']),
    (dict(num_robots=12, shape="line", trajectory="arc", num_obstacles=6, final_clearance=0.05),
     ['8d28b3456f73fd21', '96f2f9357a470d27', '13232dfd938818bb', 'd7b8ae8f55ceca76']),
    (dict(num_robots=20, shape="polygon", trajectory="waypoints", min_separation=0.22, turn_rate=0.02),
     ['4aca507d7b0615ac', 'e8a227f192615f5b', '94a72f1d08ee8508', '0beb06605b031116']),
]


def _layout_digest(lay):
    h = hashlib.sha256()
    for a in (lay.robot_pose, lay.obstacle_pos, lay.obstacle_radius, lay.target, lay.waypoints,
              lay.formation_distance, lay.formation_angle):
        h.update(np.ascontiguousarray(a, float).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("overrides, digests", MAIN_LAYOUTS)
def test_random_draws_mains_layouts_seed_for_seed(overrides, digests):
    sc = get_scenario("random", **overrides)
    assert [_layout_digest(sc.sample(np.random.default_rng(seed))) for seed in range(4)] == digests



@pytest.mark.parametrize("n", [30, 100, 1024])
def test_random_places_any_number_of_robots(n):
    # Beyond the fixed box's capacity the start area grows: same least separation, obstacles
    # still outside it (ahead of its right edge or beyond its half-height).
    sc = get_scenario("random", num_robots=n, shape="grid", num_obstacles=6)
    lay = sc.sample(np.random.default_rng(n))
    xy = lay.robot_pose[:, :2]
    assert len(xy) == n and np.isfinite(xy).all()
    gaps = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)) + np.eye(n) * 9
    assert gaps.min() >= sc.min_separation
    (x0, x1), (y0, y1), h = sc._start
    assert x1 == -0.1 and y1 - y0 > 1.4 and (x0 <= xy[:, 0]).all() and (xy[:, 1] <= y1).all()
    c, r = lay.obstacle_pos[lay.obstacle_mask], lay.obstacle_radius[lay.obstacle_mask]
    assert len(c) == 6 and ((c[:, 0] >= 0.2 + r) | (np.abs(c[:, 1]) >= h + r)).all()


def test_swarm_scales_to_1024_robots_and_rejects_bad_sizes():
    sc = get_scenario("swarm")
    assert sc.num_robots == 64 and sc.dims()[:3] == (64, 8, 64)
    big = get_scenario("swarm", num_robots=1024)
    lay = big.sample(np.random.default_rng(0))
    assert lay.formation_mask[0].sum() == 1024 and np.isfinite(lay.robot_pose).all()
    for bad in (0, 2.5):
        with pytest.raises(ValueError, match="num_robots"):
            get_scenario("swarm", num_robots=bad)
    with pytest.raises(ValueError, match="closer than two robot radii"):
        get_scenario("swarm", spacing=0.1)
    with pytest.raises(ValueError, match="node move at"):  # a 32 x 32 grid turning: its corners outrun v_max
        get_scenario("swarm", num_robots=1024, trajectory="arc", turn_rate=0.05)
