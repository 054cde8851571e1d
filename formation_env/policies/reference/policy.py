"""The paper's controller as a policy: acts on each robot's own observation only.

Benzerrouk, Adouane, Lequievre, Martinet, IROS 2010: attraction to a dynamical target (eq. 12),
limit-cycle obstacle avoidance (eqs. 17-19, Algorithm 2), hierarchical set-point selection and
one Lyapunov-stable control law (eqs. 20-23). The maths is in `formation_env.control`; this
module parses observations, keeps per-slot memory batched over (B worlds, N robot slots) and
turns the law's (v, omega) into unit actions.

Everything is computed in the robot's own frame (robot at the origin, heading 0), as the
observations are. Memory from the previous period (latched obstacle centre, node position,
set-point angle) is moved into the new frame by the robot's own motion over dt, which the
observation gives exactly (last commanded v and omega, integrated exactly by the world).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .. import kernels
from ..control import (
    Memory,
    ReferenceParams,
    attraction_setpoint,
    clearance_speed,
    compensated_setpoint,
    heading_error,
    linear_speed,
    lyapunov,
    saturate,
    select,
    setpoint_rate,
    turn_before_go,
    turn_rate,
)
from ..control.selection import Bodies
from ..control.vectors import dot, norm
from ..observations import HEAD, NEIGHBOUR
from ..world import integrate_unicycle, wrap_angle
from .base import BatchPolicy, unit_action

# The memory's arrays in the order the compiled kernels take them.
MEMORY = ("body_vel", "theta_s", "repulsive", "node_index", "node_xy", "node_vel", "shadowed", "frozen", "present",
          "progress")  # after the Memory fields
MODES = ("idle", "attraction", "avoidance")  # diagnostics "mode" codes -1, 0, 1
PHASES = ("none", "attractive", "repulsive")  # diagnostics "phase" codes 0, 1, 2


def ego_motion(v, omega, dt):
    """The robot's new pose in its previous frame after dt (s) at (v m/s, omega rad/s):
    shift (..., 2) m and rotation (...) rad, by the same exact arc the world integrates."""
    pose = integrate_unicycle(np.zeros(np.shape(v) + (3,)), v, omega, dt)
    return pose[..., :2], omega * dt


def into_new_frame(points, shift, rotation):
    """Points (..., 2) m given in the previous robot frame, expressed in the current one."""
    c, s = np.cos(rotation), np.sin(rotation)
    d = points - shift
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


class ReferencePolicy(BatchPolicy):
    """Reference controller for every robot slot; see the module docstring.

    env supplies possible_agents, action/observation spaces, `scenario` (dt, v_max, omega_max,
    allow_reverse) and `observation_layout`. `params` (ReferenceParams) or keyword overrides of
    its fields; v_max and omega_max default to the scenario's and cannot exceed them (the action
    scaling saturates there); dt is always the scenario's.

    After each call, `diagnostics_batch` holds arrays (B, N): mode (-1 idle = no node or absent,
    0 attraction, 1 avoidance), obstacle (index into the observation's neighbour blocks: 0..K_o-1
    obstacle slots, K_o..K_o+K_r-1 robot slots, the lowest member for a merged cluster; -1 in
    attraction), obstacle_is_robot, obstacle_xy (B,N,2) m robot frame, direction (+1 CW, -1 CCW,
    0), phase (0 none, 1 attractive, 2 repulsive), setpoint (rad, robot frame, i.e. theta~),
    lyapunov (rad^2), omega_s (rad/s), v (m/s), omega (rad/s), shadowed, held, unreachable.
    `diagnostics[agent]` gives the same for world 0 as plain Python values.
    """

    def __init__(self, env, params=None, **overrides):
        super().__init__(env)
        sc = env.scenario
        self.layout = env.observation_layout
        self.allow_reverse = bool(sc.allow_reverse)
        self.v_limit, self.omega_limit = float(sc.v_max), float(sc.omega_max)
        base = params or ReferenceParams(v_max=sc.v_max, omega_max=sc.omega_max, dt=sc.dt)
        # dt is the env's control period, not a tuning knob: finite differences and ego-motion need it.
        self.params = replace(base, **{**overrides, "dt": float(sc.dt)})
        p = self.params
        if p.v_max > self.v_limit or p.omega_max > self.omega_limit:
            raise ValueError(f"ReferenceParams v_max={p.v_max}, omega_max={p.omega_max} exceed the scenario's "
                             f"action range v_max={self.v_limit}, omega_max={self.omega_limit}")
        self._head = {name: i for i, (name, _, _) in enumerate(HEAD)}
        self._gains = (None, None)  # (params, their kernels.reference.Gains)
        heads = ("speed", "turn_rate", "radius", "progress", "has_node", "node_index", "node_x", "node_y", "node_vx",
                 "node_vy")
        self._heads = tuple(self._head[k] for k in heads) + (self.layout.obstacle_slice.start,
                                                             self.layout.robot_slice.start)
        self.memory = None
        self.diagnostics_batch = {}

    # --- memory --------------------------------------------------------------------------
    def reset(self, seed=None):
        """Forget every slot's memory (the seed is unused: the controller is deterministic)."""
        self.memory = None
        self.diagnostics_batch = {}

    def _fresh(self, shape):
        sel = Memory.fresh(shape, self.params.chatter_switches + 1)
        return {
            "sel": sel, "body_vel": np.zeros(shape + (2,)), "theta_s": np.zeros(shape),
            "repulsive": np.zeros(shape, bool), "node_index": np.full(shape, -1.0),
            "node_xy": np.zeros(shape + (2,)), "node_vel": np.zeros(shape + (2,)),
            "shadowed": np.zeros(shape, bool), "frozen": np.zeros(shape, bool),
            "present": np.zeros(shape, bool), "progress": np.full(shape[:1], np.inf),
        }

    @staticmethod
    def _blend(keep, old, new):
        """Per-slot choice between two memories (keep (B, N) True -> old)."""
        if isinstance(old, Memory):
            return Memory(*(ReferencePolicy._blend(keep, o, n) for o, n in zip(old, new)))
        k = keep.reshape(keep.shape + (1,) * (old.ndim - keep.ndim))
        return np.where(k, old, new)

    # --- observation parsing -------------------------------------------------------------
    def _parse(self, obs):
        """Named fields of observations (B, N, obs_dim), robot frame; neighbours as `Bodies`
        (B, N, K_o + K_r): the observed obstacles, then the observed robots."""
        h = self._head
        col = lambda name: obs[..., h[name]]  # noqa: E731
        b, n = obs.shape[:2]
        lay = self.layout
        obst = obs[..., lay.obstacle_slice].reshape(b, n, lay.obstacles, len(NEIGHBOUR))
        robs = obs[..., lay.robot_slice].reshape(b, n, lay.robots, len(NEIGHBOUR))
        blocks = np.concatenate([obst, robs], axis=2)
        is_robot = np.broadcast_to(np.arange(lay.obstacles + lay.robots) >= lay.obstacles, blocks.shape[:3])
        bodies = Bodies(xy=blocks[..., 1:3], radius=blocks[..., 3], vel=blocks[..., 4:6],
                        mask=blocks[..., 0] > 0.5, is_robot=is_robot)
        return {
            "v": col("speed"), "omega": col("turn_rate"), "radius": col("radius"), "progress": col("progress"),
            "has_node": col("has_node") > 0.5, "node_index": col("node_index"),
            "node_xy": np.stack([col("node_x"), col("node_y")], -1),
            "node_heading": np.arctan2(col("node_sin"), col("node_cos")),
            "node_vel": np.stack([col("node_vx"), col("node_vy")], -1), "bodies": bodies,
        }

    # --- one period ----------------------------------------------------------------------
    def act_batch(self, obs):
        """Unit actions (B, N, 2) float32 for observations (B, N, obs_dim); absent slots get
        (v, omega) = (0, 0)."""
        obs = np.asarray(obs)
        b, n = obs.shape[:2]
        if self.memory is None or self.memory["present"].shape != (b, n):
            self.memory = self._fresh((b, n))
        if kernels.enabled and obs.dtype in (np.float32, np.float64):
            return self._act_compiled(obs)
        obs = obs.astype(float, copy=False)
        p = self.params
        dt = p.dt
        o = self._parse(obs)
        present = o["radius"] > 0.0
        mem = self.memory
        # A world whose progress went back has restarted (vector envs reset worlds on their own).
        restarted = o["progress"].max(-1) < mem["progress"]
        fresh = present & (~mem["present"] | restarted[:, None])
        blank = self._fresh((b, n))
        mem = {k: v if k == "progress" else self._blend(~fresh, v, blank[k]) for k, v in mem.items()}

        shift, rotation = ego_motion(o["v"], o["omega"], dt)
        sel_mem = mem["sel"]._replace(
            body_xy=into_new_frame(mem["sel"].body_xy + mem["body_vel"] * dt, shift, rotation),
        )
        node_pred = into_new_frame(mem["node_xy"] + mem["node_vel"] * dt, shift, rotation)
        has = o["has_node"] & present
        node_moved = norm(o["node_xy"] - node_pred) > p.node_jump
        node_switch = (o["node_index"] != mem["node_index"]) | node_moved

        sel = select(o["node_xy"], has, o["bodies"], o["radius"], sel_mem, p)
        target = sel.target_xy
        v_t = np.where(sel.shadowed, 0.0, norm(o["node_vel"]))
        theta_t = o["node_heading"]

        # Attraction set-point, eq. (12), with omega_S by finite difference.
        d_target = norm(target)
        v_att = np.clip(linear_speed(d_target, v_t, p.v_max, p.sigma), 0.0, p.v_max)
        th_att, _, frozen, unreachable = attraction_setpoint(target, theta_t, v_t, v_att, p.eps_d)
        w_att = np.where(frozen, 0.0, setpoint_rate(th_att, mem["theta_s"], o["omega"] * dt, dt))

        # Avoidance set-point, eq. (19), with the analytic omega_S of the limit cycle.
        rel = -sel.body_xy
        d_av = norm(rel) if p.speed_to_obstacle else d_target
        v_field = np.clip(linear_speed(d_av, v_t, p.v_max, p.sigma), 0.0, p.v_max)
        v_obs = self._compensation(rel, sel.body_vel, sel.body_is_robot)
        s = np.where(sel.avoiding, sel.s, 1)  # placeholders where not avoiding, masked out below
        r_c = np.where(sel.avoiding, sel.r_c, 1.0)
        cycle = (s, r_c, v_field, v_obs, p.mu, p.normalized_cycle)
        th_av, _, speed = compensated_setpoint(rel, np.zeros_like(rel), *cycle)
        v_av = np.minimum(speed, p.v_max)
        if p.use_turn_before_go:
            v_av = turn_before_go(v_av, heading_error(th_av, 0.0))
        avoid = sel.avoiding
        theta_s = np.where(avoid, th_av, th_att)
        v = self._barrier(np.where(avoid, v_av, v_att), o["bodies"], o["radius"])
        # The set-point rate follows the robot's actual motion this period: heading +x at the final v.
        own_vel = np.stack([v, np.zeros_like(v)], -1)
        _, w_av, _ = compensated_setpoint(rel, own_vel - sel.body_vel, *cycle)
        # omega_S restarts from 0 whenever the set-point is not the continuation of last period's.
        restart = (fresh | sel.switched | (sel.s != mem["sel"].s) | (sel.repulsive != mem["repulsive"])
                   | node_switch | (sel.shadowed != mem["shadowed"]) | (~avoid & (frozen != mem["frozen"])))
        omega_s = np.where(restart, 0.0, np.clip(np.where(avoid, w_av, w_att), -p.omega_max, p.omega_max))
        theta_tilde = heading_error(theta_s, 0.0)
        v, omega = saturate(v, turn_rate(omega_s, theta_tilde, p.k1), p.omega_max, p.v_wheel_max, p.wheel_base)
        v, omega = np.where(has, v, 0.0), np.where(has, omega, 0.0)

        self.memory = {
            "sel": sel_mem._replace(avoiding=avoid, body_xy=sel.body_xy, body_is_robot=sel.body_is_robot, r_i=sel.r_i,
                                    s=sel.s, switch_times=sel.switch_times, hold_until=sel.hold_until,
                                    time=sel_mem.time + dt),
            "body_vel": sel.body_vel, "theta_s": theta_s, "repulsive": sel.repulsive, "node_index": o["node_index"],
            "node_xy": o["node_xy"], "node_vel": o["node_vel"], "shadowed": sel.shadowed, "frozen": frozen,
            "present": present, "progress": o["progress"].max(-1),
        }
        self._record(has, sel, theta_s, theta_tilde, omega_s, v, omega, unreachable)
        return unit_action(v, omega, self.v_limit, self.omega_limit, self.allow_reverse)

    def _act_compiled(self, obs):
        """act_batch through kernels.reference for float32 or float64 obs: the same actions,
        memory and diagnostics bit for bit; numpy computes the exp, arcsin and atan2 values in
        between, on arrays of the same layout as in the numpy path (its SIMD loops depend on it)."""
        kr = kernels.reference
        b, n = obs.shape[:2]
        if self._gains[0] is not self.params:
            self._gains = (self.params, kr.Gains.from_params(self.params))
        g, k_o, k_r = self._gains[1], self.layout.obstacles, self.layout.robots
        mem = (*self.memory["sel"], *(self.memory[k] for k in MEMORY))
        out = tuple(map(np.empty_like, mem))  # the kernels write every element
        w = kr.arrays(kr.WORK, b, n)
        work = tuple(w.values())
        kr.select(obs, self._heads, k_o, k_r, mem, out, work, g)
        sin, cos = self._head["node_sin"], self._head["node_cos"]
        wide = obs
        if obs.dtype != np.float64:  # the two columns as float64, laid out as the numpy path's astype copy
            wide = np.empty_like(obs, dtype=np.float64)
            wide[..., sin], wide[..., cos] = obs[..., sin], obs[..., cos]
        np.arctan2(wide[..., sin], wide[..., cos], out=w["theta_t"])
        np.arctan2(w["target"][..., 1], w["target"][..., 0], out=w["gamma"])
        np.exp(w["x_att"], out=w["e_att"])
        np.exp(w["x_av"], out=w["e_av"])
        kr.fields(out, work, g)
        np.arcsin(w["asin_arg"], out=w["asin"])
        np.arctan2(w["u"][..., 1], w["u"][..., 0], out=w["theta_u"])
        self.diagnostics_batch = kr.arrays(kr.DIAGNOSTICS, b, n)
        actions = np.empty((b, n, 2), np.float32)
        kr.law(obs, self._heads, k_o, k_r, mem, out, work, g, (self.v_limit, self.omega_limit, self.allow_reverse),
               tuple(self.diagnostics_batch.values()), actions)
        self.memory = {"sel": Memory(*out[:len(Memory._fields)]), **dict(zip(MEMORY, out[len(Memory._fields):]))}
        return actions

    def _compensation(self, rel, vel, is_robot):
        """Velocity (B,N,2) m/s added to the field's desired velocity. An obstacle that does not
        react gets full compensation. A robot reacts to us in turn, and copying its whole velocity
        makes two robots copy each other until both saturate side by side and fly off together;
        so by default only its approach component along the line of centres is compensated,
        which pushes us away and is never an approach seen from the other robot."""
        p = self.params
        if not p.use_velocity_compensation:
            return np.zeros_like(vel)
        if p.robot_compensation == "full":
            return vel
        dist = norm(rel)[..., None]
        r_hat = rel / np.where(dist > 0.0, dist, 1.0)
        approach = np.maximum(dot(vel, r_hat), 0.0)[..., None] * r_hat
        robot = approach if p.robot_compensation == "approach" else np.zeros_like(vel)
        return np.where(is_robot[..., None], robot, vel)

    def _barrier(self, v, bodies, r_robot):
        """Speed barrier against every observed body (robot frame: heading = +x). Robots share
        the gap (each closes at most half of it), moving obstacles are credited their own speed
        away from the robot."""
        dist = norm(bodies.xy)
        safe = np.where(dist > 0.0, dist, 1.0)
        bearing_cos = np.where(bodies.mask, bodies.xy[..., 0] / safe, 0.0)
        gap = dist - bodies.radius - r_robot[..., None] - self.params.barrier_margin
        away = dot(bodies.vel, bodies.xy) / safe
        share = np.where(bodies.is_robot, 0.5, 1.0)
        return clearance_speed(v, bearing_cos, share * gap, self.params.barrier, np.where(bodies.is_robot, 0.0, away))

    # --- diagnostics ---------------------------------------------------------------------
    def _record(self, has, sel, theta_s, theta_tilde, omega_s, v, omega, unreachable):
        avoid = sel.avoiding & has
        self.diagnostics_batch = {
            "mode": np.where(has, avoid.astype(np.int64), -1),
            "obstacle": np.where(avoid, sel.body, -1),
            "obstacle_is_robot": sel.body_is_robot & avoid,
            "obstacle_xy": np.where(avoid[..., None], sel.body_xy, np.nan),
            "direction": np.where(avoid, sel.s, 0),
            "phase": np.where(avoid, np.where(sel.repulsive, 2, 1), 0),
            "setpoint": np.where(has, wrap_angle(theta_s), np.nan),
            "lyapunov": np.where(has, lyapunov(theta_tilde), 0.0),
            "omega_s": omega_s, "v": v, "omega": omega,
            "shadowed": sel.shadowed & has, "held": sel.held & has, "unreachable": unreachable & has & ~avoid,
        }

    @property
    def diagnostics(self):
        """{agent: {"mode", "obstacle", "direction", "phase", "setpoint", "lyapunov", ...}} for
        world 0 of the last call (the dict API); see the class docstring for the meanings."""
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
