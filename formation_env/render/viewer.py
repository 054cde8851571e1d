"""Interactive viewer (`run_viewer`): a policy driving a scenario in a window.

Keys: space pause/resume; n or right arrow one step (pauses first); + / - double / halve the
steps simulated per frame (1, 2, 4, ... 64); o overlays on/off; r new episode with seed + 1;
q, escape or closing the window quit. `Rollout` and `world_overlay` serve `recording` and
`figures` too. pygame is imported when a window or a key table is needed."""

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
        return SPEEDS[self.speed_index]

    @property
    def quit(self):
        return self.quit_reason is not None


class ViewerControls:
    """Maps pygame events (anything with a `type` and, for key presses, a `key` and optionally
    the typed character `unicode`) to `ViewerState` changes; `handle` never draws or steps."""

    def __init__(self, state=None):
        pg = _pygame()
        self.state = state or ViewerState()
        self._quit_types = {pg.QUIT, getattr(pg, "WINDOWCLOSE", pg.QUIT)}
        self._keydown = pg.KEYDOWN
        self._actions = {pg.K_SPACE: "pause", pg.K_n: "step", pg.K_RIGHT: "step", pg.K_o: "overlays", pg.K_r: "reset",
                         pg.K_PLUS: "faster", pg.K_KP_PLUS: "faster", pg.K_EQUALS: "faster", pg.K_MINUS: "slower",
                         pg.K_KP_MINUS: "slower", pg.K_q: "quit", pg.K_ESCAPE: "quit"}
        # "+" is shift + "=" on most layouts (key K_EQUALS, character "+"); the character decides
        # first so that layouts with other key codes still work.
        self._by_char = {"+": "faster", "-": "slower"}

    def handle(self, event):
        """Update `state` for one event; unknown events are ignored."""
        s = self.state
        if event.type in self._quit_types:
            s.quit_reason = s.quit_reason or "window"
            return
        if event.type != self._keydown:
            return
        action = self._by_char.get(getattr(event, "unicode", "")) or self._actions.get(getattr(event, "key", None))
        if action == "pause":
            s.paused, s.queued_steps = not s.paused, 0
        elif action == "step":  # stepping a running simulation would be invisible: pause first
            s.paused, s.queued_steps = True, s.queued_steps + 1
        elif action == "faster":
            s.speed_index = min(s.speed_index + 1, len(SPEEDS) - 1)
        elif action == "slower":
            s.speed_index = max(s.speed_index - 1, 0)
        elif action == "overlays":
            s.overlays = not s.overlays
        elif action == "reset":
            s.reset_requested = True
        elif action == "quit":
            s.quit_reason = "key"

    def take_steps(self):
        """Steps to simulate this frame: steps_per_frame running, the queued ones (then 0) paused."""
        s = self.state
        if not s.paused:
            return s.steps_per_frame
        n, s.queued_steps = s.queued_steps, 0
        return n

    def take_reset(self):
        """Whether a reset was asked for since the last call."""
        asked, self.state.reset_requested = self.state.reset_requested, False
        return asked


def _match_obstacle(world, w, xy):
    """Slot of the live world obstacle centred at xy (m), None if none is (a merged cluster)."""
    live = np.flatnonzero(world.obstacle_mask[w])
    d = np.hypot(*(world.obstacle_pos[w, live] - xy).T)
    return int(live[np.argmin(d)]) if live.size and d.min() < _MATCH_TOLERANCE else None


def _influence_radius(policy, sim, w, i, obstacle, xy):
    """Influence radius R_I (m) of the body robot slot i avoids: the controller's own value when
    the policy keeps it (it covers merged clusters), else R_body + R_robot + Delta."""
    try:
        r_i = float(getattr(policy, "memory", None)["sel"].r_i[w, i])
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
    """The policy's latest diagnostics (call right after `policy.act`) for world `world_index`, a
    `PygameRenderer.render` overlay: {agent: {"mode": "idle" | "attraction" | "avoidance",
    "lyapunov": V = theta~^2 / 2 rad^2 (nan without a node), "obstacle": world obstacle slot or
    None, "body_kind": "obstacle" | "robot" | None, "body_xy": (2,) world m or None, "direction":
    +1 CW | -1 CCW | 0, "phase": "none" | "attractive" | "repulsive", "cycle_radius": R_c m or
    None}} per present robot; {} for policies without `diagnostics_batch`."""
    from ..policies.reference import MODES, PHASES

    batch = getattr(policy, "diagnostics_batch", None) or {}
    if "mode" not in batch:
        return {}
    w = int(world_index)
    xi = float(getattr(getattr(policy, "params", None), "xi", 0.0))
    out = {}
    for i in np.flatnonzero(sim.present[w]):
        code = int(batch["mode"][w, i])
        entry = {"mode": MODES[code + 1], "lyapunov": float(batch["lyapunov"][w, i]) if code >= 0 else math.nan,
                 "obstacle": None, "body_kind": None, "body_xy": None, "direction": int(batch["direction"][w, i]),
                 "phase": PHASES[int(batch["phase"][w, i])], "cycle_radius": None}
        if code == 1:
            (x, y, th), (bx, by) = sim.world.pose[w, i], batch["obstacle_xy"][w, i]  # robot frame -> world
            c, s = math.cos(th), math.sin(th)
            xy = np.array([x + c * bx - s * by, y + s * bx + c * by])
            is_robot = bool(batch["obstacle_is_robot"][w, i])
            obstacle = None if is_robot else _match_obstacle(sim.world, w, xy)
            r_i = _influence_radius(policy, sim, w, int(i), obstacle, xy)
            # Algorithm 2: the attractive phase orbits inside R_I, the repulsive one outside.
            r_c = r_i - xi if entry["phase"] == "attractive" else r_i + xi
            entry.update(obstacle=obstacle, body_kind="robot" if is_robot else "obstacle", body_xy=xy, cycle_radius=r_c)
        out[f"robot_{i}"] = entry
    return out


