"""One control period of the reference controller for every robot: the batched driver `act`.

`act` is one compiled loop over worlds and robot slots. For each robot it reads its own observation
(`observe`, `observe_bodies`; robot frame: robot at the origin, heading 0, so theta~ = theta_S),
moves its memory into the new frame (`recall`), selects attraction or avoidance (`selection.select`,
the paper's hierarchical selection block), computes the set-point of eq. (12) or (19), its rate
omega_S and the law of eqs. (20)-(23) (`command`), then writes the memory (`remember`), diagnostics
(`record`) and action (`unit_action`). The memory (avoided body's centre, node position, set-point
angle) moves into the new frame by the robot's own motion over dt, which the observation gives
exactly (last commanded v and omega, integrated along the world's exact arc, `sim.jit.arc`).
Shapes: B worlds, N robot slots, D observation columns, C switch times. Lengths in m, speeds in
m/s, angles in rad, times in s. Tags: [P] the paper's equation or rule, [X] ours.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ...sim.jit import arc, jit
from ...sim.observations import HEAD, NEIGHBOUR
from .attraction import attraction_setpoint, setpoint_rate
from .law import approach_speed, barrier_speed, heading_error, linear_speed, lyapunov, saturate, turn_before_go, turn_rate
from .limit_cycle import Cycle, compensation, cycle_setpoint, cycle_setpoint_rate
from .selection import BODY, record_switch, select
from .vectors import length


_COLUMNS = ([name for name, _, _ in HEAD] + [f"b_{name}" for name, _, _ in NEIGHBOUR]
            + ["obstacles", "robots", "k_o", "k_r", "block"])


class Columns(NamedTuple("Columns", [(name, int) for name in _COLUMNS])):
    """Where each quantity sits in one robot's observation vector (`sim.observations`): the head
    columns by their HEAD names; b_* the offsets inside a neighbour block by their NEIGHBOUR names;
    obstacles, robots the first columns of the k_o obstacle and k_r robot blocks of `block` columns."""

    __slots__ = ()

    @classmethod
    def of(cls, layout):
        """Columns of an `ObservationLayout`."""
        head = {name: k for k, (name, _, _) in enumerate(HEAD)}
        block = {f"b_{name}": k for k, (name, _, _) in enumerate(NEIGHBOUR)}
        return cls(**head, **block, obstacles=layout.obstacle_slice.start, robots=layout.robot_slice.start,
                   k_o=layout.obstacles, k_r=layout.robots, block=len(NEIGHBOUR))


class Limits(NamedTuple):
    """The scenario's action scaling: v_max (m/s), omega_max (rad/s), allow_reverse (bool)."""

    v_max: float
    omega_max: float
    allow_reverse: bool


class Memory(NamedTuple):
    """What the controller keeps between periods, per (world, slot), in that period's robot frame."""

    present: np.ndarray  # (B,N) bool
    progress: np.ndarray  # (B,) the world's last progress column (a drop = restart)
    avoiding: np.ndarray  # (B,N) bool; then of the avoided body:
    body_xy: np.ndarray  # (B,N,2) m
    body_vel: np.ndarray  # (B,N,2) m/s
    body_is_robot: np.ndarray  # (B,N) bool
    s: np.ndarray  # (B,N) int
    repulsive: np.ndarray  # (B,N) bool
    switch_times: np.ndarray  # (B,N,C) s the last C controller switches, newest first (-inf: none)
    hold_until: np.ndarray  # (B,N) s end of a chatter hold
    time: np.ndarray  # (B,N) s the robot's clock
    theta_s: np.ndarray  # (B,N) rad the set-point
    node_index: np.ndarray  # (B,N); then the node as observed:
    node_xy: np.ndarray  # (B,N,2) m
    node_vel: np.ndarray  # (B,N,2) m/s
    shadowed: np.ndarray  # (B,N) bool

    @classmethod
    def fresh(cls, b, n, history):
        """The memory of b worlds of n slots that have seen nothing yet, C = history switch times:
        every slot absent and as `forget` leaves it; progress inf, so any progress is a restart."""
        shape = {"progress": (b,), "body_xy": (b, n, 2), "body_vel": (b, n, 2), "node_xy": (b, n, 2),
                 "node_vel": (b, n, 2), "switch_times": (b, n, history)}
        flags = ("present", "avoiding", "body_is_robot", "repulsive", "shadowed")
        dtype = {**dict.fromkeys(flags, np.bool_), "s": np.int64}
        fill = {"progress": np.inf, "switch_times": -np.inf, "hold_until": -np.inf, "node_index": -1.0}
        return cls(*(np.full(shape.get(f, (b, n)), fill.get(f, 0), dtype.get(f, np.float64)) for f in cls._fields))


