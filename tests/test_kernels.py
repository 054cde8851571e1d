"""The compiled kernels (numba) give the numpy engine's episodes bit for bit."""

import numpy as np
import pytest

import formation_env
from formation_env import kernels
from formation_env.policies import make_policy
from formation_env.scenarios.spec import RewardWeights

pytestmark = pytest.mark.skipif(not kernels.available, reason="numba is not installed (the `fast` extra)")

CASES = [
    ("random", dict(num_worlds=32, num_robots=4, num_obstacles=4), 200),
    ("random", dict(num_worlds=8, num_robots=10, num_obstacles=10), 200),  # crowded: many clashes
    ("random", dict(num_worlds=3, num_robots=2, num_obstacles=0), 100),
    ("paper_diamond", dict(num_worlds=2), 850),  # a robot joins at 40 s (step 800), the formation reshapes
    ("breakdown", dict(num_worlds=2), 650),  # a robot leaves at 30 s (step 600)
    ("corridor", dict(num_worlds=2), 300),  # walls
    ("swarm8", dict(num_worlds=2), 300),
    ("paper_obstacles", dict(num_worlds=2, allow_reverse=True, reward=RewardWeights(  # every reward term
        distance=1.0, collision=2.0, contact=0.5, turning=0.1, precision=0.3, proximity=0.2, per_second=True)), 300),
]


def _run(compiled, name, kw, steps, policy=None):
    """Every output and the world state of an episode under seeded random (or policy) actions."""
    old = kernels.enabled
    kernels.enabled = compiled
    try:
        venv = formation_env.vector_env(name, seed=3, **kw)
        obs, info = venv.reset()
        act = make_policy(policy, venv) if policy else None
        rng = np.random.default_rng(0)
        record = [obs]
        for _ in range(steps):
            a = act.act_batch(obs) if act else rng.uniform(-1, 1, (venv.num_worlds, venv.num_slots, 2))
            obs, rew, term, trunc, info = venv.step(a)
            wd = venv.sim.world
            record += [obs, rew, term, trunc, info["active"], wd.pose.copy(), wd.touching.copy(),
                       venv.sim.assigned.copy(), venv.sim.distance_error.copy(), venv.sim.contacts_robot.copy(),
                       venv.sim.contacts_obstacle.copy(), venv.sim.contacts_wall.copy()]
        return record
    finally:
        kernels.enabled = old


def _assert_same_bits(a, b):
    assert len(a) == len(b)
    for k, (x, y) in enumerate(zip(a, b)):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape, k
        assert x.tobytes() == y.tobytes(), f"record {k} differs, max |diff| {np.max(np.abs(x - y))}"


