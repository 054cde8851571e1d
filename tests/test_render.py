import os

# Before pygame is imported anywhere: no window, no sound card.
os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"

import sys  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from formation_env.render import OBSTACLE_COLOUR, ROBOT_COLOURS, PygameRenderer  # noqa: E402
from formation_env.scenarios import get_scenario  # noqa: E402
from formation_env.sim.simulation import Simulation  # noqa: E402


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


# --- limit cycles and HUD ------------------------------------------------------------------------
CYCLE_R = 0.25  # m: clear of the influence circles (R_I = 0.165 m) and of every robot


def cycle_overlay(sim, slot=0, obstacle=0, radius=CYCLE_R, direction=1, phase="attractive"):
    return {f"robot_{slot}": {"mode": "avoidance", "obstacle": obstacle, "body_kind": "obstacle",
                              "body_xy": sim.world.obstacle_pos[0, obstacle].copy(), "cycle_radius": radius,
                              "direction": direction, "phase": phase}}


def colour_near(frame, xy, colour, tol=1):
    """Whether `colour` is in the (2 tol + 1)^2 pixel square around xy."""
    x, y = xy
    patch = frame[max(0, y - tol):y + tol + 1, max(0, x - tol):x + tol + 1].reshape(-1, 3)
    return bool((patch == np.array(colour)).all(-1).any())


def cycle_hits(frame, renderer, centre, radius, colour, n=24):
    angles = 2 * np.pi * np.arange(n) / n
    points = centre + radius * np.stack([np.cos(angles), np.sin(angles)], -1)
    return sum(colour_near(frame, renderer.world_to_pixel(p), colour) for p in points)


def test_limit_cycle_is_drawn_in_the_robots_colour(sim, renderer):
    centre = sim.world.obstacle_pos[0, 0]
    plain = renderer.render(sim)
    assert cycle_hits(plain, renderer, centre, CYCLE_R, ROBOT_COLOURS[0]) == 0
    frame = renderer.render(sim, overlay=cycle_overlay(sim))
    assert cycle_hits(frame, renderer, centre, CYCLE_R, ROBOT_COLOURS[0]) >= 8  # dashed: gaps allowed
    # Only on that circle: not on one 3 cm smaller or larger, and not in another robot's colour.
    for other in (CYCLE_R - 0.03, CYCLE_R + 0.03):
        assert cycle_hits(frame, renderer, centre, other, ROBOT_COLOURS[0]) <= 2  # the arrowhead, at most
    assert cycle_hits(frame, renderer, centre, CYCLE_R, ROBOT_COLOURS[1]) == 0


def test_limit_cycle_keeps_robot_and_obstacle_colours(sim, renderer):
    # A cycle through robot 0's centre (and robot 1's, in robot 1's colour): robots stay on top.
    centre = sim.world.obstacle_pos[0, 0]
    overlay = cycle_overlay(sim, radius=float(np.hypot(*(sim.world.pose[0, 0, :2] - centre))))
    overlay.update(cycle_overlay(sim, slot=1, obstacle=1, direction=-1, phase="repulsive",
                                 radius=float(np.hypot(*(sim.world.pose[0, 1, :2] - sim.world.obstacle_pos[0, 1])))))
    frame = renderer.render(sim, overlay=overlay)
    for i in range(sim.dims[0]):
        assert pixel(frame, renderer.world_to_pixel(sim.world.pose[0, i, :2])) == ROBOT_COLOURS[i]
    for j in np.flatnonzero(sim.world.obstacle_mask[0]):
        assert pixel(frame, renderer.world_to_pixel(sim.world.obstacle_pos[0, j])) == OBSTACLE_COLOUR


def cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def test_cycle_arrow_points_the_way_the_robot_turns():
    from formation_env.render.pygame_renderer import cycle_arrow

    centre, robot = np.array([1.0, 2.0]), np.array([1.3, 2.0])  # robot east of the body
    for direction, sign in ((1, -1), (-1, 1)):  # +1 clockwise: negative cross product
        tip, left, right = cycle_arrow(centre, robot, 0.3, direction, lead=0.5, length=0.05)
        assert np.hypot(*(tip - centre)) == pytest.approx(0.3)
        rel_robot, rel_tip = robot - centre, tip - centre
        assert np.sign(cross(rel_robot, rel_tip)) == sign  # the tip is ahead of the robot
        heading = tip - (left + right) / 2  # base to tip: along the orbit
        assert np.sign(cross(rel_tip, heading)) == sign
        assert np.linalg.norm(heading) == pytest.approx(0.05)