# ReferencePolicy.diagnostics_batch: key and dtype, in order (meanings in its docstring).
DIAGNOSTICS = {"mode": np.int64, "obstacle": np.int64, "obstacle_is_robot": np.bool_, "obstacle_xy": np.float64,
               "direction": np.int64, "phase": np.int64, "setpoint": np.float64, "lyapunov": np.float64,
               "omega_s": np.float64, "v": np.float64, "omega": np.float64, "shadowed": np.bool_, "held": np.bool_,
               "unreachable": np.bool_}


class Diagnostics(NamedTuple("Diagnostics", [(key, np.ndarray) for key in DIAGNOSTICS])):
    """The diagnostics as arrays (B, N), obstacle_xy (B, N, 2) m."""

    __slots__ = ()

    @classmethod
    def empty(cls, b, n):
        """Uninitialized diagnostics of b worlds of n slots (`act` writes every entry)."""
        return cls(*(np.empty((b, n, 2) if k == "obstacle_xy" else (b, n), t) for k, t in DIAGNOSTICS.items()))


class Robot(NamedTuple):
    """One robot's own observation, float64, robot frame."""

    v: float  # m/s, last commanded
    omega: float  # rad/s, last commanded
    radius: float  # m
    present: bool  # radius > 0
    has_node: bool
    node_index: float
    node: tuple  # m
    node_vel: tuple  # m/s
    theta_t: float  # rad, node heading
    v_t: float  # m/s, node speed


class Motion(NamedTuple):
    """The robot's motion over the last period, seen from its previous frame: x, y (m) its new
    position, rotation (rad) its turn."""

    x: float
    y: float
    rotation: float


class Past(NamedTuple):
    """The previous period's memory of one robot in the current frame (`recall`): body_xy and
    node_xy are where the avoided body and the node should be now (m); the rest as in `Memory`."""

    avoiding: bool
    body_xy: tuple
    body_is_robot: bool
    s: int
    repulsive: bool
    hold_until: float
    time: float
    theta_s: float
    node_index: float
    node_xy: tuple
    shadowed: bool


class Command(NamedTuple):
    """What the law commands one robot."""

    has_node: bool
    theta_s: float  # rad, set-point, robot frame
    theta_tilde: float  # rad, heading error
    omega_s: float  # rad/s, set-point rate
    v: float  # m/s, after saturation (0 without a node)
    omega: float  # rad/s, after saturation (0 without a node)
    unreachable: bool  # of the attraction set-point


@jit
def _read(obs, w, i, k):
    """Column k of robot (w, i)'s observation as float64, whatever obs holds (numba's float() keeps
    float32). Indexing obs itself, not a row view of it: a view would cost a reference count."""
    return np.float64(obs[w, i, k])


@jit
def observe(obs, w, i, col):
    """The `Robot` of robot (w, i) in observations obs (B, N, D) float32 or float64, columns col."""
    radius = _read(obs, w, i, col.radius)
    node = (_read(obs, w, i, col.node_x), _read(obs, w, i, col.node_y))
    node_vel = (_read(obs, w, i, col.node_vx), _read(obs, w, i, col.node_vy))
    theta_t = math.atan2(_read(obs, w, i, col.node_sin), _read(obs, w, i, col.node_cos))
    return Robot(v=_read(obs, w, i, col.speed), omega=_read(obs, w, i, col.turn_rate), radius=radius,
                 present=radius > 0.0, has_node=_read(obs, w, i, col.has_node) > 0.5 and radius > 0.0,
                 node_index=_read(obs, w, i, col.node_index), node=node, node_vel=node_vel, theta_t=theta_t,
                 v_t=length(node_vel))


