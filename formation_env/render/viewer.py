"""Interactive viewer: watch a policy drive a scenario, with pause, single-step and speed keys.

Keys: space pause/resume; n or right arrow one step (pauses first); + / - double / halve the
steps simulated per frame (1, 2, 4, ... 64); o overlays on/off; r new episode with seed + 1;
q, escape or closing the window quit.

The key handling (`ViewerControls`) is plain state updates, testable without a window; `Viewer`
owns the window and the loop. `Rollout` (one episode of a policy, the actions for the shown
state decided ahead of the step) and `world_overlay` (the policy's diagnostics in the world
frame) are shared with `recording` and `figures`.

pygame is imported when a window or a key table is needed, never at module import.
"""

from __future__ import annotations

import importlib
import math
import os
from dataclasses import dataclass

import numpy as np

from .pygame_renderer import INFLUENCE_MARGIN, PygameRenderer, robot_colour

SPEEDS = (1, 2, 4, 8, 16, 32, 64)  # steps simulated per frame, chosen with + / -
HELP = "space pause  n step  +/- speed  o overlays  r new seed  q quit"
_MATCH_TOLERANCE = 1e-3  # m: an avoided body within this of a world obstacle centre is that obstacle


def _pygame():
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    return importlib.import_module("pygame")


# --- keys ------------------------------------------------------------------------------------
@dataclass
class ViewerState:
    """What the keys control. speed_index indexes SPEEDS; queued_steps are single steps asked
    for while paused; quit_reason is None, "key" or "window"."""

    paused: bool = False
    speed_index: int = 0
    overlays: bool = True
    queued_steps: int = 0
    reset_requested: bool = False
    quit_reason: str | None = None

    @property
    def steps_per_frame(self):
        """Steps simulated per frame while running."""
        return SPEEDS[self.speed_index]

    @property
    def quit(self):
        return self.quit_reason is not None


class ViewerControls:
    """Maps pygame events to `ViewerState` changes; `handle` never draws or steps anything.

    Events are anything with a `type` and, for key presses, a `key` (and optionally the typed
    character `unicode`): real pygame events or `pygame.event.Event` objects built by tests.
    """

    def __init__(self, state=None):
        pg = _pygame()
        self.state = state or ViewerState()
        self._quit_types = {pg.QUIT, getattr(pg, "WINDOWCLOSE", pg.QUIT)}
        self._keydown = pg.KEYDOWN
        self._actions = {
            pg.K_SPACE: self._toggle_pause,
            pg.K_n: self._single_step, pg.K_RIGHT: self._single_step,
            pg.K_PLUS: self._faster, pg.K_KP_PLUS: self._faster, pg.K_EQUALS: self._faster,
            pg.K_MINUS: self._slower, pg.K_KP_MINUS: self._slower,
            pg.K_o: self._toggle_overlays,
            pg.K_r: self._request_reset,
            pg.K_q: self._quit_key, pg.K_ESCAPE: self._quit_key,
        }
        # "+" is shift + "=" on most layouts (key K_EQUALS, character "+"); the character decides
        # first so that layouts with other key codes still work.
        self._by_char = {"+": self._faster, "-": self._slower}

    def handle(self, event):
        """Update `state` for one event; unknown events are ignored."""
        if event.type in self._quit_types:
            self.state.quit_reason = self.state.quit_reason or "window"
            return
        if event.type != self._keydown:
            return
        action = self._by_char.get(getattr(event, "unicode", "")) or self._actions.get(getattr(event, "key", None))
        if action is not None:
            action()

    def take_steps(self):
        """Steps to simulate this frame: steps_per_frame while running, the queued single
        steps (then none) while paused."""
        s = self.state
        if not s.paused:
            return s.steps_per_frame
        n, s.queued_steps = s.queued_steps, 0
        return n

    def take_reset(self):
        """Whether a reset was asked for since the last call."""
        asked, self.state.reset_requested = self.state.reset_requested, False
        return asked

    def _toggle_pause(self):
        self.state.paused = not self.state.paused
        self.state.queued_steps = 0

    def _single_step(self):
        # Stepping a running simulation would be invisible among the others: pause first.
        self.state.paused = True
        self.state.queued_steps += 1

    def _faster(self):
        self.state.speed_index = min(self.state.speed_index + 1, len(SPEEDS) - 1)

    def _slower(self):
        self.state.speed_index = max(self.state.speed_index - 1, 0)

    def _toggle_overlays(self):
        self.state.overlays = not self.state.overlays

    def _request_reset(self):
        self.state.reset_requested = True

    def _quit_key(self):
        self.state.quit_reason = "key"