@pytest.mark.parametrize("name, kw, steps", CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_compiled_episode_equals_numpy_episode(name, kw, steps):
    _assert_same_bits(_run(False, name, kw, steps), _run(True, name, kw, steps))


def test_steps_with_and_without_events_both_equal_numpy(monkeypatch):
    """A step without events runs as one kernel call (quiet_step), one with events stage by
    stage (the events in numpy between step_world and after_events): paper_diamond has both
    (a robot joins, the formation reshapes), and its compiled episode is numpy's."""
    calls = dict.fromkeys(["quiet_step", "after_events"], 0)
    for name in calls:
        def counted(*args, _kernel=getattr(kernels, name), _name=name, **kw):
            calls[_name] += 1
            return _kernel(*args, **kw)
        monkeypatch.setattr(kernels, name, counted)
    name, kw, steps = CASES[3]
    _assert_same_bits(_run(False, name, kw, steps), _run(True, name, kw, steps))
    assert calls["quiet_step"] > 0 and calls["after_events"] > 0, calls
    assert calls["quiet_step"] + calls["after_events"] == steps


def test_max_cycles_set_mid_episode_reaches_the_compiled_step():
    """A new max_cycles takes effect at the next step with the kernels as in numpy: in the
    observed progress min(step / max_cycles, 1) (column 3) and in the truncation at it (the
    quiet step's kernel keeps its arguments between steps)."""
    runs = []
    for compiled in (False, True):
        old = kernels.enabled
        kernels.enabled = compiled
        try:
            venv = formation_env.vector_env("random", num_worlds=4, seed=3, num_robots=3, num_obstacles=2)
            venv.reset()
            rng = np.random.default_rng(0)
            record = []
            for k in range(1, 61):
                if k == 21:
                    venv.sim.max_cycles = 40
                obs, _, _, trunc, info = venv.step(rng.uniform(-1, 1, (4, 3, 2)))
                record += [obs, trunc, info["done"]]
            runs.append(record)
        finally:
            kernels.enabled = old
        assert np.all(runs[-1][3 * 20][..., 3] == np.float32(21 / 40))  # step 21: every robot is here
        assert runs[-1][3 * 39 + 2].all() and not runs[-1][3 * 38 + 2].any()  # every world ends at step 40
    _assert_same_bits(*runs)


@pytest.mark.parametrize("name, kw, steps", [CASES[0], CASES[1], CASES[2], CASES[3]], ids=lambda c: str(c)[:12])
def test_threaded_kernels_equal_numpy(monkeypatch, name, kw, steps):
    """Worlds shared out among threads (odd shares too: 3 worlds on 2 threads) give the same bits."""
    from formation_env.kernels import _numba

    monkeypatch.setitem(_numba._threads, "on", True)
    if not _numba.threads_usable():
        pytest.skip("numba has one thread here, or no OpenMP / TBB threading layer")
    monkeypatch.setattr(_numba, "THREADED_FROM", 0)
    _assert_same_bits(_run(False, name, kw, steps), _run(True, name, kw, steps))


def test_observation_kernel_writes_every_entry():
    """The compiled observations start from uninitialised memory: padding slots are written too."""
    venv = formation_env.vector_env("random", num_worlds=3, seed=1, num_robots=2, num_obstacles=1,
                                    observed_obstacles=3, observed_robots=3)
    venv.reset()
    sim, lay, wd = venv.sim, venv.sim.layout, venv.sim.world
    for _ in range(5):
        venv.step(np.full((3, 2, 2), 0.5))
    old = kernels.enabled
    kernels.enabled = False
    try:
        expected = lay.build(sim)
    finally:
        kernels.enabled = old
    out = np.full(expected.shape, np.nan, np.float32)
    kernels.observe(out, wd.pose, wd.velocity, wd.radius, wd.active, sim.step_count, sim.max_cycles, sim.assigned,
                    sim.node_pos,
                    sim.node_vel, sim.node_dir, lay.obstacles, lay.obstacle_slice.start, wd.obstacle_pos,
                    wd.obstacle_vel, wd.obstacle_radius, wd.obstacle_mask, lay.robots, lay.robot_slice.start,
                    sim.present | sim.terminated, batch=(3, 2))
    assert out.tobytes() == expected.tobytes()


def _edge_world():
    """One arena world built to hit the corners of overlap resolution: two robots on the same
    centre, one on an obstacle's centre, a pile of three, robots at -0.0 (one inactive)."""
    from formation_env.world import World

    xy = [(0.0, 0.0), (0.0, 0.0), (1.0, 1.0), (-0.0, -0.5), (0.3, 0.3), (0.34, 0.3), (0.32, 0.33), (-0.0, -1.0)]
    n = len(xy)
    pose = np.array([(x, y, 0.1 * i) for i, (x, y) in enumerate(xy)])[None]
    active = np.ones((1, n), bool)
    active[0, 7] = False
    return World(pose=pose, velocity=np.zeros((1, n, 2)), radius=np.full((1, n), 0.065), active=active,
                 obstacle_pos=np.array([[[1.0, 1.0], [-0.05, -0.5]]]), obstacle_vel=np.zeros((1, 2, 2)),
                 obstacle_radius=np.array([[0.1, 0.2]]), obstacle_mask=np.ones((1, 2), bool),
                 arena=np.array([[-0.3, 2.0, -1.0, 2.0]]), t=np.zeros(1))


def test_overlap_resolution_edge_cases_equal_numpy():
    """Coincident centres (+x push for both robots of a pair), a robot on an obstacle's centre,
    signs of zeros and the put-back fallback: the compiled step gives numpy's bits."""
    controls = np.tile([0.1, 0.5], (1, 8, 1))
    controls[0, :3] = 0.0  # still robots keep their centres exactly: the coincidences hold
    runs = []
    for compiled in (False, True):
        old, kernels.enabled = kernels.enabled, compiled
        try:
            wd = _edge_world()
            record = []
            for _ in range(3):
                ev = wd.step(controls, 0.05)
                record += [wd.pose.copy(), wd.touching.copy(), ev]
            runs.append(record)
        finally:
            kernels.enabled = old
    _assert_same_bits(*runs)
    pose = runs[0][0][0]
    assert np.isclose(pose[0, 0] - pose[1, 0], 0.13) and pose[0, 1] == pose[1, 1]  # apart along x
    assert np.isclose(pose[2, 0] - 1.0, 0.165) and pose[2, 1] == 1.0  # off the obstacle's centre along +x


def test_threads_are_off_unless_asked():
    """Off by default, and nothing starts numba's threads (the env, the benchmark's bookkeeping):
    GNU OpenMP, once started, slows torch in the same process."""
    import os
    import subprocess
    import sys

    script = ("import numpy as np, formation_env, benchmarks\nimport numba.np.ufunc.parallel as par\n"
              "v = formation_env.vector_env('random', num_worlds=128, seed=0, num_robots=4, num_obstacles=4)\n"
              "v.reset(); v.step(np.zeros((128, 4, 2))); benchmarks._threads()\nprint(par._is_initialized)\n")
    env = {k: v for k, v in os.environ.items() if k != "FORMATION_ENV_THREADED"}
    root = __import__("pathlib").Path(__file__).resolve().parents[1]  # where `benchmarks` is importable
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, env=env,
                         cwd=root).stdout
    assert out.strip() == "False"  # numba's threading layer (GNU OpenMP here) never started