@jit
def observe_bodies(obs, w, i, col, bodies):
    """Fill bodies (K = k_o + k_r of `selection.BODY`) from the neighbour blocks of robot (w, i)'s
    observation in obs (B, N, D): the observed obstacles, then the observed robots."""
    for j in range(col.k_o + col.k_r):
        at = col.obstacles + col.block * j if j < col.k_o else col.robots + col.block * (j - col.k_o)
        body = bodies[j]
        body.mask = _read(obs, w, i, at + col.b_mask) > 0.5
        body.x, body.y = _read(obs, w, i, at + col.b_x), _read(obs, w, i, at + col.b_y)
        body.radius = _read(obs, w, i, at + col.b_radius)
        body.vx, body.vy = _read(obs, w, i, at + col.b_vx), _read(obs, w, i, at + col.b_vy)
        body.robot = j >= col.k_o


@jit
def ego_motion(v, omega, dt):
    """The robot's `Motion` over dt (s) at (v m/s, omega rad/s): the exact arc the world integrates."""
    x, y, rotation = arc(0.0, 0.0, 0.0, v, omega, dt)
    return Motion(x, y, rotation)


@jit
def into_new_frame(point, motion):
    """A point (m) given in the previous robot frame, expressed in the current one."""
    cos, sin = math.cos(motion.rotation), math.sin(motion.rotation)
    dx, dy = point[0] - motion.x, point[1] - motion.y
    return cos * dx + sin * dy, -sin * dx + cos * dy


@jit
def forget(memory, w, i):
    """Memory of slot (w, i) as for a robot that has just appeared: attraction, no body avoided, no
    switches, no node seen before."""
    memory.avoiding[w, i], memory.body_is_robot[w, i], memory.repulsive[w, i] = False, False, False
    memory.body_xy[w, i], memory.body_vel[w, i], memory.node_xy[w, i], memory.node_vel[w, i] = 0.0, 0.0, 0.0, 0.0
    memory.s[w, i], memory.switch_times[w, i], memory.hold_until[w, i] = 0, -np.inf, -np.inf
    memory.time[w, i], memory.theta_s[w, i], memory.node_index[w, i] = 0.0, 0.0, -1.0
    memory.shadowed[w, i] = False


@jit
def recall(memory, w, i, motion, dt):
    """The `Past` of slot (w, i): the avoided body and the node moved on by their velocities over
    dt (s), then into the current frame by the robot's own motion."""
    b, bv, n, nv = memory.body_xy, memory.body_vel, memory.node_xy, memory.node_vel
    body_xy = into_new_frame((b[w, i, 0] + bv[w, i, 0] * dt, b[w, i, 1] + bv[w, i, 1] * dt), motion)
    node_xy = into_new_frame((n[w, i, 0] + nv[w, i, 0] * dt, n[w, i, 1] + nv[w, i, 1] * dt), motion)
    return Past(avoiding=memory.avoiding[w, i], body_xy=body_xy, body_is_robot=memory.body_is_robot[w, i],
                s=memory.s[w, i], repulsive=memory.repulsive[w, i],
                hold_until=memory.hold_until[w, i], time=memory.time[w, i], theta_s=memory.theta_s[w, i],
                node_index=memory.node_index[w, i], node_xy=node_xy, shadowed=memory.shadowed[w, i])


@jit
def remember(memory, w, i, robot, sel, cmd, past, g):
    """Write slot (w, i) of memory for the next period: a switch goes into the chatter guard's
    history (`record_switch`), the clock advances by dt."""
    hold_until = past.hold_until
    if sel.switched:
        hold_until = record_switch(memory.switch_times[w, i], past.time, g.window, g.hold, hold_until)
    memory.present[w, i], memory.avoiding[w, i] = robot.present, sel.avoiding
    memory.body_xy[w, i, 0], memory.body_xy[w, i, 1] = sel.body_xy
    memory.body_vel[w, i, 0], memory.body_vel[w, i, 1] = sel.body_vel
    memory.body_is_robot[w, i], memory.s[w, i] = sel.body_is_robot, sel.s
    memory.repulsive[w, i], memory.hold_until[w, i], memory.time[w, i] = sel.repulsive, hold_until, past.time + g.dt
    memory.theta_s[w, i], memory.node_index[w, i] = cmd.theta_s, robot.node_index
    memory.node_xy[w, i, 0], memory.node_xy[w, i, 1] = robot.node
    memory.node_vel[w, i, 0], memory.node_vel[w, i, 1] = robot.node_vel
    memory.shadowed[w, i] = sel.shadowed


