import os

# Before pygame is imported anywhere: no window, no sound card.
os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"

import numpy as np  # noqa: E402
import pygame  # noqa: E402
import pytest  # noqa: E402

import formation_env  # noqa: E402
from formation_env.policies import make_policy  # noqa: E402
from formation_env.render import Viewer, ViewerControls, run_viewer, world_overlay  # noqa: E402
from formation_env.render.viewer import SPEEDS, make_rollout  # noqa: E402

DT = 0.05  # s: both paper scenarios


def key(k, char=""):
    return pygame.event.Event(pygame.KEYDOWN, key=k, unicode=char)


def scripted(script):
    """An event source posting script[frame] (a list of events) through pygame's queue."""

    def source(frame):
        for event in script.get(frame, []):
            pygame.event.post(event)
        return pygame.event.get()

    return source


def play(script, max_frames=30, **kwargs):
    viewer = Viewer("paper_obstacles", fps=1000, width=320, height=240, **kwargs)
    summary = viewer.run(scripted(script), max_frames=max_frames)
    return viewer, summary


# --- pure key handling -------------------------------------------------------------------
def test_controls_pause_step_speed_overlay_reset_quit():
    c = ViewerControls()
    s = c.state
    assert not s.paused and c.take_steps() == 1
    c.handle(key(pygame.K_SPACE))
    assert s.paused and c.take_steps() == 0
    c.handle(key(pygame.K_n))
    c.handle(key(pygame.K_RIGHT))
    assert c.take_steps() == 2 and c.take_steps() == 0
    c.handle(key(pygame.K_SPACE))
    assert not s.paused
    for _ in range(3):
        c.handle(key(pygame.K_EQUALS, "+"))  # shift + "=" types "+": one step up, not two
    assert c.take_steps() == 8
    c.handle(key(pygame.K_KP_MINUS))
    assert s.steps_per_frame == 4
    for _ in range(20):
        c.handle(key(pygame.K_PLUS))
    assert s.steps_per_frame == SPEEDS[-1]
    for _ in range(20):
        c.handle(key(pygame.K_MINUS, "-"))
    assert s.steps_per_frame == 1
    c.handle(key(pygame.K_o))
    assert not s.overlays
    c.handle(key(pygame.K_r))
    assert c.take_reset() and not c.take_reset()
    c.handle(pygame.event.Event(pygame.MOUSEBUTTONDOWN, button=1, pos=(0, 0)))
    c.handle(key(pygame.K_a, "a"))
    assert not s.quit
    c.handle(key(pygame.K_ESCAPE))
    assert s.quit and s.quit_reason == "key"


def test_step_key_while_running_pauses_first():
    c = ViewerControls()
    c.handle(key(pygame.K_n))
    assert c.state.paused and c.take_steps() == 1


def test_window_close_event_quits():
    c = ViewerControls()
    c.handle(pygame.event.Event(pygame.QUIT))
    assert c.state.quit_reason == "window"


# --- the loop, driven by posted events -----------------------------------------------------
def test_pause_stops_time_and_n_steps_exactly_once():
    _, s = play({3: [key(pygame.K_SPACE)], 6: [key(pygame.K_n)], 9: [key(pygame.K_q)]})
    t = np.array(s["frame_times"])
    assert s["frames"] == 9 and s["quit"] == "key"
    assert np.allclose(t[:3], DT * np.arange(1, 4))  # running: one step per frame
    assert np.allclose(t[3:6], t[2])  # paused: time stands still
    assert np.isclose(t[6], t[5] + DT)  # n: exactly one step
    assert np.allclose(t[7:], t[6])
    assert s["steps"] == 4 and s["paused"]


def test_speed_keys_change_steps_per_frame():
    _, s = play({2: [key(pygame.K_PLUS), key(pygame.K_PLUS)], 4: [key(pygame.K_MINUS)]}, max_frames=6)
    steps = np.round(np.diff(np.r_[0.0, s["frame_times"]]) / DT).astype(int)
    assert steps.tolist() == [1, 1, 4, 4, 2, 2]
    assert s["steps_per_frame"] == 2 and s["quit"] == "max_frames"


def test_reset_uses_the_next_seed():
    # r and space in the same frame: the new episode starts and nothing is stepped after it.
    viewer, s = play({4: [key(pygame.K_r), key(pygame.K_SPACE)]}, max_frames=6, seed=7)
    assert s["seeds"] == [7, 8] and s["seed"] == 8 and s["t"] == 0.0
    fresh = formation_env.parallel_env("paper_obstacles")
    fresh.reset(seed=8)
    assert np.array_equal(viewer.env.sim.world.pose, fresh.sim.world.pose)
    other = formation_env.parallel_env("paper_obstacles")
    other.reset(seed=7)
    assert not np.array_equal(viewer.env.sim.world.pose, other.sim.world.pose)


def test_overlay_toggle_and_window_close():
    _, s = play({1: [key(pygame.K_o)], 3: [pygame.event.Event(pygame.QUIT)]})
    assert not s["overlays"] and s["quit"] == "window" and s["frames"] == 3


def test_episode_end_holds_the_last_state():
    _, s = play({}, max_frames=12, max_cycles=5)
    assert s["steps"] == 5 and s["episode_over"] and s["frames"] == 12
    assert np.allclose(s["frame_times"][4:], 5 * DT)


def test_run_viewer_with_default_event_queue():
    s = run_viewer("paper_diamond", max_frames=3, fps=1000, width=200, height=150)
    assert s["frames"] == 3 and s["steps"] == 3 and s["seeds"] == [0]