# --- policy diagnostics in the world frame ---------------------------------------------------
def _mode_names():
    from ..policies.reference import MODES, PHASES

    return MODES, PHASES


def _robot_to_world(pose, xy):
    """Point xy (2,) m in the frame of a robot at pose (x, y, theta) -> world (2,) m."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([pose[0] + c * xy[0] - s * xy[1], pose[1] + s * xy[0] + c * xy[1]])


def _match_obstacle(world, w, xy):
    """Slot of the live world obstacle centred at xy (m), None if none is (e.g. the virtual
    obstacle of a merged cluster)."""
    live = np.flatnonzero(world.obstacle_mask[w])
    if live.size == 0:
        return None
    d = np.hypot(*(world.obstacle_pos[w, live] - xy).T)
    k = int(np.argmin(d))
    return int(live[k]) if d[k] < _MATCH_TOLERANCE else None


def _influence_radius(policy, sim, w, i, obstacle, xy):
    """Influence radius R_I (m) of the body robot slot i avoids: the controller's own value when
    the policy keeps it (it covers merged clusters), else R_body + R_robot + Delta."""
    memory = getattr(policy, "memory", None)
    try:
        r_i = float(memory["sel"].r_i[w, i])
        if r_i > 0.0:
            return r_i
    except (TypeError, KeyError, AttributeError, IndexError):
        pass
    wd = sim.world
    if obstacle is not None:
        body = float(wd.obstacle_radius[w, obstacle])
    else:  # another robot: the one nearest to the avoided centre
        others = np.flatnonzero(sim.present[w] & (np.arange(sim.present.shape[1]) != i))
        d = np.hypot(*(wd.pose[w, others, :2] - xy).T) if others.size else np.array([])
        body = float(wd.radius[w, others[int(np.argmin(d))]]) if d.size else 0.0
    delta = getattr(getattr(policy, "params", None), "delta", INFLUENCE_MARGIN)
    return body + float(wd.radius[w, i]) + delta


def world_overlay(sim, policy, world_index=0):
    """The policy's latest diagnostics for world `world_index`, per present robot, world frame.

    Call right after `policy.act` on the observations of the current state (the diagnostics
    describe the state they were computed from). Returns {agent name: {"mode": "idle" |
    "attraction" | "avoidance", "lyapunov": V = theta~^2 / 2 (rad^2, nan without a node),
    "obstacle": world obstacle slot avoided or None, "body_kind": "obstacle" | "robot" | None,
    "body_xy": (2,) world m of the avoided centre or None, "direction": +1 CW, -1 CCW, 0,
    "phase": "none" | "attractive" | "repulsive", "cycle_radius": R_c m of the limit cycle or
    None}}, which is also a valid `PygameRenderer.render` overlay. Empty for policies without
    batched diagnostics (`diagnostics_batch`), e.g. "random".
    """
    batch = getattr(policy, "diagnostics_batch", None) or {}
    if "mode" not in batch:
        return {}
    modes, phases = _mode_names()
    w = int(world_index)
    params = getattr(policy, "params", None)
    xi = float(getattr(params, "xi", 0.0))
    out = {}
    for i in np.flatnonzero(sim.present[w]):
        code = int(batch["mode"][w, i])
        entry = {"mode": modes[code + 1], "lyapunov": float(batch["lyapunov"][w, i]) if code >= 0 else math.nan,
                 "obstacle": None, "body_kind": None, "body_xy": None, "direction": int(batch["direction"][w, i]),
                 "phase": phases[int(batch["phase"][w, i])], "cycle_radius": None}
        if code == 1:
            xy = _robot_to_world(sim.world.pose[w, i], batch["obstacle_xy"][w, i])
            is_robot = bool(batch["obstacle_is_robot"][w, i])
            obstacle = None if is_robot else _match_obstacle(sim.world, w, xy)
            r_i = _influence_radius(policy, sim, w, int(i), obstacle, xy)
            # Algorithm 2: the attractive phase orbits inside R_I, the repulsive one outside.
            r_c = r_i - xi if entry["phase"] == "attractive" else r_i + xi
            entry.update(obstacle=obstacle, body_kind="robot" if is_robot else "obstacle", body_xy=xy, cycle_radius=r_c)
        out[f"robot_{i}"] = entry
    return out


# --- one episode -----------------------------------------------------------------------------
class Rollout:
    """One episode of `policy` in `env` (a FormationParallelEnv or a wrapper of one).

    After `reset` and after every `step`, the policy has already acted on the current
    observations: `actions` are what the next `step` applies and `overlay` (see
    `world_overlay`) describes the state now, so a frame drawn now and the diagnostics match.
    At the end of the episode the policy still acts once (batched API) on the final state, so
    that state has diagnostics too; those actions are never applied.
    """

    def __init__(self, env, policy):
        self.env = env
        self.policy = policy
        self.sim = env.unwrapped.sim
        self.obs, self.infos, self.actions, self.overlay = {}, {}, {}, {}
        self.steps = 0
        self.seed = None

    def reset(self, seed):
        """Start an episode with `seed` (int); returns self."""
        self.seed = seed
        self.obs, self.infos = self.env.reset(seed=seed)
        self.policy.reset(seed=seed)
        self.steps = 0
        self._decide()
        return self

    @property
    def done(self):
        """The episode is over (no agent left to act)."""
        return not self.env.agents

    def step(self):
        """Apply `actions` for one dt; returns the env's (rewards, terminations, truncations)."""
        live = {a: self.actions[a] for a in self.env.agents}
        self.obs, rewards, term, trunc, self.infos = self.env.step(live)
        self.steps += 1
        self._decide()
        return rewards, term, trunc

    def _decide(self):
        if not self.done:
            self.actions = self.policy.act(self.obs)
        else:
            # The dict API only answers for live agents, and none is left: ask the batched API
            # about the final state so that it has diagnostics too.
            self.policy.act_batch(self.sim.observations())
            self.actions = {}
        self.overlay = world_overlay(self.sim, self.policy)