@jit
def attraction_speed(d_target, v_t, g):
    """The attraction's speed (m/s) before the barrier: eq. (20a) [P], at least the final-approach
    floor [X], within [0, v_max]; d_target (m) to the node moving at v_t (m/s)."""
    v = max(linear_speed(d_target, v_t, g.v_max, g.sigma), approach_speed(d_target, v_t, g.approach_gain))
    return min(max(v, 0.0), g.v_max)


@jit
def attraction(sel, v_t, theta_t, past, motion, barrier, g):
    """Attraction set-point [P]: (theta_S rad, v m/s, omega_S rad/s by finite difference [X],
    unreachable) for the node at sel.target (after the shadow rule) moving at v_t (m/s) along
    theta_t (rad). v: eq. (20a), at least the final-approach floor [X], then the speed barrier
    (m/s); eq. (12)'s b = v_T / v is taken at that final v."""
    v = min(attraction_speed(length(sel.target), v_t, g), barrier)
    theta_s, _, unreachable = attraction_setpoint(sel.target, theta_t, v_t, v)
    return theta_s, v, setpoint_rate(theta_s, past.theta_s, motion.rotation, g.dt), unreachable


@jit
def avoidance(sel, v_t, barrier, g):
    """Avoidance set-point [P]: (theta_S rad, v m/s, omega_S rad/s) on the limit cycle round the
    selected body, eq. (19) with velocity compensation [X]; v from eq. (20a) with d_S to the body
    centre (P_S = O, speed_to_obstacle) or to the target, then [X] turn-before-go and the speed
    barrier (m/s); omega_S analytic along the robot's motion at that final v (heading +x)."""
    rel = (-sel.body_xy[0], -sel.body_xy[1])
    d_s = length(rel) if g.speed_to_obstacle else length(sel.target)
    v_field = min(max(linear_speed(d_s, v_t, g.v_max, g.sigma), 0.0), g.v_max)
    v_obs = compensation(rel, sel.body_vel, sel.body_is_robot, g.compensation)
    cycle = Cycle(float(sel.s), sel.r_c, g.mu, g.normalized)
    theta_s, speed = cycle_setpoint(rel, cycle, v_field, v_obs)
    v = min(speed, g.v_max)
    if g.turn_before_go:
        v = turn_before_go(v, heading_error(theta_s, 0.0))
    v = min(v, barrier)
    rel_velocity = (v - sel.body_vel[0], 0.0 - sel.body_vel[1])
    return theta_s, v, cycle_setpoint_rate(rel, rel_velocity, cycle, v_field, v_obs)


@jit
def command(robot, sel, past, motion, fresh, barrier, g):
    """The set-point of the selected controller and the law of eqs. (20)-(23) for one robot: a
    `Command`. robot `Robot`, sel `Selection`, past `Past`, motion `Motion`; fresh (bool) the robot
    has just appeared or its world restarted; barrier (m/s) the speed barrier's limit; g `Gains`."""
    node_gap = length((robot.node[0] - past.node_xy[0], robot.node[1] - past.node_xy[1]))
    node_switch = robot.node_index != past.node_index or node_gap > g.node_jump
    v_t = 0.0 if sel.shadowed else robot.v_t  # the shadow point is at rest
    theta_s, v, omega_s, unreachable = attraction(sel, v_t, robot.theta_t, past, motion, barrier, g)
    if sel.avoiding:
        theta_s, v, omega_s = avoidance(sel, v_t, barrier, g)
    omega_s = min(max(omega_s, -g.omega_max), g.omega_max)
    # omega_S restarts from 0 [X] where the set-point is not the continuation of last period's: the robot
    # just appeared; controller, body, direction, phase, node or shadow changed.
    if (fresh or sel.switched or sel.s != past.s or sel.repulsive != past.repulsive or node_switch
            or sel.shadowed != past.shadowed):
        omega_s = 0.0
    tilde = heading_error(theta_s, 0.0)
    v, omega = saturate(v, turn_rate(omega_s, tilde, g.k1), g.omega_max, g.v_wheel_max, g.wheel_base)
    if not robot.has_node:
        v, omega = 0.0, 0.0
    return Command(robot.has_node, theta_s, tilde, omega_s, v, omega, unreachable)