def test_compiled_equals_numpy_under_the_reference_controller():
    args = ("paper_obstacles", dict(num_worlds=2), 400)
    _assert_same_bits(_run(False, *args, policy="reference"), _run(True, *args, policy="reference"))


def _moving_cluster():
    """paper_obstacles with three touching obstacles drifting across the path (clusters of moving
    members, shadowed nodes) and one crossing alone."""
    import dataclasses

    from formation_env.scenarios import ObstacleSpec

    base = formation_env.get_scenario("paper_obstacles")
    obstacles = (ObstacleSpec(0.45, 0.26, 0.06, vx=0.01), ObstacleSpec(0.45, 0.40, 0.06, vx=0.01, vy=-0.005),
                 ObstacleSpec(0.55, 0.33, 0.05), ObstacleSpec(0.9, -0.4, 0.07, vy=0.03))
    return dataclasses.replace(base, obstacles=obstacles, name="moving_cluster")


CONTROLLER_CASES = [  # (scenario, vector_env kwargs, steps): joins, leaves, restarts, crowds, moving obstacles
    ("random", dict(num_worlds=6, num_robots=10, num_obstacles=10, max_cycles=120), 300),
    ("random", dict(num_worlds=16, num_robots=4, num_obstacles=4), 200),
    ("paper_diamond", dict(num_worlds=1), 1000),
    ("breakdown", dict(num_worlds=1), 700),
    (_moving_cluster, dict(num_worlds=1), 600),
    ("random", dict(num_worlds=4, num_robots=3, num_obstacles=0), 150),  # empty obstacle blocks
    ("paper_obstacles", dict(num_worlds=2, observed_obstacles=1, observed_robots=0), 300),  # no robot blocks
]
PARAMS = [  # every switch of ReferenceParams that changes a branch of the kernels
    {},
    dict(paper_strict=True),
    dict(robot_compensation="full", normalized_cycle=False, speed_to_obstacle=False, cluster_passes=1),
    dict(robot_compensation="none", avoid_robots=False, latch_direction=False, chatter_switches=1, chatter_window=20.0),
    dict(velocity_compensation=False, speed_barrier=0.0, shadow_target=False, turn_before_go=False),
]


@pytest.fixture(scope="module")
def controller_frames():
    """Observations of closed-loop episodes under the numpy controller, per case."""
    old = kernels.enabled
    kernels.enabled = False
    try:
        frames = []
        for name, kw, steps in CONTROLLER_CASES:
            venv = formation_env.vector_env(name() if callable(name) else name, seed=4, **kw)
            policy = make_policy("reference", venv)
            obs, _ = venv.reset()
            seen = []
            for _ in range(steps):
                seen.append(obs)
                obs, *_ = venv.step(policy.act_batch(obs))
            frames.append((venv, seen))
        return frames
    finally:
        kernels.enabled = old


@pytest.mark.parametrize("overrides", PARAMS, ids=lambda o: ",".join(o) or "defaults")
def test_compiled_reference_controller_equals_numpy(controller_frames, overrides):
    """Actions, memory and diagnostics bit for bit, period after period, on the same observations."""
    old = kernels.enabled
    try:
        for venv, seen in controller_frames:
            policies = {c: make_policy("reference", venv, **overrides) for c in (False, True)}
            for t, obs in enumerate(seen):
                out = {}
                for compiled, policy in policies.items():
                    kernels.enabled = compiled
                    given = obs.astype(np.float64) if compiled and t % 2 else obs  # both dtypes, one memory
                    out[compiled] = [policy.act_batch(given), *policy.diagnostics_batch.values(),
                                     *policy.memory["sel"], *(v for k, v in policy.memory.items() if k != "sel")]
                    assert list(policy.diagnostics_batch) == list(policies[False].diagnostics_batch)
                _assert_same_bits(out[False], out[True])
    finally:
        kernels.enabled = old


