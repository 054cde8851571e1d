"""Noise, observation delay and communication range (issue 24, items 4-5), measured on what the
robots observe and do; with every option off, episodes exactly as before."""

import math
import re

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import formation_env
from formation_env.scenarios import (ActuationNoiseSpec, FormationSpec, LidarSpec, PoseNoiseSpec, RobotSpec, Scenario,
                                     ScenarioError, StructureSpec, TrajectorySpec, scenario_from_dict)
from formation_env.sim.jit import arc
from test_sensing import _episode

DRAWS = 100_000
ALL_ON = {"pose_noise": {"position": 0.01, "heading": 0.02}, "observation_noise": 0.01,
          "actuation_noise": {"v": 0.01, "omega": 0.05}, "lidar": LidarSpec(beams=8, range=1.0, noise=0.01),
          "observation_delay": 2, "comm_range": 0.4}


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def _pair(steps, worlds=250, **noise):
    """Observations (steps + 1, B, N, size) of one episode of `random` (4 robots, 4 obstacles)
    with `noise` and without, the same seed and actions (observation noise alone leaves the
    world's course unchanged), and the layout."""
    runs = []
    for extra in ({}, noise):
        venv = formation_env.vector_env("random", num_worlds=worlds, seed=11, max_cycles=steps + 5,
                                        lidar=LidarSpec(beams=16, range=1.0, noise=extra.get("lidar_noise", 0.0)),
                                        **{k: v for k, v in extra.items() if k != "lidar_noise"})
        rng, (obs, _) = np.random.default_rng(0), venv.reset()
        seen = [obs]
        for _ in range(steps):
            obs, *_ = venv.step(rng.uniform(-1, 1, (worlds, 4, 2)))
            seen.append(obs)
        runs.append(np.array(seen, float))
    return runs[0], runs[1], venv.observation_layout


def _within(sample, sigma):
    assert sample.size >= DRAWS, sample.size
    assert abs(sample.std() / sigma - 1) < 0.05, (sample.std(), sigma)
    assert abs(sample.mean()) < 5 * sigma / math.sqrt(sample.size)


# --- the configured standard deviations -------------------------------------------------------

def test_pose_noise_moves_the_observed_node_by_the_configured_std():
    exact, noisy, lay = _pair(50, pose_noise={"position": 0.02})  # 51 observations x 250 worlds x 4 robots x 2 axes
    has = exact[..., lay.index("has_node")] > 0
    err = (noisy - exact)[..., 6:8][has]  # node (x, y) in the robot frame: -R(-theta) e
    _within(err.reshape(-1), 0.02)
    np.testing.assert_array_equal(noisy[..., 8:10], exact[..., 8:10])  # heading exact: relative heading unchanged
    np.testing.assert_array_equal(noisy[..., lay.lidar_slice], exact[..., lay.lidar_slice])  # the lidar is on the body


def test_heading_noise_turns_the_observed_node_heading_by_the_configured_std():
    exact, noisy, lay = _pair(100, pose_noise={"heading": 0.03})
    has = exact[..., lay.index("has_node")] > 0
    turn = np.arctan2(noisy[..., 9], noisy[..., 8]) - np.arctan2(exact[..., 9], exact[..., 8])
    _within(_wrap(turn[has]), 0.03)


def test_observation_noise_on_every_filled_slot():
    exact, noisy, lay = _pair(25, observation_noise=0.015)
    for part in (lay.obstacle_slice, lay.robot_slice):
        a, b = (x[..., part].reshape(*x.shape[:3], -1, 6) for x in (exact, noisy))
        filled = a[..., 0] > 0
        np.testing.assert_array_equal(b[..., 0], a[..., 0])  # the same bodies in the same slots
        np.testing.assert_array_equal(b[..., 3:], a[..., 3:])  # radius and velocity exact
        _within((b - a)[..., 1:3][filled].reshape(-1), 0.015)
    np.testing.assert_array_equal(noisy[..., :12], exact[..., :12])