class Rollout:
    """One episode of `policy` in `env` (a FormationParallelEnv or a wrapper of one). After
    `reset` and every `step` the policy has acted on the current state: `actions` are what the
    next `step` applies, `overlay` (see `world_overlay`) describes the state now; the final
    state gets diagnostics too (actions never applied)."""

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
        else:  # the dict API only answers for live agents, and none is left
            self.policy.act_batch(self.sim.observations())
            self.actions = {}
        self.overlay = world_overlay(self.sim, self.policy)


def policy_label(policy, built=None):
    """The HUD's name for `policy` as passed to `make_rollout` (`built`: the Policy it made)."""
    if isinstance(policy, str):
        return policy
    if built is not None:
        return type(built).__name__
    if isinstance(policy, type) or not hasattr(policy, "act"):
        return getattr(policy, "__name__", type(policy).__name__)
    return type(policy).__name__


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


class Viewer:
    """Window, loop and drawing of `run_viewer` (same arguments: width, height px, fps frames
    per second); `run()` plays until quit, then `env`, `rollout` and `controls` stay to see."""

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

    def run(self, event_source=None, max_frames=None):
        """Play until a quit key, the window closing, or `max_frames` frames; returns the summary
        of `run_viewer`. event_source: callable(frame index) -> iterable of events."""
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
                    self.seeds.append(self.seeds[-1] + 1)
                    self.rollout.reset(self.seeds[-1])
                    self.renderer.reset()
                for _ in range(self.controls.take_steps()):
                    if self.rollout.done:
                        break
                    self.rollout.step()
                    steps += 1
                self._draw()
                pg.display.flip()
                clock.tick(self.fps)
                frames += 1
                frame_times.append(float(self.rollout.sim.time[0]))
        finally:
            self.close()
        s = self.controls.state
        return {"frames": frames, "steps": steps, "seeds": list(self.seeds), "seed": self.seeds[-1],
                "paused": s.paused, "steps_per_frame": s.steps_per_frame, "overlays": s.overlays,
                "episode_over": self.rollout.done, "t": float(self.rollout.sim.time[0]),
                "quit": s.quit_reason or "max_frames", "frame_times": frame_times}

    def close(self):
        """Close the window and the env."""
        self.renderer.close()
        self.env.close()
        if self.window is not None:
            self.pg.display.quit()
            self.window = None

    def _open_window(self):
        self.pg.display.init()
        self.window = self.pg.display.set_mode((self.renderer.width, self.renderer.height))
        self.pg.display.set_caption(f"formation_env viewer: {self.env.scenario.name}")

    def _draw(self):
        # Over the renderer's frame: each robot's mode label and the viewer's status lines.
        overlay = self.rollout.overlay if self.controls.state.overlays else None
        frame = self.renderer.render(self.rollout.sim, overlay=overlay, policy_name=self.policy_name)
        self.pg.surfarray.blit_array(self.window, frame.swapaxes(0, 1))
        font = self.renderer._get_font()
        if font is None:  # no font module (minimal SDL builds): no text
            return
        for agent, info in (overlay or {}).items():  # a mode label beside each robot, in its colour
            slot = int(agent.rsplit("_", 1)[-1])
            text = info["mode"]
            if text == "avoidance":
                text = f"avoid {info['body_kind']} {'CW' if info['direction'] > 0 else 'CCW'} {info['phase']}"
            if math.isfinite(info["lyapunov"]):
                text += f"  V={info['lyapunov']:.1e}"
            x, y = self.renderer.world_to_pixel(self.rollout.sim.world.pose[0, slot, :2])
            r = self.renderer._px_len(self.rollout.sim.world.radius[0, slot])
            self.window.blit(font.render(text, True, robot_colour(slot)), (x + r + 2, y + r // 2))
        s = self.controls.state
        state = "episode over (r: new seed)" if self.rollout.done else ("PAUSED" if s.paused else "running")
        status = (f"{state}  x{s.steps_per_frame} steps/frame  seed {self.seeds[-1]}  "
                  f"overlays {'on' if s.overlays else 'off'}")
        for row, text in enumerate((status, HELP)):
            surf = font.render(text, True, (0, 0, 0), (255, 255, 255))
            self.window.blit(surf, (6, self.renderer.height - 36 + 16 * row))


def run_viewer(scenario="paper_diamond", policy="reference", seed=0, max_cycles=None, pixels_per_metre=200.0,
               event_source=None, max_frames=None, width=800, height=600, fps=20):
    """Play `policy` (see `make_rollout`) on `scenario` (name, TOML path or Scenario) in a window
    (keys: module docstring). seed: the first episode's (r adds 1); max_cycles: steps (None: the
    scenario's); pixels_per_metre: px/m; event_source: callable(frame index) -> pygame events
    (default pygame.event.get); max_frames: None plays until quit; width, height px; fps: frames/s.
    Returns {"frames", "steps" (simulated), "seeds" (every episode's), "seed" (the last),
    "paused", "steps_per_frame", "overlays", "episode_over", "t" (s simulated), "quit" ("key" |
    "window" | "max_frames"), "frame_times" (simulated s after each frame)}."""
    viewer = Viewer(scenario, policy, seed, max_cycles, pixels_per_metre, width, height, fps)
    return viewer.run(event_source, max_frames)