@jit
def record(diag, w, i, sel, cmd):
    """Write slot (w, i) of the `Diagnostics` from this period's `Selection` and `Command`."""
    shown = sel.avoiding and cmd.has_node
    diag.mode[w, i] = (1 if sel.avoiding else 0) if cmd.has_node else -1
    diag.obstacle[w, i] = sel.body if shown else -1
    diag.obstacle_is_robot[w, i] = sel.body_is_robot and shown
    diag.obstacle_xy[w, i, 0] = sel.body_xy[0] if shown else np.nan
    diag.obstacle_xy[w, i, 1] = sel.body_xy[1] if shown else np.nan
    diag.direction[w, i] = sel.s if shown else 0
    diag.phase[w, i] = (2 if sel.repulsive else 1) if shown else 0
    diag.setpoint[w, i] = cmd.theta_tilde if cmd.has_node else np.nan  # theta~ = wrap(theta_S): heading 0
    diag.lyapunov[w, i] = lyapunov(cmd.theta_tilde) if cmd.has_node else 0.0
    diag.omega_s[w, i], diag.v[w, i], diag.omega[w, i] = cmd.omega_s, cmd.v, cmd.omega
    diag.shadowed[w, i], diag.held[w, i] = sel.shadowed and cmd.has_node, sel.held and cmd.has_node
    diag.unreachable[w, i] = cmd.unreachable and cmd.has_node and not shown


@jit
def unit_action(v, omega, limits):
    """Physical (v m/s, omega rad/s) to the unit action (a0, a1), the inverse of the env's scaling
    (`Limits`), clipped to [-1, 1] because the env rejects anything outside."""
    a0 = v / limits.v_max if limits.allow_reverse else 2.0 * v / limits.v_max - 1.0
    return min(max(a0, -1.0), 1.0), min(max(omega / limits.omega_max, -1.0), 1.0)


@jit
def act(obs, memory, g, col, limits, actions, diag):
    """The batched driver: one period for every robot of obs (B, N, D) float32 or float64.

    memory `Memory` (read and written); g `Gains`; col `Columns`; limits `Limits`; writes actions
    (B, N, 2) float32 unit actions and diag `Diagnostics`. A world whose progress column went back
    has restarted (vector envs reset worlds on their own): its robots start afresh, as do robots
    that have just appeared. Only this loop and the small functions it inlines (`forget`, `recall`,
    `remember`, `record`) touch the memory and diagnostics arrays; `select` and `command` work on
    one robot's values (arrays handed to a function that is not inlined cost reference counting)."""
    bodies = np.empty(col.k_o + col.k_r, BODY)
    for w in range(obs.shape[0]):
        progress = -np.inf
        for i in range(obs.shape[1]):
            progress = max(progress, _read(obs, w, i, col.progress))
        restarted = progress < memory.progress[w]
        memory.progress[w] = progress
        for i in range(obs.shape[1]):
            robot = observe(obs, w, i, col)
            observe_bodies(obs, w, i, col, bodies)
            fresh = robot.present and (restarted or not memory.present[w, i])
            if fresh:
                forget(memory, w, i)
            motion = ego_motion(robot.v, robot.omega, g.dt)
            past = recall(memory, w, i, motion, g.dt)
            barrier, blocker = barrier_speed(bodies, robot.radius, g.barrier, g.barrier_margin)  # before clustering
            # held still while it has far to go (the attraction speed only for the few held still)
            held = barrier < g.blocked_speed and g.blocked_speed < attraction_speed(length(robot.node), robot.v_t, g)
            blocker = blocker if held else -1
            sel = select(robot.node, robot.has_node, robot.radius, bodies, blocker, past, g)
            cmd = command(robot, sel, past, motion, fresh, barrier, g)
            remember(memory, w, i, robot, sel, cmd, past, g)
            record(diag, w, i, sel, cmd)
            actions[w, i, 0], actions[w, i, 1] = unit_action(cmd.v, cmd.omega, limits)