def test_lidar_noise_on_readings_that_meet_something():
    exact, noisy, lay = _pair(120, lidar_noise=0.01)
    a, b = exact[..., lay.lidar_slice], noisy[..., lay.lidar_slice]
    assert (b >= 0).all() and (b <= 1.0).all()
    np.testing.assert_array_equal(b[a == 1.0], 1.0)  # no return: no noise
    mid = (a > 0.1) & (a < 0.9)  # clipping 10 sigma away
    _within((b - a)[mid], 0.01)


def _spread_out(n=50, **extra):
    """n robots 1 m apart on a line, nothing near them: every step moves them freely."""
    robots = [RobotSpec(x=float(i), y=0.0, heading=(-math.pi, math.pi)) for i in range(n)]
    structure = StructureSpec(trajectory=TrajectorySpec(kind="stationary"),
                              formation=FormationSpec(shape="line", num_nodes=2, spacing=0.3))
    return Scenario(robots=robots, structure=structure, **extra)


def test_actuation_noise_moves_the_robots_by_the_configured_std():
    sc = _spread_out(actuation_noise=ActuationNoiseSpec(v=0.01, omega=0.05))
    venv = formation_env.vector_env(sc, num_worlds=100, seed=3)
    venv.reset()
    sim, dt = venv.sim, venv.dt
    speeds, turns = [], []
    for _ in range(20):  # 20 steps x 100 worlds x 50 robots
        before = sim.world.pose.copy()
        venv.step(np.zeros((100, 50, 2)))  # commanded: v = v_max / 2, omega = 0
        after = sim.world.pose
        omega = _wrap(after[..., 2] - before[..., 2]) / dt
        half = 0.5 * omega * dt
        chord = np.hypot(*(after[..., :2] - before[..., :2]).transpose(2, 0, 1))
        speeds.append(chord / (dt * np.sin(half) / half) - 0.5 * sc.v_max)
        turns.append(omega)
        np.testing.assert_array_equal(sim.world.velocity, sim._controls)  # the robots report what they commanded
    _within(np.concatenate(speeds).ravel(), 0.01)
    _within(np.concatenate(turns).ravel(), 0.05)


def test_actuation_noise_stays_within_the_robot_limits():
    sc = _spread_out(5, actuation_noise=ActuationNoiseSpec(v=0.1, omega=3.0))
    venv = formation_env.vector_env(sc, num_worlds=50, seed=3)
    venv.reset()
    sim = venv.sim
    for a0 in (-1.0, 1.0):
        before = sim.world.pose.copy()
        venv.step(np.full((50, 5, 2), a0))
        omega = _wrap(sim.world.pose[..., 2] - before[..., 2]) / venv.dt
        assert (np.abs(omega) <= sc.omega_max + 1e-9).all()
        x, y, _ = arc(0.0, 0.0, 0.0, sc.v_max, 0.0, venv.dt)
        assert (np.hypot(*(sim.world.pose[..., :2] - before[..., :2]).transpose(2, 0, 1)) <= x + 1e-12).all()


# --- consistency, seeds -----------------------------------------------------------------------