def test_random_policy_has_no_overlay_but_runs():
    _, s = play({}, max_frames=3, policy="random")
    assert s["steps"] == 3


# --- diagnostics in the world frame -----------------------------------------------------------
def test_world_overlay_names_the_avoided_obstacle_and_its_cycle():
    env = formation_env.parallel_env("paper_obstacles")
    policy = make_policy("reference", env)
    rollout = make_rollout(env, policy).reset(0)
    seen = {}
    for _ in range(40):
        for agent, info in rollout.overlay.items():
            if info["mode"] == "avoidance" and info["body_kind"] == "obstacle":
                seen.setdefault(agent, info)
        rollout.step()
    # R1 (robot_0) is blocked by O1 (slot 0, above the axis), R3 (robot_2) by O2 (slot 1).
    assert seen["robot_0"]["obstacle"] == 0 and seen["robot_2"]["obstacle"] == 1
    p = policy.params
    for agent, info in seen.items():
        j = info["obstacle"]
        assert np.allclose(info["body_xy"], env.sim.world.obstacle_pos[0, j], atol=1e-6)
        r_i = env.sim.world.obstacle_radius[0, j] + env.sim.world.radius[0, int(agent[-1])] + p.delta
        expected = r_i - p.xi if info["phase"] == "attractive" else r_i + p.xi
        assert info["cycle_radius"] == pytest.approx(expected, abs=1e-6)
        assert info["direction"] in (-1, 1) and info["lyapunov"] >= 0.0
    assert world_overlay(env.sim, make_policy("random", env)) == {}


def test_make_rollout_accepts_a_name_or_a_factory():
    from formation_env.policies import ReferencePolicy

    env = formation_env.parallel_env("paper_obstacles", max_cycles=3)
    by_name = make_rollout(env, "reference")
    by_factory = make_rollout(env, lambda e: ReferencePolicy(e, k1=3.0))
    assert isinstance(by_name.policy, ReferencePolicy) and by_factory.policy.params.k1 == 3.0
    rollout = make_rollout(env, ReferencePolicy).reset(0)
    while not rollout.done:
        rollout.step()
    assert rollout.steps == 3 and rollout.actions == {}
    assert {info["mode"] for info in rollout.overlay.values()} <= {"attraction", "avoidance"}


# --- the policy's name in the HUD ----------------------------------------------------------------
def test_policy_label_names_registered_policies_and_factories():
    from formation_env.policies import ReferencePolicy
    from formation_env.render.viewer import policy_label

    env = formation_env.parallel_env("paper_obstacles", max_cycles=3)
    assert policy_label("reference") == "reference"
    assert policy_label(ReferencePolicy) == "ReferencePolicy"
    built = make_rollout(env, lambda e: ReferencePolicy(e, k1=3.0)).policy
    assert policy_label(lambda e: ReferencePolicy(e), built) == "ReferencePolicy"
    assert policy_label(built) == "ReferencePolicy"


def test_viewer_draws_cycles_and_names_the_policy_in_its_frames():
    viewer = Viewer("paper_obstacles", fps=1000, width=320, height=240)
    try:
        assert viewer.policy_name == "reference" and viewer.renderer.policy_name == "reference"
        viewer._open_window()
        for _ in range(40):  # until a robot avoids an obstacle (R1 does within ~20 steps)
            viewer.rollout.step()
            if any(info["mode"] == "avoidance" for info in viewer.rollout.overlay.values()):
                break
        viewer._draw()
        shown = pygame.surfarray.array3d(viewer.window).swapaxes(0, 1)
        bare = viewer.renderer.render(viewer.rollout.sim)  # no overlay, no name
        assert not np.array_equal(shown[:70, :200], bare[:70, :200])  # the HUD's policy line
        agent, info = next((a, i) for a, i in viewer.rollout.overlay.items() if i["mode"] == "avoidance")
        colour = np.array(formation_env.render.robot_colour(int(agent[-1])))
        a = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
        ring = info["body_xy"] + info["cycle_radius"] * np.stack([np.cos(a), np.sin(a)], -1)
        pts = [viewer.renderer.world_to_pixel(p) for p in ring]
        hits = sum((shown[max(0, y - 1):y + 2, max(0, x - 1):x + 2] == colour).all(-1).any()
                   for x, y in pts if 0 <= x < 320 and 0 <= y < 240)
        assert hits >= 6
    finally:
        viewer.close()


def test_recorded_frames_name_the_policy(tmp_path):
    from formation_env.render import PygameRenderer, RecordEpisode, record_episode

    PIL = pytest.importorskip("PIL.Image")
    env = RecordEpisode(formation_env.parallel_env("paper_obstacles", render_mode="rgb_array", max_cycles=1),
                        tmp_path / "e.gif", policy_name="reference")
    env.reset(seed=0)
    renderer = env.unwrapped._renderer
    assert renderer.policy_name == "reference"
    named = env.unwrapped.render()  # the reset state again, as captured
    unnamed = PygameRenderer("rgb_array", renderer.width, renderer.height).render(env.unwrapped.sim)
    assert not np.array_equal(named, unnamed)
    env.close()
    with PIL.open(tmp_path / "e.gif") as gif:
        first = np.asarray(gif.convert("RGB"))
    # GIF quantization may shift a few pixels; the HUD line is where the two frames differ.
    assert (first == named).all(-1).mean() > 0.99
    assert (first[:80, :250] == named[:80, :250]).all(-1).mean() > (first[:80, :250] == unnamed[:80, :250]).all(-1).mean()
    s = record_episode("paper_obstacles", "reference", 0, tmp_path / "ep.gif", max_cycles=2)
    assert s["policy"] == "reference" and s["frames"] == 3
