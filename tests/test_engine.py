"""The single-source engine: determinism, its two step paths, the debugging switch, kernels."""

import os
import subprocess
import sys

import numba
import numpy as np
import pytest

import formation_env
from formation_env.sim import assignment, observations, rewards, simulation, step, structure, uncertainty, world
from formation_env.sim.simulation import Simulation
from formation_env.sim.structure import Nodes
from formation_env.sim.uncertainty import exact

CASES = [("paper_diamond", {}, 900), ("breakdown", {}, 700),
         ("random", {"num_robots": 6, "num_obstacles": 8, "arena": (-1.3, 4.0, -1.5, 1.5)}, 300),
         ("random", {"assignment": "optimal"}, 200), ("random", {"assignment": "fixed"}, 200)]


def vector_rollout(name, kw, steps, worlds=3, seed=1):
    venv = formation_env.vector_env(name, num_worlds=worlds, seed=seed, **kw)
    obs, _ = venv.reset()
    rng = np.random.default_rng(seed)
    trace = [obs]
    for _ in range(steps):
        obs, rew, term, trunc, info = venv.step(rng.uniform(-1, 1, (worlds, venv.num_slots, 2)).astype(np.float32))
        trace += [obs, rew, term, trunc, info["collisions"], info["node"], venv.sim.world.pose.copy()]
    return trace


def same(a, b):
    return len(a) == len(b) and all(np.asarray(x).tobytes() == np.asarray(y).tobytes() for x, y in zip(a, b))


@pytest.mark.parametrize("name, kw, steps", CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_same_seed_same_episode_bit_for_bit(name, kw, steps):
    assert same(vector_rollout(name, kw, steps), vector_rollout(name, kw, steps))


@pytest.mark.parametrize("name, kw, steps", CASES[:3], ids=lambda c: str(c)[:14])
def test_steps_with_and_without_events_are_the_same_stages(monkeypatch, name, kw, steps):
    """A step without events runs every stage in one call: forcing every step down the event
    path (PHYSICS, events checked, then the rest) gives the same episode."""
    quiet = vector_rollout(name, kw, steps)
    schedule = Simulation._schedule

    def never_quiet(self):
        schedule(self)
        self._quiet = 0

    monkeypatch.setattr(Simulation, "_schedule", never_quiet)
    assert same(quiet, vector_rollout(name, kw, steps))


def test_max_cycles_set_mid_episode_reaches_the_step():
    env = formation_env.parallel_env("paper_obstacles")
    env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    env.max_cycles = 20
    obs, _, _, trunc, _ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    progress = env.observation_layout.index("progress")
    assert obs["robot_0"][progress] == np.float32(11 / 20)
    for _ in range(9):
        obs, _, _, trunc, _ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert all(trunc.values()) and not env.agents


def test_observation_kernel_writes_every_entry():
    venv = formation_env.vector_env("random", num_worlds=4, seed=2, num_robots=3, num_obstacles=1, observed_obstacles=4,
                                    observed_robots=5)
    venv.reset()
    sim = venv.sim
    out = np.full((4, 3, sim.layout.size), np.nan, np.float32)
    nodes = Nodes(sim.node_pos, sim.node_vel, sim.node_dir)
    observations.observe_worlds(out, sim.world.kernel_state(), nodes, sim.assigned, np.zeros(4), sim.layout.slots(),
                                sim.observed, 0, 4, sim.world.kernel_grid(), exact(4))
    assert np.isfinite(out).all()
    np.testing.assert_array_equal(out, sim.observations())


def test_every_stage_is_compiled():
    stages = [world.step_world, world.touch_now, structure.place_nodes, observations.observe_worlds, rewards.reward_world,
              step.run, uncertainty.actuate, uncertainty.hear, assignment.heard_dictatorship]
    assert all(isinstance(fn, numba.core.registry.CPUDispatcher) for fn in stages)
    assert simulation.run is step.run


SNIPPET = """
import numpy as np, formation_env
venv = formation_env.vector_env("paper_obstacles", num_worlds=2, seed=3)
venv.reset()
rng = np.random.default_rng(0)
for _ in range(15):
    obs, rew, *_ = venv.step(rng.uniform(-1, 1, (2, venv.num_slots, 2)))
np.save({path!r}, np.concatenate([obs.ravel(), rew.ravel(), venv.sim.world.pose.ravel()]))
"""


def test_numba_disable_jit_runs_the_same_code_as_plain_python(tmp_path):
    """NUMBA_DISABLE_JIT=1, the documented way to step through a stage in a debugger, runs the
    very kernels as Python and gives the compiled episode."""
    runs = {}
    for switch in ("0", "1"):
        path = tmp_path / f"jit{switch}.npy"
        subprocess.run([sys.executable, "-c", SNIPPET.format(path=str(path))], check=True, timeout=600,
                       env={**os.environ, "NUMBA_DISABLE_JIT": switch})
        runs[switch] = np.load(path)
    np.testing.assert_allclose(runs["1"], runs["0"], rtol=0, atol=1e-9)


def test_a_kernel_is_cached_under_a_stamp_of_every_kernel_source(tmp_path):
    """numba checks a cached kernel against its own file only; ours are stamped with all of
    the package's kernel sources, so an edit of a callee's file (world.py for step.py's kernels)
    makes every cached kernel stale."""
    from formation_env.policies.reference import driver
    from formation_env.sim.jit import KernelCache, sources_stamp

    for fn in (world.step_world, step.run, driver.act):
        assert isinstance(fn._cache._impl._locator, KernelCache)
        assert fn._cache._impl._locator.get_source_stamp() == sources_stamp()
    for folder in ("sim", "policies/reference"):
        (tmp_path / folder).mkdir(parents=True)
        (tmp_path / folder / "a.py").write_text("x = 1\n")
    (tmp_path / "outside.py").write_text("z = 1\n")
    before = sources_stamp(tmp_path)
    (tmp_path / "outside.py").write_text("z = 2\n")  # not a kernel source
    assert sources_stamp.__wrapped__(tmp_path) == before
    (tmp_path / "policies/reference/a.py").write_text("x = 2\n")
    assert sources_stamp.__wrapped__(tmp_path) != before