def test_the_believed_pose_shifts_every_egocentric_entry_alike():
    """From the observed node (true world pose known) recover the believed pose; the obstacles,
    robots and nearest wall are then exactly where that pose sees them."""
    arena = (-1.5, 4.0, -1.0, 1.0)
    venv = formation_env.vector_env("corridor", num_worlds=3, seed=2, arena=arena, observe_walls=True,
                                    pose_noise=PoseNoiseSpec(position=0.05, heading=0.2))
    lay, rng, (obs, _) = venv.observation_layout, np.random.default_rng(1), venv.reset()
    sim, checked = venv.sim, 0
    for _ in range(30):
        obs, *_ = venv.step(rng.uniform(-1, 1, (3, venv.num_slots, 2)))
        wd = sim.world
        for b, i in zip(*np.nonzero(sim.present & (sim.assigned >= 0))):
            row, k = obs[b, i].astype(float), sim.assigned[b, i]
            node = sim.node_pos[b, k]
            theta = math.atan2(sim.node_dir[b, k, 1], sim.node_dir[b, k, 0]) - math.atan2(row[9], row[8])
            c, s = math.cos(theta), math.sin(theta)
            p = node - np.array([c * row[6] - s * row[7], s * row[6] + c * row[7]])
            assert 0 < np.hypot(*(p - wd.pose[b, i, :2])) < 0.5
            seen = row[lay.obstacle_slice].reshape(-1, 6)
            for slot in seen[seen[:, 0] > 0]:
                q = p + [c * slot[1] - s * slot[2], s * slot[1] + c * slot[2]]  # back to the world frame
                assert np.hypot(*(wd.obstacle_pos[b] - q).T).min() < 1e-5
                checked += 1
            gap = min(p[0] - arena[0], arena[1] - p[0], p[1] - arena[2], arena[3] - p[1]) - wd.radius[b, i]
            assert abs(row[lay.wall_slice][0] - max(gap, 0.0)) < 1e-5
    assert checked > 100


def _noisy_run(seed, worlds=3, steps=40, **extra):
    venv = formation_env.vector_env("corridor", num_worlds=worlds, seed=seed, max_cycles=25, **{**ALL_ON, **extra})
    rng, (obs, _) = np.random.default_rng(5), venv.reset()
    seen = [obs]
    for _ in range(steps):  # through an auto-reset
        obs, rew, *_ = venv.step(rng.uniform(-1, 1, (worlds, venv.num_slots, 2)))
        seen += [obs, rew, venv.sim.world.pose.copy()]
    return seen


def test_a_seed_gives_the_same_noisy_episode_and_another_seed_another():
    a, b, c = _noisy_run(4), _noisy_run(4), _noisy_run(5)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not all(np.array_equal(x, z) for x, z in zip(a, c))


def test_world_zero_of_a_noisy_vector_env_is_the_parallel_env():
    venv = formation_env.vector_env("corridor", num_worlds=2, seed=8, **ALL_ON)
    env = formation_env.parallel_env("corridor", **ALL_ON)
    obs_v, _ = venv.reset()
    obs_p, _ = env.reset(seed=8)
    rng = np.random.default_rng(2)
    for _ in range(30):
        for a in obs_p:
            np.testing.assert_array_equal(obs_v[0, env._slot[a]], obs_p[a])
        act = rng.uniform(-1, 1, (2, venv.num_slots, 2)).astype(np.float32)
        obs_v, *_ = venv.step(act)
        obs_p, *_ = env.step({a: act[0, env._slot[a]] for a in env.agents})


# --- every option off --------------------------------------------------------------------------

OFF = ({"pose_noise": None, "observation_noise": 0.0, "actuation_noise": None, "observation_delay": 0,
        "comm_range": math.inf},
       {"pose_noise": 0.0, "actuation_noise": {"v": 0.0, "omega": 0.0}, "comm_range": 1e9})  # on, but zero or all in reach


@pytest.mark.parametrize("name", formation_env.scenario_names())
def test_options_off_or_zero_change_no_episode(name):
    layout, base = _episode(name)
    for overrides in OFF:
        other_layout, other = _episode(name, **overrides)
        assert other_layout == layout
        for a, b in zip(base, other):
            np.testing.assert_array_equal(a, b)