def policy_label(policy, built=None):
    """The name the HUD shows for `policy` as passed to `make_rollout`: a registered name as
    is, else the class name of the policy it built (`built`), of a policy class, or of a Policy
    instance."""
    if isinstance(policy, str):
        return policy
    if built is not None:
        return type(built).__name__
    if isinstance(policy, type):
        return policy.__name__
    return type(policy).__name__ if hasattr(policy, "act") else getattr(policy, "__name__", type(policy).__name__)


def make_rollout(env, policy):
    """A `Rollout` of `policy` in `env`. policy: a registered name, a factory(env) -> Policy
    (a policy class, or e.g. `lambda env: ReferencePolicy(env, k1=3.0)`), or a Policy already
    built for this very env (policies look up the live agents of the env they were built for)."""
    base = env.unwrapped
    if isinstance(policy, str):
        from ..policies import make_policy

        policy = make_policy(policy, base)
    elif isinstance(policy, type) or (callable(policy) and not hasattr(policy, "act")):
        policy = policy(base)  # a class has an `act` too, but unbound
    return Rollout(env, policy)


# --- the window --------------------------------------------------------------------------------
class Viewer:
    """Window, loop and drawing of `run_viewer` (same arguments); `run()` plays until quit.

    Kept as a class so tests can look at `env`, `rollout` and `controls` after a run.
    width, height: window size in pixels; fps: frame rate the loop is held to (frames per
    second, not simulated steps: a frame simulates `steps_per_frame` steps).
    """

    def __init__(self, scenario="paper_diamond", policy="reference", seed=0, max_cycles=None,
                 pixels_per_metre=200.0, width=800, height=600, fps=20):
        import formation_env

        self.pg = _pygame()
        self.fps = fps
        # The env renders nothing itself: the viewer draws the frame and its overlays.
        self.env = formation_env.parallel_env(scenario, max_cycles=max_cycles)
        self.rollout = make_rollout(self.env, policy).reset(seed)
        self.policy_name = policy_label(policy, self.rollout.policy)
        self.seeds = [seed]
        self.renderer = PygameRenderer("rgb_array", width, height, pixels_per_metre, fps=fps,
                                       policy_name=self.policy_name)
        self.controls = ViewerControls()
        self.window = None
        self.font = None

    def run(self, event_source=None, max_frames=None):
        """Play until a quit key, the window closing, or `max_frames` frames.

        event_source: callable(frame index) -> iterable of events for that frame (default
        `pygame.event.get()`). Returns the summary of `run_viewer`.
        """
        pg = self.pg
        self._open_window()
        source = event_source or (lambda frame: pg.event.get())
        clock = pg.time.Clock()
        frames, steps, frame_times = 0, 0, []
        try:
            while max_frames is None or frames < max_frames:
                for event in source(frames):
                    self.controls.handle(event)
                if self.controls.state.quit:
                    break
                if self.controls.take_reset():
                    self._new_episode()
                steps += self._advance(self.controls.take_steps())
                self._draw()
                pg.display.flip()
                clock.tick(self.fps)
                frames += 1
                frame_times.append(float(self.rollout.sim.time[0]))
        finally:
            self.close()
        s = self.controls.state
        return {
            "frames": frames, "steps": steps, "seeds": list(self.seeds), "seed": self.seeds[-1],
            "paused": s.paused, "steps_per_frame": s.steps_per_frame, "overlays": s.overlays,
            "episode_over": self.rollout.done, "t": float(self.rollout.sim.time[0]),
            "quit": s.quit_reason or "max_frames", "frame_times": frame_times,
        }

    def close(self):
        """Close the window and the env."""
        self.renderer.close()
        self.env.close()
        if self.window is not None:
            self.pg.display.quit()
            self.window = None

    def _open_window(self):
        pg = self.pg
        pg.display.init()
        self.window = pg.display.set_mode((self.renderer.width, self.renderer.height))
        pg.display.set_caption(f"formation_env viewer: {self.env.scenario.name}")
        try:
            pg.font.init()
            self.font = pg.font.Font(None, 18)
        except Exception:  # no font module (minimal SDL builds): draw without text
            self.font = None

    def _new_episode(self):
        seed = self.seeds[-1] + 1
        self.rollout.reset(seed)
        self.renderer.reset()
        self.seeds.append(seed)

    def _advance(self, n):
        """Simulate up to n steps (fewer when the episode ends); returns how many ran."""
        done = 0
        while done < n and not self.rollout.done:
            self.rollout.step()
            done += 1
        return done

    # --- drawing -----------------------------------------------------------------------------
    def _draw(self):
        # The renderer draws the limit cycles (circle, direction arrow, phase) and the HUD with
        # the policy's name; the viewer adds each robot's mode label and its own status lines.
        overlays = self.controls.state.overlays
        overlay = self.rollout.overlay if overlays else None
        frame = self.renderer.render(self.rollout.sim, overlay=overlay, policy_name=self.policy_name)
        self.pg.surfarray.blit_array(self.window, frame.swapaxes(0, 1))
        if overlays:
            self._draw_mode_labels(self.rollout.overlay)
        self._draw_status()

    def _draw_mode_labels(self, overlay):
        """A mode label beside each robot, in its colour."""
        for agent, info in overlay.items():
            slot = int(agent.rsplit("_", 1)[-1])
            self._label(slot, info, robot_colour(slot))

    def _label(self, slot, info, colour):
        if self.font is None:
            return
        mode = info["mode"]
        if mode == "avoidance":
            turn = "CW" if info["direction"] > 0 else "CCW"
            text = f"avoid {info['body_kind']} {turn} {info['phase']}"
        else:
            text = mode
        if math.isfinite(info["lyapunov"]):
            text += f"  V={info['lyapunov']:.1e}"
        x, y = self.renderer.world_to_pixel(self.rollout.sim.world.pose[0, slot, :2])
        r = max(1, int(round(self.rollout.sim.world.radius[0, slot] * self.renderer.scale)))
        self.window.blit(self.font.render(text, True, colour), (x + r + 2, y + r // 2))

    def _draw_status(self):
        if self.font is None:
            return
        s = self.controls.state
        state = "episode over (r: new seed)" if self.rollout.done else ("PAUSED" if s.paused else "running")
        line = (f"{state}  x{s.steps_per_frame} steps/frame  seed {self.seeds[-1]}  "
                f"overlays {'on' if s.overlays else 'off'}")
        h = self.renderer.height
        for row, text in enumerate((line, HELP)):
            surf = self.font.render(text, True, (0, 0, 0), (255, 255, 255))
            self.window.blit(surf, (6, h - 36 + 16 * row))


def run_viewer(scenario="paper_diamond", policy="reference", seed=0, max_cycles=None, pixels_per_metre=200.0,
               event_source=None, max_frames=None, width=800, height=600, fps=20):
    """Open a window and play `policy` on `scenario` interactively (keys: module docstring).

    scenario: bundled name, TOML path or Scenario; policy: registered name or factory(env) ->
    Policy (see `make_rollout`); seed: first episode's seed (r adds 1); max_cycles: episode length
    in steps (scenario default when None); pixels_per_metre: camera scale; event_source:
    callable(frame index) -> iterable of pygame events, for tests (default pygame.event.get);
    max_frames: stop after this many frames (None: until quit); width, height (px), fps.

    Returns {"frames", "steps" (simulated in total), "seeds" (every episode's, in order),
    "seed" (the last), "paused", "steps_per_frame", "overlays", "episode_over", "t" (s, simulated
    time at the end), "quit" ("key" | "window" | "max_frames"), "frame_times" (simulated time in
    s after each frame)}.
    """
    viewer = Viewer(scenario, policy, seed, max_cycles, pixels_per_metre, width, height, fps)
    return viewer.run(event_source, max_frames)
