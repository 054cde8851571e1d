"""The neighbour grid (issue 23, item 1): the fine grid gives exactly what one cell, which is the
all-pairs search through the same code, gives: the same contacts and events, the same resolved
poses, the same gaps and the same bodies in the same observation slots, on random dense worlds
with bodies exactly on cell borders and on every bundled scenario."""

import hashlib

import numpy as np
import pytest

import formation_env
from formation_env.sim.grid import SINGLE_CELL_BODIES
from formation_env.sim.observations import ObservationLayout, observe_worlds
from formation_env.sim.structure import Nodes
from formation_env.sim.uncertainty import exact
from formation_env.sim.world import World

ONE_CELL, FINE = 10 ** 9, 0  # World.single_cell: the all-pairs search, the finest grid at any size
R = 0.0625  # m: cells of 2 R = 1/8 m, so that multiples of 1/8 lie exactly on cell borders


def dense_world(seed, b=3, n=70, m=30, arena=None):
    """b worlds of n robots and m obstacles packed into about 1.5 m x 1.5 m: a third of the
    centres on multiples of the cell side (cell borders and corners), pairs exactly touching,
    a few robots inactive and an obstacle slot unused; radii R or R/2."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 1.5, (b, n + m, 2))
    pos[:, ::3] = np.round(pos[:, ::3] / (2 * R)) * (2 * R)
    radius = np.where(rng.random((b, n + m)) < 0.7, R, R / 2)
    pos[:, 1::7] = pos[:, 0::7][:, :pos[:, 1::7].shape[1]] + [radius[0, 0] * 2, 0.0]  # touching pairs (mostly)
    active = rng.random((b, n)) < 0.9
    mask = rng.random((b, m)) < 0.95
    return World(pose=np.concatenate([pos[:, :n], rng.uniform(-np.pi, np.pi, (b, n, 1))], -1),
                 velocity=np.zeros((b, n, 2)), radius=radius[:, :n].copy(), active=active,
                 obstacle_pos=pos[:, n:].copy(), obstacle_vel=np.zeros((b, m, 2)), obstacle_radius=radius[:, n:].copy(),
                 obstacle_mask=mask, arena=np.array([arena or (-np.inf, np.inf, -np.inf, np.inf)] * b, float),
                 t=np.zeros(b))


def _observe(world, layout):
    b, n = world.active.shape
    nodes = Nodes(np.zeros((b, 1, 2)), np.zeros((b, 1, 2)), np.zeros((b, 1, 2)))
    out = np.full((b, n, layout.size), np.nan)
    observe_worlds(out, world.kernel_state(), nodes, np.full((b, n), -1), np.zeros(b), layout.slots(), world.active, 0,
                   b, world.kernel_grid(), exact(b))
    return out


def _trace(monkeypatch, single, seed, arena, steps=12):
    """What a dense world gives under World.single_cell = single: contacts, overlaps, gaps and
    observations, then over `steps` random steps the poses, events and contacts."""
    monkeypatch.setattr(World, "single_cell", single)
    world = dense_world(seed, arena=arena)
    world.refresh_contacts()
    layout = ObservationLayout(obstacles=5, robots=6, sensing_range=0.4, beams=16, lidar_range=0.5)
    wide = ObservationLayout(obstacles=3, robots=40)  # more slots than bodies in sensing range: padding
    out = [tuple(np.copy(a) for a in world.touch), world.overlaps(), *world.min_gaps(), _observe(world, layout),
           _observe(world, wide)]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        counts = world.step(np.stack([rng.uniform(-0.6, 0.6, world.active.shape),
                                      rng.uniform(-2.0, 2.0, world.active.shape)], -1), 0.05)
        out += [world.pose.copy(), counts, tuple(np.copy(a) for a in world.touch), _observe(world, layout)]
    return out, world


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("arena", [None, (-0.05, 1.4, 0.02, 1.55)])
def test_fine_grid_gives_what_one_cell_gives_on_dense_worlds(monkeypatch, seed, arena):
    fine, world = _trace(monkeypatch, FINE, seed, arena)
    assert (world.kernel_grid().shape[:, 0] > 4).all()  # really many cells
    one, world = _trace(monkeypatch, ONE_CELL, seed, arena)
    assert (world.kernel_grid().shape == 1).all()
    assert fine[0][0].any() and fine[1].any()  # touching and overlapping bodies were there to find
    for a, b in zip(fine, one):
        for x, y in zip(a if isinstance(a, tuple) else (a,), b if isinstance(b, tuple) else (b,)):
            np.testing.assert_array_equal(x, y)


# The poses, events and contacts of the dense worlds over 40 random steps of 0.1 s, recorded on
# 605c184, where every projection pass and put-back round looked from every robot; the engine,
# which looks only from the robots that moved and those they may touch (`world._resolve`), must
# reproduce them exactly.
SWEEPS_DIGEST = "c5483b2d70d624d8"


def test_the_overlap_resolution_gives_what_full_sweeps_gave():
    digest = hashlib.sha256()
    for seed in range(4):
        for arena in (None, (-0.05, 1.4, 0.02, 1.55)):
            world = dense_world(seed, arena=arena)
            rng = np.random.default_rng(seed)
            for _ in range(40):
                counts = world.step(np.stack([rng.uniform(-1.0, 1.0, world.active.shape),
                                              rng.uniform(-3.0, 3.0, world.active.shape)], -1), 0.1)
                for a in (world.pose, counts, *world.touch):
                    digest.update(np.ascontiguousarray(a).tobytes())
    assert digest.hexdigest()[:16] == SWEEPS_DIGEST


def test_a_far_flung_robot_does_not_break_the_grid(monkeypatch):
    """One robot 1e6 m away in an unbounded world: the grid still has at most a few cells a
    body, and finds what one cell finds."""
    runs = []
    for single in (FINE, ONE_CELL):
        monkeypatch.setattr(World, "single_cell", single)
        world = dense_world(7, b=1)
        world.pose[0, 5, :2] = (1e6, -3e5)
        world.refresh_contacts()
        g = world.kernel_grid()
        assert g.shape[0, 0].prod() <= 4 * world.active.sum() + 1
        runs.append((world.min_gaps(), _observe(world, ObservationLayout(obstacles=4, robots=4))))
    for a, b in zip(runs[0][0] + (runs[0][1],), runs[1][0] + (runs[1][1],)):
        np.testing.assert_array_equal(a, b)


def _episode(monkeypatch, single, name, steps=400):
    monkeypatch.setattr(World, "single_cell", single)
    env = formation_env.parallel_env(name)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(4)
    out = [obs]
    for _ in range(steps):
        if not env.agents:
            break
        step = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
        out.append((step, env.sim.world.pose.copy(), env.sim.contacts.copy()))
    return out


@pytest.mark.parametrize("name", formation_env.scenario_names())
def test_every_bundled_scenario_runs_the_same_episode_on_the_fine_grid(monkeypatch, name):
    """400 steps of random actions: observations, rewards, ends, infos, poses and contact events
    of the finest grid are those of one cell (the all-pairs search)."""
    fine, one = _episode(monkeypatch, FINE, name), _episode(monkeypatch, ONE_CELL, name)
    assert len(fine) == len(one)
    for a, b in zip(fine[1:], one[1:]):
        (obs_a, rew_a, term_a, trunc_a, info_a), pose_a, counts_a = a
        (obs_b, rew_b, term_b, trunc_b, info_b), pose_b, counts_b = b
        assert (rew_a, term_a, trunc_a) == (rew_b, term_b, trunc_b)
        assert {k: str(v) for k, v in info_a.items()} == {k: str(v) for k, v in info_b.items()}
        assert obs_a.keys() == obs_b.keys() and all(np.array_equal(obs_a[k], obs_b[k]) for k in obs_a)
        np.testing.assert_array_equal(pose_a, pose_b)
        np.testing.assert_array_equal(counts_a, counts_b)


def test_small_worlds_get_one_cell():
    """The documented rule: up to SINGLE_CELL_BODIES robots (or obstacles) a world, one cell."""
    env = formation_env.vector_env("random", num_worlds=2, seed=0, num_robots=4, num_obstacles=4)
    env.reset()
    env.step(np.zeros((2, 4, 2)))
    assert (env.sim.world.kernel_grid().shape == 1).all() and SINGLE_CELL_BODIES >= 4