# --- delay ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("name,delay", [("breakdown", 3), ("corridor", 1), ("swarm8", 5)])
def test_the_delayed_observation_is_the_undelayed_one_of_delay_steps_ago(name, delay):
    """Per robot: its observation at t is the undelayed one of t - delay, the first one of its
    episode (or since it joined) while fewer steps have passed; zero when it is not there;
    through auto-resets of single worlds."""
    runs = []
    for d in (0, delay):
        venv = formation_env.vector_env(name, num_worlds=3, seed=1, max_cycles=40, observation_delay=d)
        rng, (obs, info) = np.random.default_rng(0), venv.reset()
        seen = [(obs, info["active"], np.zeros(3, bool))]
        for _ in range(100):
            obs, _, term, _, info = venv.step(rng.uniform(-1, 1, (3, venv.num_slots, 2)))
            done = info["done"]
            seen.append((obs, info["active"] | (term & ~done[:, None]), done))
        runs.append(seen)
    history, checked = {}, 0  # (world, robot) -> its undelayed rows since it appeared
    for (plain, observed, done), (late, _, _) in zip(*runs):
        history = {k: v for k, v in history.items() if not done[k[0]]}  # a new episode there
        for b, i in np.ndindex(observed.shape):
            if not observed[b, i]:
                history.pop((b, i), None)
                assert not late[b, i].any() and not plain[b, i].any()
                continue
            checked += 1
            rows = history.setdefault((b, i), [])
            rows.append(plain[b, i])
            np.testing.assert_array_equal(late[b, i], rows[max(len(rows) - 1 - delay, 0)])
    assert checked > 300 and any(d.any() for _, _, d in runs[0])


def test_the_delay_counts_engine_steps():
    """With action_repeat = 2 and a delay of 2 engine steps, each decision sees the undelayed
    observation of the decision before."""
    runs = []
    for d in (0, 2):
        venv = formation_env.vector_env("corridor", num_worlds=2, seed=6, action_repeat=2, observation_delay=d)
        rng, (obs, _) = np.random.default_rng(0), venv.reset()
        seen = [obs]
        for _ in range(20):
            seen.append(venv.step(rng.uniform(-1, 1, (2, venv.num_slots, 2)))[0])
        runs.append(seen)
    for k in range(1, 21):
        np.testing.assert_array_equal(runs[1][k], runs[0][k - 1])


def test_the_sb3_adapter_serves_the_delayed_observations():
    pytest.importorskip("stable_baselines3")
    from formation_env.envs.sb3_vec import FormationSB3VecEnv

    kwargs = {"scenario": "corridor", "num_worlds": 2, "seed": 3, "observation_delay": 2, "pose_noise": 0.01}
    sb3, venv = FormationSB3VecEnv(**kwargs), formation_env.vector_env(**kwargs)
    rows, (obs, _) = sb3.reset(), venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(10):
        np.testing.assert_array_equal(rows, obs.reshape(rows.shape))
        act = rng.uniform(-1, 1, (2, venv.num_slots, 2)).astype(np.float32)
        sb3.step_async(act.reshape(-1, 2))
        rows = sb3.step_wait()[0]
        obs = venv.step(act)[0]


# --- communication range -----------------------------------------------------------------------

def _two(apart, comm_range, **extra):
    """Robots 1 and 2 `apart` m behind one another on the x axis, both nearest node 0."""
    robots = [RobotSpec(x=-0.3, y=0.0, heading=0.0), RobotSpec(x=-0.3 - apart, y=0.0, heading=0.0)]
    structure = StructureSpec(trajectory=TrajectorySpec(kind="stationary"),
                              formation=FormationSpec(nodes=((0.0, 0.0), (0.4, math.pi / 2))))
    return Scenario(robots=robots, structure=structure, comm_range=comm_range, hysteresis=0.0, **extra)


@pytest.mark.parametrize("apart,comm_range,nodes", [(0.5, 1.0, [0, 1]), (0.5, 0.4, [0, 0]), (0.5, math.inf, [0, 1])])
def test_a_robot_that_does_not_hear_the_one_before_it_takes_its_node(apart, comm_range, nodes):
    env = formation_env.parallel_env(_two(apart, comm_range))
    obs, infos = env.reset(seed=0)
    assert [infos[a]["node"] for a in env.agents] == nodes
    assert [obs[a][env.observation_layout.index("node_index")] for a in env.agents] == nodes


