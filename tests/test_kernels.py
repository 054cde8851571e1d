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
    ("paper_diamond", dict(num_worlds=2), 500),  # a robot joins at 40 s, the formation reshapes
    ("breakdown", dict(num_worlds=2), 500),  # a robot leaves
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


def test_compiled_equals_numpy_under_the_reference_controller():
    args = ("paper_obstacles", dict(num_worlds=2), 400)
    _assert_same_bits(_run(False, *args, policy="reference"), _run(True, *args, policy="reference"))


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

    from formation_env.kernels import assignment, observations, step, structure, world

    for module in (assignment, observations, step, structure, world):
        for name, fn in vars(module).items():
            if not name.startswith("__") and name not in ("jit", "np", "annotations") and not inspect.ismodule(fn):
                assert isinstance(fn, kernels.numba.core.registry.CPUDispatcher), f"{module.__name__}.{name}"