def test_parallel_env_uses_the_same_engine():
    old = kernels.enabled

    def run(compiled):
        kernels.enabled = compiled
        env = formation_env.parallel_env("paper_diamond")
        obs, _ = env.reset(seed=1)
        out = []
        for _ in range(100):
            obs, rew, *_ = env.step({a: np.full(2, 0.3, np.float32) for a in env.agents})
            out += [obs[a] for a in sorted(obs)] + [np.array([rew[a] for a in sorted(rew)])]
        return out

    try:
        _assert_same_bits(run(False), run(True))
    finally:
        kernels.enabled = old


def test_every_kernel_is_compiled():
    """A kernel that lost its decorator would still give the right bits, only slowly."""
    import inspect

    from formation_env.kernels import assignment, observations, reference, step, structure, world

    python_helpers = {"formation_env.kernels.reference.arrays", "formation_env.kernels.reference.Gains.from_params"}
    for module in (assignment, observations, reference, step, structure, world):
        functions = [f"{module.__name__}.{name}" for name, fn in vars(module).items()
                     if inspect.isfunction(fn) and fn.__module__ == module.__name__]
        assert set(functions) <= python_helpers, f"not compiled: {set(functions) - python_helpers}"
        assert any(isinstance(fn, kernels.numba.core.registry.CPUDispatcher) for fn in vars(module).values())


def _episode_bits(num_worlds):
    venv = formation_env.vector_env("random", num_worlds=num_worlds, seed=0, num_robots=4, num_obstacles=4)
    obs, _ = venv.reset()
    for _ in range(3):
        obs, *_ = venv.step(np.full((num_worlds, 4, 2), 0.2))
    return obs.tobytes()


def test_forked_child_of_a_threaded_process_runs(monkeypatch):
    """GNU OpenMP kills a forked child that enters it: a child of a process that used threads
    stays on one thread (the evaluation's worker pool forks)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from formation_env.kernels import _numba

    monkeypatch.setitem(_numba._threads, "on", True)
    if not _numba.threads_usable():
        pytest.skip("numba has one thread here, or no OpenMP / TBB threading layer")
    here = _episode_bits(128)  # 512 robots: threaded
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork")) as pool:
        assert pool.submit(_episode_bits, 128).result(timeout=300) == here


def test_threaded_kernels_load_from_the_disk_cache(monkeypatch):
    """A second process loads the threaded builds instead of compiling them (~10 s) again."""
    import os
    import subprocess
    import sys

    from formation_env.kernels import _numba

    monkeypatch.setitem(_numba._threads, "on", True)
    if not _numba.threads_usable():
        pytest.skip("numba has one thread here, or no OpenMP / TBB threading layer")
    script = (
        "import numpy as np, formation_env\n"
        "from formation_env import kernels\n"
        "v = formation_env.vector_env('random', num_worlds=128, seed=0, num_robots=4, num_obstacles=4)\n"
        "v.reset(); v.step(np.zeros((128, 4, 2)))\n"
        "ks = (kernels.quiet_step, kernels.observe, kernels.node_motion, kernels.priority_assignment)\n"
        "print(sum(len(k.parallel.stats.cache_misses) for k in ks), sum(len(k.parallel.stats.cache_hits) for k in ks))\n"
    )
    for _ in range(2):  # the first run may have to compile and save them
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True,
                             env={**os.environ, "FORMATION_ENV_THREADED": "1"}).stdout
    misses, hits = map(int, out.split())
    assert (misses, hits) == (0, 4)


def test_cached_kernels_are_dropped_when_any_kernel_source_changes(tmp_path):
    """numba's cache checks only a kernel's own file; the package drops every cached kernel
    when any kernel source differs from the ones they were compiled from."""
    from formation_env.kernels import _numba

    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "b.py").write_text("y = 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    (cache / "a.f-1.py311.nbi").write_text("index")
    (cache / "a.f-1.py311.1.nbc").write_text("code")
    (cache / "a.cpython-311.pyc").write_text("bytecode")
    assert _numba.drop_stale_cache(tmp_path)  # no stamp yet: compiled from unknown sources
    assert sorted(p.name for p in cache.iterdir()) == ["a.cpython-311.pyc", "kernel_sources.sha256"]
    (cache / "a.f-1.py311.nbi").write_text("index")
    assert not _numba.drop_stale_cache(tmp_path) and (cache / "a.f-1.py311.nbi").exists()
    (tmp_path / "b.py").write_text("y = 2\n")  # a callee's file changed, not the kernel's own
    assert _numba.drop_stale_cache(tmp_path) and not (cache / "a.f-1.py311.nbi").exists()