def test_out_of_range_a_robot_keeps_the_last_state_it_heard_seen_from_where_it_is_now():
    """Robot 2 stands and turns, robot 1 drives away: once out of range its slot holds the
    position and velocity robot 2 heard last, in robot 2's frame of now."""
    env = formation_env.parallel_env(_two(0.3, 0.5, max_cycles=60))
    env.reset(seed=0)
    sim, lay = env.sim, env.observation_layout
    last, out_of_range = None, 0
    for _ in range(50):
        obs, *_ = env.step({"robot_0": np.array([1.0, 0.0], np.float32), "robot_1": np.array([-1.0, 0.5], np.float32)})
        pose, v = sim.world.pose[0], sim.world.velocity[0]
        if np.hypot(*(pose[0, :2] - pose[1, :2])) <= 0.5:
            last = np.array([*pose[0, :2], v[0, 0] * math.cos(pose[0, 2]), v[0, 0] * math.sin(pose[0, 2])])
        else:
            out_of_range += 1
        c, s = math.cos(pose[1, 2]), math.sin(pose[1, 2])
        d = last[:2] - pose[1, :2]
        expect = [1.0, c * d[0] + s * d[1], c * d[1] - s * d[0], sim.world.radius[0, 0],
                  c * last[2] + s * last[3], c * last[3] - s * last[2]]
        np.testing.assert_allclose(obs["robot_1"][lay.robot_slice][:6], expect, rtol=0, atol=1e-6)
    assert out_of_range > 10


def test_parallel_api_with_lidar_noise_delay_and_comm_range():
    parallel_api_test(formation_env.parallel_env("breakdown", max_cycles=120, **ALL_ON), num_cycles=120)
    parallel_seed_test(lambda: formation_env.parallel_env("breakdown", max_cycles=60, **ALL_ON), num_cycles=60)


# --- bad values ----------------------------------------------------------------------------------

BAD = [
    ({"pose_noise": -0.01}, "scenario.pose_noise.position must be a finite number >= 0 m, got -0.01"),
    ({"pose_noise": {"heading": math.nan}}, "scenario.pose_noise.heading must be a finite number >= 0 rad, got nan"),
    ({"pose_noise": {"position": math.inf}}, "scenario.pose_noise.position must be a finite number >= 0 m, got inf"),
    ({"pose_noise": {"x": 0.1}}, "scenario.pose_noise has unknown field(s) ['x']; valid: ['heading', 'position']"),
    ({"pose_noise": "0.1"}, "scenario.pose_noise must be a table {heading, position} or a number, got '0.1'"),
    ({"observation_noise": -1.0}, "scenario.observation_noise must be a finite number >= 0 m, got -1.0"),
    ({"observation_noise": math.nan}, "scenario.observation_noise must be a finite number >= 0 m, got nan"),
    ({"actuation_noise": {"v": -0.1}}, "scenario.actuation_noise.v must be a finite number >= 0 m/s, got -0.1"),
    ({"actuation_noise": {"omega": math.nan}}, "scenario.actuation_noise.omega must be a finite number >= 0 rad/s, got nan"),
    ({"actuation_noise": 0.1}, "scenario.actuation_noise must be a table {omega, v}, got 0.1"),
    ({"lidar": LidarSpec(beams=4, range=1.0, noise=-0.1)}, "scenario.lidar.noise must be a finite number >= 0 m, got -0.1"),
    ({"observation_delay": 1.5}, "scenario.observation_delay must be an int >= 0 (steps), got 1.5"),
    ({"observation_delay": -1}, "scenario.observation_delay must be an int >= 0 (steps), got -1"),
    ({"observation_delay": True}, "scenario.observation_delay must be an int >= 0 (steps), got True"),
    ({"comm_range": 0.0}, "scenario.comm_range must be > 0 m (or inf), got 0.0"),
    ({"comm_range": math.nan}, "scenario.comm_range must be > 0 m (or inf), got nan"),
]


