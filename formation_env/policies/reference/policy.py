"""The paper's controller as a policy, acting on each robot's own observation only: its Python side
(parameters, memory, diagnostics) around one compiled call per period for every robot (`driver.act`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..base import BatchPolicy
from .driver import Columns, Diagnostics, Limits, Memory, act
from .params import Gains, ReferenceParams

MODES = ("idle", "attraction", "avoidance")  # diagnostics "mode" codes -1, 0, 1
PHASES = ("none", "attractive", "repulsive")  # diagnostics "phase" codes 0, 1, 2


class ReferencePolicy(BatchPolicy):
    """Reference controller for every robot slot; see the module docstring.

    env supplies possible_agents, action/observation spaces, `scenario` (dt, v_max, omega_max,
    allow_reverse) and `observation_layout`. `params` (ReferenceParams) or keyword overrides of
    its fields; v_max and omega_max default to the scenario's and cannot exceed them (the action
    scaling saturates there); dt is always the env's decision period, `env.control_period` (dt *
    action_repeat s; the scenario's dt for an env without one).

    `memory` is a `driver.Memory` of arrays over (B worlds, N slots), None until the first call and
    after `reset`, updated in place by every call. After each call, `diagnostics_batch` holds arrays
    (B, N): mode (-1 idle = no node or absent, 0 attraction, 1 avoidance), obstacle (index into the
    observation's neighbour blocks: 0..K_o-1 obstacle slots, K_o..K_o+K_r-1 robot slots, the lowest
    member for a merged cluster; -1 in attraction), obstacle_is_robot, obstacle_xy (B,N,2) m robot
    frame, direction (+1 CW, -1 CCW, 0), phase (0 none, 1 attractive, 2 repulsive), setpoint (rad,
    robot frame, i.e. theta~), lyapunov (rad^2), omega_s (rad/s), v (m/s), omega (rad/s), shadowed,
    held, unreachable. `diagnostics[agent]` gives the same for world 0 as plain Python values."""

    def __init__(self, env, params=None, **overrides):
        super().__init__(env)
        sc = env.scenario
        self.layout = env.observation_layout
        self.allow_reverse = bool(sc.allow_reverse)
        self.v_limit, self.omega_limit = float(sc.v_max), float(sc.omega_max)
        period = float(getattr(env, "control_period", sc.dt))
        base = params or ReferenceParams(v_max=sc.v_max, omega_max=sc.omega_max, dt=period)
        # dt is the time between the policy's calls, not a tuning knob: finite differences and
        # ego-motion span one decision, however many engine steps it holds.
        self.params = replace(base, **{**overrides, "dt": period})
        p = self.params
        if p.v_max > self.v_limit or p.omega_max > self.omega_limit:
            raise ValueError(f"ReferenceParams v_max={p.v_max}, omega_max={p.omega_max} exceed the scenario's "
                             f"action range v_max={self.v_limit}, omega_max={self.omega_limit}")
        self._columns = Columns.of(self.layout)
        self._limits = Limits(self.v_limit, self.omega_limit, self.allow_reverse)
        self._gains = (None, None)  # (params, their Gains): rebuilt when `params` is replaced
        self.memory = None
        self.diagnostics_batch = {}

    @classmethod
    def paper(cls, env, **overrides):
        """The `reference_paper` policy: the controller as the paper writes it (`ReferenceParams.literal`)."""
        sc = env.scenario
        return cls(env, ReferenceParams.literal(v_max=sc.v_max, omega_max=sc.omega_max, dt=sc.dt), **overrides)

    def reset(self, seed=None):
        """Forget every slot's memory (the seed is unused: the controller is deterministic)."""
        self.memory = None
        self.diagnostics_batch = {}

    def act_batch(self, obs):
        """Unit actions (B, N, 2) float32 for observations (B, N, obs_dim), float32 or float64
        (others are read as float64); absent slots get (v, omega) = (0, 0)."""
        obs = np.asarray(obs)
        if obs.dtype not in (np.float32, np.float64):
            obs = obs.astype(np.float64)
        obs = np.ascontiguousarray(obs)
        b, n = obs.shape[:2]
        if self._gains[0] is not self.params:
            self._gains = (self.params, Gains.from_params(self.params))
        history = self.params.chatter_switches + 1
        if self.memory is None or self.memory.switch_times.shape != (b, n, history):
            self.memory = Memory.fresh(b, n, history)
        actions = np.empty((b, n, 2), np.float32)
        diagnostics = Diagnostics.empty(b, n)
        act(obs, self.memory, self._gains[1], self._columns, self._limits, actions, diagnostics)
        self.diagnostics_batch = diagnostics._asdict()
        return actions

    @property
    def diagnostics(self):
        """{agent: {"mode", "obstacle", "obstacle_kind", "direction", "phase", "setpoint", "lyapunov"}}
        for world 0 of the last call (the dict API); meanings in the class docstring."""
        d = self.diagnostics_batch
        if not d:
            return {}
        out = {}
        for agent, i in self.slots.items():
            avoid = d["mode"][0, i] == 1
            out[agent] = {
                "mode": MODES[d["mode"][0, i] + 1],
                "obstacle": int(d["obstacle"][0, i]) if avoid else None,
                "obstacle_kind": ("robot" if d["obstacle_is_robot"][0, i] else "obstacle") if avoid else None,
                "direction": int(d["direction"][0, i]),
                "phase": PHASES[d["phase"][0, i]],
                "setpoint": float(d["setpoint"][0, i]),
                "lyapunov": float(d["lyapunov"][0, i]),
            }
        return out
