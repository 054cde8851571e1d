"""The PettingZoo parallel environment: one world of the batched `Simulation`."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .. import render as renderers  # names load on first use: no pygame until a frame is drawn
from ..sim.observations import observation_bounds, state_size, state_vector
from ..scenarios import get_scenario
from ..sim.simulation import Simulation
from .checks import ROUNDING, action_bounds_mode, require_reset, unit_action
from .decision import check_action_repeat, decide

ENV_NAME = "formation_v0"


class FormationParallelEnv(ParallelEnv):
    """N unicycle robots reach and keep a formation that moves as a dynamical virtual structure: a
    main target follows its trajectory and node i sits at (D_i, Phi_i) from it; each robot is
    assigned a node (the paper's Algorithm 1 by default) and avoids circular obstacles and the
    other robots on its way. Robots may join or leave mid-episode and the formation may change
    shape. SI units (m, s, rad), angles in (-pi, pi]; agents, episodes and seeding are described
    in docs/getting_started.md.

    Actions: `Box(-1, 1, (2,), float32)` per agent, a[0] -> v in [0, v_max] ([-v_max, v_max] with
    `allow_reverse`), a[1] -> omega in [-omega_max, omega_max]; entries beyond +-1 saturate
    (`action_bounds="clip"`, the default) or raise ValueError ("error"); NaN, inf, a wrong shape
    or agent always raise ValueError naming the agent and the value.
    Observations: `Box(low, high, (obs_dim,), float32)` per agent in the robot's own frame, finite
    bounds where a field has one (`observation_bounds`); fields in
    `env.observation_layout.fields()` and docs/observations.md. Rewards: docs/rewards.md.
    Infos (per agent): "t" (s), "node" (int, -1 none), "distance_error" (m), "collisions" =
    {"robot", "obstacle", "wall"} contact events that started this step, "pose" (x, y, theta).

    Arguments: `scenario`, a bundled name, a TOML path or a Scenario; `render_mode`: None, "human"
    or "rgb_array"; `max_cycles` (engine steps of dt); `action_bounds`, "clip" or "error";
    `action_repeat` (int >= 1, default 1): engine steps of dt each `step` applies its actions for,
    so a policy decides every `control_period` = dt * action_repeat s; rewards are then summed over
    those engine steps (per_second rewards stay per second of each engine step), "collisions" counts
    the period's events, the period ends early where the episode ends, a robot that leaves inside
    it reports its last observation and one that joins stands still until the period ends
    (`envs/decision.py`); any top-level scenario field as a keyword override. `on_engine_step`, a
    callable or None, is called after every engine step. `state()` and `render()` before `reset()`
    raise RuntimeError.
    """

    metadata = {"name": ENV_NAME, "render_modes": ["human", "rgb_array"], "render_fps": 20, "is_parallelizable": True}

    def __init__(self, scenario="paper_diamond", render_mode=None, max_cycles=None, action_bounds="clip", action_repeat=1,
                 **overrides):
        self.action_bounds = action_bounds_mode(action_bounds)
        self.action_repeat = check_action_repeat(action_repeat)
        self.on_engine_step = None
        if max_cycles is not None:
            overrides["max_cycles"] = max_cycles
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.scenario = get_scenario(scenario, **overrides)
        self.render_mode = render_mode
        self.sim = Simulation(self.scenario, num_worlds=1)
        self.observation_layout = self.sim.layout
        self.possible_agents = [f"robot_{i}" for i in range(self.scenario.dims()[0])]
        self._slot = {a: i for i, a in enumerate(self.possible_agents)}
        self._obs_space = spaces.Box(*observation_bounds(self.observation_layout, self.scenario), dtype=np.float32)
        self._act_spaces = {a: spaces.Box(-1.0, 1.0, (2,), np.float32) for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, (state_size(self.scenario.dims()),), np.float32)
        self.agents, self._agent_set = [], set()
        self._rng = np.random.default_rng()
        self._renderer = None

    @property
    def dt(self):
        """Engine step (s)."""
        return self.sim.dt

    @property
    def control_period(self):
        """Time (s) between decisions: dt * action_repeat."""
        return self.sim.dt * self.action_repeat

    @property
    def max_cycles(self):
        """Steps until truncation (settable; takes effect at once)."""
        return self.sim.max_cycles

    @max_cycles.setter
    def max_cycles(self, value):
        if not (isinstance(value, (int, np.integer)) and value > 0):
            raise ValueError(f"max_cycles must be a positive int, got {value!r}")
        self.sim.max_cycles = int(value)

    def observation_space(self, agent):
        """Box of one robot's observation (the same object every call)."""
        self._check_agent(agent)
        return self._obs_space

    def action_space(self, agent):
        """Box(-1, 1, (2,)) of one robot's action (the same object every call)."""
        self._check_agent(agent)
        return self._act_spaces[agent]

    def _check_agent(self, agent):
        if agent not in self.possible_agents:
            raise KeyError(f"unknown agent {agent!r}; expected one of {self.possible_agents}")

    def reset(self, seed=None, options=None):
        """Start an episode; returns (observations, infos) of the robots present at t = 0."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            # pettingzoo's seed tests seed only the spaces of agents present after reset; a robot
            # that joins later must sample reproducibly too.
            for i, a in enumerate(self.possible_agents):
                self._act_spaces[a].seed(seed + 1000 + i)
        self.sim.reset([self.scenario.sample(self._rng)], generators=[self._rng])
        self._sync_agents()
        if self._renderer is not None:
            self._renderer.reset()
        return self._observations(self.agents), self._infos(self.agents)

    def step(self, actions):
        """Apply {agent: action} for every agent in `agents`; returns the five PettingZoo dicts."""
        if not self.agents:
            raise RuntimeError("step() called with no agents: call reset() first (the episode is over)")
        step = decide(self.sim, self._action_array(actions), self.action_repeat, self.on_engine_step)
        was = self.agents
        # One tolist() per array, then plain Python lookups: cheaper than numpy scalar indexing.
        gone = step.terminated[0].tolist()
        slot = self._slot
        trunc = bool(step.truncated[0])
        self._sync_agents()
        reported = was + [a for a in self.agents if a not in was]  # leavers report once more
        obs = self._observations(reported, step.obs)
        rew = step.reward[0].tolist()
        rewards = {a: rew[slot[a]] for a in reported}
        terminations = {a: a in was and gone[slot[a]] for a in reported}
        truncations = dict.fromkeys(reported, trunc)
        infos = self._infos(reported, step.contacts)
        if trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def _action_array(self, actions):
        """Validate the action dict (nothing changes on error) into a (1, N, 2) array."""
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        if actions.keys() == self._agent_set:
            acts = list(actions.values())
            if all(type(v) is np.ndarray and v.shape == (2,) and v.dtype.kind in "fiu" for v in acts):
                arr = np.array(acts, dtype=float)
                top = np.abs(arr).max()  # NaN and inf fail both tests below
                if top <= 1.0 + ROUNDING or (self.action_bounds == "clip" and top < np.inf):
                    arr = arr if top <= 1.0 else np.clip(arr, -1.0, 1.0)
                    if list(actions) == self.possible_agents:
                        return arr[None]  # every slot, in slot order: the array is the batch
                    out = np.zeros((1, len(self.possible_agents), 2))
                    out[0, [self._slot[a] for a in actions]] = arr
                    return out
        unknown = [a for a in actions if a not in self.agents]
        if unknown:
            raise ValueError(f"actions for agents not in env.agents: {unknown}; present agents: {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"missing actions for agents {missing}")
        out = np.zeros((1, len(self.possible_agents), 2))
        for a, act in actions.items():
            out[0, self._slot[a]] = self.check_action(a, act)
        return out

    def check_action(self, agent, action):
        """`action` of `agent` as the (2,) float array a step applies, or ValueError naming both
        (the AEC view checks each action as it is given, so an error blames its agent)."""
        return unit_action(f"action for {agent}", action, self.action_bounds)

    def _sync_agents(self):
        self.agents = [a for a, p in zip(self.possible_agents, self.sim.present[0].tolist()) if p]
        self._agent_set = set(self.agents)

    def _observations(self, agents, obs=None):
        """{agent: observation}; obs (1, N, obs_dim): the step's, when it made them."""
        obs = (self.sim.observations() if obs is None else obs)[0]
        return {a: obs[self._slot[a]] for a in agents}

    def _infos(self, agents, contacts=None):
        """{agent: info} of the state now; contacts (1, N, 3): the events to report, else the last step's."""
        sim = self.sim
        t = float(sim.step_count[0] * sim.dt)  # sim.time[0] without the (B,) array
        node = sim.assigned[0].tolist()
        err = sim.distance_error[0].tolist()
        c = sim.contacts if contacts is None else contacts
        robot, obstacle, wall = (c[0, :, j].tolist() for j in range(3))
        pose = sim.world.pose[0].tolist()
        return {a: {"t": t, "node": node[i], "distance_error": err[i],
                    "collisions": {"robot": robot[i], "obstacle": obstacle[i], "wall": wall[i]},
                    "pose": tuple(pose[i])}
                for a, i in zip(agents, map(self._slot.__getitem__, agents))}

    def state(self):
        """Global state vector (world frame) for centralized critics; see `state_vector`."""
        require_reset(self.sim, "state()")
        return state_vector(self.sim)[0]

    def render(self):
        """rgb_array: uint8 (H, W, 3) frame; human: draw to a window and return None."""
        require_reset(self.sim, "render()")
        if self.render_mode is None:
            return None
        if self._renderer is None:
            self._renderer = renderers.PygameRenderer(self.render_mode, fps=self.metadata["render_fps"])
        return self._renderer.render(self.sim)

    def close(self):
        """Release the renderer (and its window)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