@pytest.mark.parametrize("overrides,message", BAD, ids=[str(i) for i in range(len(BAD))])
def test_bad_values_are_named(overrides, message):
    for name in ("corridor", "random"):
        with pytest.raises(ScenarioError, match=re.escape(message)):
            formation_env.get_scenario(name, **overrides)


def test_the_toml_fields_and_the_scalar_shorthand():
    base = {"robots": [{"x": 0.0, "y": 0.0}]}
    sc = scenario_from_dict({**base, "pose_noise": 0.01, "actuation_noise": {"v": 0.02}, "observation_delay": 2,
                             "comm_range": 0.5, "observation_noise": 0.003, "lidar": {"beams": 4, "range": 1.0, "noise": 0.01}})
    assert sc.pose_noise == PoseNoiseSpec(position=0.01, heading=0.0)
    assert sc.actuation_noise == ActuationNoiseSpec(v=0.02, omega=0.0)
    assert (sc.observation_delay, sc.comm_range, sc.observation_noise, sc.lidar.noise) == (2, 0.5, 0.003, 0.01)
    assert scenario_from_dict({**base, "pose_noise": {"heading": 0.1}}).pose_noise == PoseNoiseSpec(0.0, 0.1)
    with pytest.raises(ScenarioError, match="scenario.observation_delay must be an integer, got 1.5"):
        scenario_from_dict({**base, "observation_delay": 1.5})
    assert formation_env.get_scenario("random", pose_noise=0.02).pose_noise == PoseNoiseSpec(0.02, 0.0)


def test_a_simulation_with_noise_needs_generators():
    from formation_env.sim.simulation import Simulation

    sc = formation_env.get_scenario("corridor", observation_noise=0.01)
    with pytest.raises(ValueError, match="needs the episode's generators"):
        Simulation(sc).reset([sc.sample(np.random.default_rng(0))])


def test_algorithm_1_on_what_each_robot_heard():
    """Robot 1 hears robot 0 (this step's choice), robot 2 hears nobody and keeps the stale
    choices it heard before: robot 0 at node 1 (now at node 0) and robot 1 at node 2."""
    from formation_env.sim.assignment import heard_dictatorship

    dist = np.array([[0.1, 0.5, 0.9], [0.2, 0.3, 0.8], [0.3, 0.2, 0.1]])
    args = dist, np.ones(3, bool), np.ones(3, bool), np.array([1, 2, 3]), np.full(3, -1), 0.0
    out, order, taken = np.empty(3, np.int64), np.empty(3, np.int64), np.empty(3, bool)
    heard = np.array([[1, 1, 0], [1, 1, 0], [0, 0, 1]], bool)
    known = np.array([[-1, -1, -1], [-1, -1, -1], [1, 2, -1]])
    heard_dictatorship(*args, out, order, taken, heard, known)
    assert out.tolist() == [0, 1, 0]  # robot 2 takes node 0, robot 0's: a conflict
    assert known.tolist() == [[-1, -1, -1], [0, -1, -1], [1, 2, -1]]  # robot 1 heard robot 0 choose node 0
    heard[:] = True  # everybody in range: Algorithm 1 itself
    heard_dictatorship(*args, out, order, taken, heard, known)
    assert out.tolist() == [0, 1, 2] and known[2].tolist() == [0, 1, -1]
    present = np.array([False, True, True])  # a robot that is not there holds no node for anyone
    heard[:] = False
    heard_dictatorship(dist, np.ones(3, bool), present, np.array([1, 2, 3]), np.full(3, -1), 0.0, out, order, taken,
                       heard, known)
    assert out.tolist() == [-1, 0, 2]
