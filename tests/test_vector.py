"""The vector env: shapes, masking, auto-reset, and equality with parallel_env."""

import numpy as np
import pytest

import formation_env


@pytest.mark.parametrize("name", ["paper_diamond", "paper_obstacles", "breakdown", "random"])
def test_one_world_vector_env_equals_parallel_env(name):
    steps = 900 if name in ("paper_diamond", "breakdown") else 200
    venv = formation_env.vector_env(name, num_worlds=1, seed=5)
    penv = formation_env.parallel_env(name)
    vobs, vinfo = venv.reset()
    pobs, _ = penv.reset(seed=5)
    rng = np.random.default_rng(0)
    n = venv.num_slots
    for k in range(steps):
        acts = rng.uniform(-1, 1, (1, n, 2)).astype(np.float32)
        for a in penv.agents:
            np.testing.assert_array_equal(pobs[a], vobs[0, int(a.split("_")[1])])
        assert [f"robot_{i}" for i in np.flatnonzero(vinfo["active"][0])] == penv.agents
        pobs, prew, pterm, ptrunc, _ = penv.step({a: acts[0, int(a.split("_")[1])] for a in penv.agents})
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(acts)
        for a in prew:
            i = int(a.split("_")[1])
            assert prew[a] == pytest.approx(float(vrew[0, i]), abs=1e-6)
            assert pterm[a] == vterm[0, i]
        if not penv.agents:
            break


def test_shapes_masks_and_auto_reset():
    venv = formation_env.vector_env("paper_diamond", num_worlds=8, seed=0, max_cycles=30)
    obs, info = venv.reset()
    assert obs.shape == (8, 4, venv.single_observation_space.shape[0]) and obs.dtype == np.float32
    assert info["active"].shape == (8, 4) and not info["active"][:, 3].any()  # robot 4 joins at 40 s
    assert np.all(obs[:, 3] == 0)
    for k in range(30):
        obs, rew, term, trunc, info = venv.step(np.zeros((8, 4, 2), np.float32))
        assert rew.shape == term.shape == trunc.shape == (8, 4)
        assert np.all(rew[~info["active"] & ~trunc] == 0)
    assert info["done"].all() and trunc[:, :3].all()
    assert "final_observation" in info and info["final_observation"].shape == obs.shape
    # the new episodes start at t = 0 with fresh layouts
    assert np.all(obs[:, :3, 3] == 0)


def test_bad_vector_actions():
    venv = formation_env.vector_env("random", num_worlds=2, seed=0)
    venv.reset()
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((2, 3, 2)))
    a = np.zeros((2, 4, 2))
    a[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"actions\[1, 2\]"):
        venv.step(a)


def test_vector_actions_of_absent_slots_are_ignored():
    """Absent slots may hold anything (NaN, out of range): the episode is the one with zeros there;
    a present slot out of range is named in the error."""
    def run(fill):
        venv = formation_env.vector_env("paper_diamond", num_worlds=2, seed=0, action_bounds="error")  # R4 joins at 40 s
        obs, info = venv.reset()
        a = np.full((2, venv.num_slots, 2), 0.5, np.float32)
        out = []
        for _ in range(20):
            a[~info["active"]] = fill
            obs, rew, *_, info = venv.step(a)
            out += [obs, rew]
        return venv, out

    _, zeros = run(0.0)
    for fill in (np.nan, 7.0):
        venv, other = run(fill)
        assert all(x.tobytes() == y.tobytes() for x, y in zip(zeros, other))
    a = np.zeros((2, venv.num_slots, 2))
    a[0, 1, 1] = 1.5
    with pytest.raises(ValueError, match=r"actions\[0, 1\] must lie in \[-1, 1\]"):
        venv.step(a)


def test_step_outputs_are_not_written_by_later_steps_or_resets():
    # The vector env hands out the Simulation's own distance errors and contacts: a reset (of
    # the worlds that ended) or a later step must put new arrays in their place, not write.
    venv = formation_env.vector_env("random", num_worlds=32, seed=3, num_robots=10, num_obstacles=10)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(200):
        _, _, _, _, info = venv.step(rng.uniform(-1, 1, (32, 10, 2)))
        if info["collisions"].any():
            break
    sim = venv.sim
    held = {name: getattr(sim, name) for name in ("contacts", "distance_error", "reward", "assigned")}
    held["info"] = info["collisions"]
    before = {name: a.copy() for name, a in held.items()}
    assert before["contacts"].any() and (before["assigned"] >= 0).any()
    sim.reset([venv.scenario.sample(r) for r in venv._rngs], np.arange(32))  # as the auto-reset does
    venv.step(rng.uniform(-1, 1, (32, 10, 2)))
    for name, a in held.items():
        assert np.array_equal(a, before[name]), name
