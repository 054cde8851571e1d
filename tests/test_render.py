import os

# Before pygame is imported anywhere: no window, no sound card.
os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"

import sys  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from formation_env.render import OBSTACLE_COLOUR, ROBOT_COLOURS, PygameRenderer  # noqa: E402
from formation_env.scenarios import get_scenario  # noqa: E402
from formation_env.simulation import Simulation  # noqa: E402


def make_sim(name="paper_obstacles", **overrides):
    sc = get_scenario(name, **overrides)
    sim = Simulation(sc, 1)
    sim.reset([sc.sample(np.random.default_rng(0))])
    return sim


@pytest.fixture
def sim():
    return make_sim()


@pytest.fixture
def renderer():
    r = PygameRenderer("rgb_array", width=640, height=480)
    yield r
    r.close()


def pixel(frame, xy):
    px, py = xy
    assert 0 <= px < frame.shape[1] and 0 <= py < frame.shape[0], "point is off screen"
    return tuple(int(c) for c in frame[py, px])


def test_frame_shape_and_dtype(sim, renderer):
    frame = renderer.render(sim)
    assert frame.shape == (480, 640, 3)
    assert frame.dtype == np.uint8
    assert frame.flags["C_CONTIGUOUS"]
    assert (frame == 255).all(axis=-1).mean() > 0.5  # mostly white background


def test_robot_colour_at_its_position(sim, renderer):
    frame = renderer.render(sim)
    assert sim.present[0].all()
    for i in range(sim.dims[0]):
        xy = renderer.world_to_pixel(sim.world.pose[0, i, :2])
        assert pixel(frame, xy) == ROBOT_COLOURS[i]


def test_obstacle_colour_at_its_centre(sim, renderer):
    frame = renderer.render(sim)
    for j in np.flatnonzero(sim.world.obstacle_mask[0]):
        assert pixel(frame, renderer.world_to_pixel(sim.world.obstacle_pos[0, j])) == OBSTACLE_COLOUR


def test_follow_camera_centres_on_main_target(sim, renderer):
    renderer.render(sim)
    assert renderer.world_to_pixel(sim.target[0, :2]) == (320, 240)
    # y up in the world is up (smaller row) on screen; 1 m is pixels_per_metre pixels.
    x, y = sim.target[0, :2]
    assert renderer.world_to_pixel((x + 0.5, y + 0.5)) == (420, 140)


def test_arena_camera_fits_arena():
    sim = make_sim(arena=(-1.0, 2.0, -1.0, 1.0))
    r = PygameRenderer("rgb_array", width=600, height=400, camera="arena")
    frame = r.render(sim)
    assert r.world_to_pixel((0.5, 0.0)) == (300, 200)
    for corner in [(-1.0, -1.0), (2.0, 1.0)]:
        px, py = r.world_to_pixel(corner)
        assert 0 <= px < 600 and 0 <= py < 400
    assert frame.shape == (400, 600, 3)


def test_arena_camera_falls_back_to_follow_when_unbounded(sim):
    r = PygameRenderer("rgb_array", width=640, height=480, camera="arena")
    r.render(sim)
    assert r.world_to_pixel(sim.target[0, :2]) == (320, 240)


def test_trails_grow_and_reset(sim, renderer):
    n = sim.dims[0]
    renderer.render(sim)
    lengths = {i: len(t) for i, t in renderer.trails.items()}
    for _ in range(5):
        sim.step(np.zeros((1, n, 2)))
        renderer.render(sim)
    renderer.render(sim)  # re-rendering the same step adds nothing
    assert all(len(renderer.trails[i]) == lengths[i] + 5 for i in range(n))
    renderer.reset()
    assert renderer.trails == {}
    assert renderer.collisions == {"robot": 0, "obstacle": 0, "wall": 0}


def test_trail_length_is_bounded(sim):
    r = PygameRenderer("rgb_array", trail_length=3)
    for _ in range(6):
        sim.step(np.ones((1, sim.dims[0], 2)))
        r.render(sim)
    assert all(len(t) == 3 for t in r.trails.values())


def test_new_episode_clears_trails(sim, renderer):
    for _ in range(3):
        sim.step(np.zeros((1, sim.dims[0], 2)))
        renderer.render(sim)
    sc = sim.scenario
    sim.reset([sc.sample(np.random.default_rng(1))])
    renderer.render(sim)
    assert all(len(t) == 1 for t in renderer.trails.values())


def test_collision_counts_accumulate(sim, renderer):
    renderer.render(sim)
    totals = 0
    # Full speed ahead with no steering: the outer robots run into the obstacles.
    for _ in range(120):
        sim.step(np.ones((1, sim.dims[0], 2)) * np.array([1.0, 0.0]))
        totals += int(sim.contacts_obstacle[0].sum())
        renderer.render(sim)
    assert renderer.collisions["obstacle"] == totals


def test_overlay_and_contact_outline_do_not_crash(sim, renderer):
    overlay = {0: {"mode": "avoidance", "obstacle": 0}, "robot_2": {"mode": "avoidance", "obstacle": 1},
               1: {"mode": "attraction", "obstacle": None}}
    frame = renderer.render(sim, overlay=overlay)
    assert frame.shape == (480, 640, 3)


def test_human_mode_returns_none():
    sim = make_sim()
    r = PygameRenderer("human", width=320, height=240, fps=1000)
    try:
        assert r.render(sim) is None
        sim.step(np.zeros((1, sim.dims[0], 2)))
        assert r.render(sim) is None
    finally:
        r.close()


def test_font_failure_degrades_gracefully(sim, monkeypatch):
    import pygame

    def broken(*args, **kwargs):
        raise RuntimeError("no font")

    monkeypatch.setattr(pygame.font, "Font", broken)
    r = PygameRenderer("rgb_array", width=640, height=480)
    frame = r.render(sim)
    assert r._get_font() is None
    assert pixel(frame, r.world_to_pixel(sim.world.pose[0, 0, :2])) == ROBOT_COLOURS[0]


def test_bad_arguments():
    with pytest.raises(ValueError):
        PygameRenderer("ansi")
    with pytest.raises(ValueError):
        PygameRenderer("rgb_array", camera="orbit")


def test_importing_package_does_not_import_pygame():
    import subprocess

    code = "import sys, formation_env, formation_env.render; assert 'pygame' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