def arrow_centroid_px(renderer, sim, overlay_entry):
    from formation_env.render.pygame_renderer import ARROW_MAX_LEAD, ARROW_PX, cycle_arrow

    c, rc = overlay_entry["body_xy"], overlay_entry["cycle_radius"]
    r_px = renderer._px_len(rc)
    lead = min((renderer._px_len(sim.world.radius[0, 0]) + 2 * ARROW_PX) / r_px, ARROW_MAX_LEAD)
    pts = cycle_arrow(c, sim.world.pose[0, 0, :2], rc, overlay_entry["direction"], lead, ARROW_PX / renderer.scale)
    return renderer.world_to_pixel(np.mean(pts, axis=0))


@pytest.mark.parametrize("direction", [1, -1])
def test_arrowhead_is_filled_when_attractive_hollow_when_repulsive(sim, renderer, direction):
    att = cycle_overlay(sim, direction=direction)
    rep = cycle_overlay(sim, direction=direction, phase="repulsive")
    frame_att = renderer.render(sim, overlay=att)
    frame_rep = renderer.render(sim, overlay=rep)
    xy = arrow_centroid_px(renderer, sim, att["robot_0"])
    assert pixel(frame_att, xy) == ROBOT_COLOURS[0]
    assert pixel(frame_rep, xy) != ROBOT_COLOURS[0]
    assert colour_near(frame_rep, xy, ROBOT_COLOURS[0], tol=4)  # its outline is around


def test_bad_cycle_entries_are_skipped(sim, renderer):
    plain = renderer.render(sim)
    c = sim.world.obstacle_pos[0, 0]
    overlay = {"robot_0": {"mode": "avoidance", "body_xy": None, "cycle_radius": 0.2},
               "robot_1": {"mode": "avoidance", "body_xy": c, "cycle_radius": float("nan")},
               "robot_2": {"mode": "avoidance", "body_xy": c, "cycle_radius": -1.0},
               "robot_7": {"mode": "attraction", "body_xy": c, "cycle_radius": 0.2},
               "junk": {"mode": "avoidance", "body_xy": c, "cycle_radius": 0.2}}
    assert np.array_equal(renderer.render(sim, overlay=overlay), plain)
    # A cycle without a direction, or of an absent robot slot, is still drawn.
    frame = renderer.render(sim, overlay={"robot_9": {"mode": "avoidance", "body_xy": c, "cycle_radius": CYCLE_R,
                                                      "direction": 0, "phase": "none"}})
    assert cycle_hits(frame, renderer, c, CYCLE_R, ROBOT_COLOURS[9 % len(ROBOT_COLOURS)]) >= 8


def test_hud_shows_the_policy_name(sim, renderer):
    plain = renderer.render(sim)
    named = renderer.render(sim, policy_name="reference")
    top_left = (slice(0, 90), slice(0, 260))
    assert not np.array_equal(named[top_left], plain[top_left])
    rest = np.ones(plain.shape[:2], bool)
    rest[top_left] = False
    assert np.array_equal(named[rest], plain[rest])  # only the HUD changed
    # The attribute works too, and the argument overrides it.
    renderer.policy_name = "reference"
    assert np.array_equal(renderer.render(sim), named)
    assert not np.array_equal(renderer.render(sim, policy_name="random"), named)
    renderer.reset()
    assert renderer.policy_name == "reference"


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


def test_a_1024_robot_swarm_frame():
    # One rgb_array frame of the full swarm: it renders, and every robot in view shows its colour
    # at its centre pixel (assignment lines, nodes and labels drawn beneath or left out).
    sim = make_sim("swarm", num_robots=1024)
    r = PygameRenderer("rgb_array", width=800, height=600, pixels_per_metre=40.0)
    frame = r.render(sim)
    assert frame.shape == (600, 800, 3) and frame.dtype == np.uint8
    slots, centres, _ = r._robots_in_view(sim, 0)
    inside = [(i, c) for i, c in zip(slots, centres) if 0 <= c[0] < 800 and 0 <= c[1] < 600]
    assert len(inside) > 100
    assert all(pixel(frame, c) == ROBOT_COLOURS[i % len(ROBOT_COLOURS)] for i, c in inside)
    r.close()
