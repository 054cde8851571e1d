"""The batched world seen as arrays: B worlds x N robot slots, auto-reset, for RL and sweeps.

It runs the very same `Simulation` as `parallel_env` (dynamics, observations, rewards), so a
1-world vector env and `parallel_env` give the same episode for the same seed and actions.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from ..sim.jit import jit
from ..sim.observations import observation_bounds, state_vector
from ..scenarios import get_scenario
from ..sim.simulation import Simulation
from .checks import ROUNDING, action_bounds_mode, require_reset, unit_action
from .decision import check_action_repeat, decide


@jit
def action_bound(actions, present):
    """max |a| (>= 0) over the actions (B, N, 2) of present (B, N) slots; NaN if one is NaN."""
    a, live = actions.reshape(-1), present.reshape(-1)  # C-contiguous
    top, nan = 0.0, False
    for q in range(len(live)):  # no early exit, no branch: the loop vectorizes
        x0, x1 = abs(float(a[2 * q])), abs(float(a[2 * q + 1]))
        nan |= live[q] & ((x0 != x0) | (x1 != x1))
        x = max(x0, x1) if live[q] else 0.0
        top = x if x > top else top
    return np.nan if nan else top


class FormationVectorEnv:
    """B worlds of one scenario. Observations (B, N, obs_dim) float32, actions (B, N, 2) in
    [-1, 1], rewards (B, N); absent robot slots are zero and flagged by info["active"] (B, N).
    `single_observation_space` and `single_action_space` are one robot's (as in `parallel_env`);
    `GymnasiumVectorEnv` presents the worlds as a gymnasium.vector.VectorEnv. Actions of present
    robots beyond +-1 saturate (`action_bounds="clip"`) or raise ("error"); NaN or inf raise,
    naming actions[w, i]. Absent slots' actions are ignored, whatever they hold.

    A world whose episode ends (truncation, or no robot left or to come) is reset in the same
    step: the returned observation is the new episode's first, and info["final_observation"],
    info["final_active"] hold the last one; info["done"] (B,) marks those worlds. World w is
    seeded with seed + w, as Gymnasium's vector envs do, so world 0 matches
    `parallel_env().reset(seed=seed)`. Every array returned is new at each step and never
    written by the env afterwards: a caller may keep it.

    `action_repeat` (int >= 1, default 1): each `step` applies its actions for that many engine
    steps of dt, as `parallel_env(action_repeat=...)` does (`envs/decision.py`): rewards and
    info["collisions"] are sums over the world's engine steps, a world whose episode ends inside
    the period ends there (its final observation is that step's) and is reset when the step returns.

    Centralized critics: `state()` is every world's global state; with `keep_final_state` set,
    info["final_state"] holds it as it was before ended worlds were reset, and `state_pad`
    (N, M, K) pads it so that worlds of several scenarios share one layout.
    """

    def __init__(self, scenario="random", num_worlds=8, seed=None, action_bounds="clip", action_repeat=1, **overrides):
        self.action_bounds = action_bounds_mode(action_bounds)
        self.action_repeat = check_action_repeat(action_repeat)
        self.scenario = get_scenario(scenario, **overrides)
        self.num_worlds = int(num_worlds)
        if self.num_worlds < 1:
            raise ValueError(f"num_worlds must be >= 1, got {num_worlds!r}")
        self.sim = Simulation(self.scenario, self.num_worlds)
        self.num_slots = self.scenario.dims()[0]
        self._action_shape = (self.num_worlds, self.num_slots, 2)
        self.observation_layout = self.sim.layout
        self.single_observation_space = spaces.Box(*observation_bounds(self.sim.layout, self.scenario), dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._seed = seed
        self._rngs = None
        # For centralized critics: the (N, M, K) the state is padded to (worlds of several
        # scenarios in one layout), and whether a step's info keeps an ended world's last state.
        self.state_pad, self.keep_final_state = None, False

    @property
    def dt(self):
        """Engine step (s)."""
        return self.sim.dt

    @property
    def control_period(self):
        """Time (s) between decisions: dt * action_repeat."""
        return self.sim.dt * self.action_repeat

    def reset(self, seed=None):
        """Start every world; returns obs (B, N, obs_dim) and info {"active": (B, N)}."""
        seed = self._seed if seed is None else seed
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % 2**31)
        self._rngs = [np.random.default_rng(seed + w) for w in range(self.num_worlds)]
        self.sim.reset([self.scenario.sample(r) for r in self._rngs], generators=self._rngs)
        return self.sim.observations(), {"active": self.sim.present.copy()}

    def step(self, actions):
        """Advance all worlds; returns obs, rewards (B, N), terminated (B, N), truncated (B, N), info."""
        require_reset(self.sim, "step()")
        a = np.ascontiguousarray(actions)  # as the kernels take it, so that they copy nothing
        sim = self.sim
        shape = self._action_shape
        if a.shape != shape:
            raise ValueError(f"actions must have shape {shape} (worlds, robot slots, 2), got {a.shape}")
        if a.dtype.kind not in "fiu":
            raise ValueError(f"actions must be real numbers, got dtype {a.dtype}")
        # One pass for the common case: max |a| <= 1 (+ rounding) fails for NaN and inf as well.
        top = action_bound(a, sim.present)
        if not (top <= 1.0 + ROUNDING or (self.action_bounds == "clip" and top < np.inf)):
            self._raise_for(a)
        step = decide(sim, a if top <= 1.0 else np.clip(a, -1.0, 1.0), self.action_repeat)
        obs, observed = step.obs, step.observed
        rewards = step.reward.astype(np.float32)
        terminated = step.terminated.copy()
        done = step.done.copy()
        truncated = step.truncated[:, None] & observed if step.any_done else np.zeros(shape[:2], bool)
        info = {  # each step makes its own distance errors and contacts; the next step reads `assigned`
            "done": done,
            "distance_error": step.distance_error,
            "node": step.node.copy(),
            "collisions": step.contacts,
        }
        if step.any_done:
            worlds = np.flatnonzero(done)
            info["final_observation"] = obs.copy()
            info["final_active"] = observed.copy()
            if self.keep_final_state:
                info["final_state"] = state_vector(sim, self.state_pad)
            obs[worlds] = self.restart(worlds)
        info["active"] = sim.present.copy()
        return obs, rewards, terminated, truncated, info

    def restart(self, worlds):
        """Start the next episode of `worlds` (indices) now, each from its own generator, as an
        ended episode's world is restarted; returns their first observations (len, N, obs_dim)."""
        require_reset(self.sim, "restart()")
        worlds = np.asarray(worlds, int)
        self.sim.reset([self.scenario.sample(self._rngs[w]) for w in worlds], worlds, [self._rngs[w] for w in worlds])
        return self.sim.observations()[worlds]

    def _raise_for(self, actions):
        """The error of the first present slot whose action is not finite, else (in "error"
        mode) of the first one out of range."""
        live = self.sim.present
        bad = np.argwhere(live & ~np.isfinite(actions).all(-1))
        if not len(bad):
            bad = np.argwhere(live & (np.abs(actions) > 1.0 + ROUNDING).any(-1))
        w, i = bad[0]
        unit_action(f"actions[{w}, {i}]", actions[w, i], self.action_bounds)

    def state(self):
        """Global state (B, S) float32 of every world, world frame (see `state_vector`)."""
        require_reset(self.sim, "state()")
        return state_vector(self.sim, self.state_pad)


def vector_env(scenario="random", num_worlds=8, seed=None, action_bounds="clip", action_repeat=1, **overrides):
    """A `FormationVectorEnv` of `num_worlds` worlds of `scenario` (name, TOML path or object),
    each step `action_repeat` engine steps of dt."""
    return FormationVectorEnv(scenario, num_worlds, seed, action_bounds, action_repeat, **overrides)
