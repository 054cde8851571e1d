"""Observation layout: one flat float32 vector per robot, every field in the robot's own frame.

The robot frame has its origin at the robot centre and its x axis along the robot heading.
`ObservationLayout.fields()` is the single source of the table in docs/observations.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .jit import inline, jit
from .grid import every, every_within, gather, nearest, one_cell, reach_of, refresh
from .uncertainty import NOISE_HEAD, believed, jitter, range_noise
from .world import nearest_wall, neighbour_scratch, neighbours

# (name, unit, description) of the fixed head of the vector.
HEAD = (
    ("speed", "m/s", "own linear speed v commanded last step"),
    ("turn_rate", "rad/s", "own turn rate omega commanded last step"),
    ("radius", "m", "own body radius"),
    ("progress", "1", "episode time / (max_cycles * dt), in [0, 1]"),
    ("has_node", "1", "1 if a node is assigned, else 0 (then the node fields are 0)"),
    ("node_index", "1", "index of the assigned node, -1 if none"),
    ("node_x", "m", "assigned node position, robot frame"),
    ("node_y", "m", "assigned node position, robot frame"),
    ("node_cos", "1", "cos of node heading minus own heading"),
    ("node_sin", "1", "sin of node heading minus own heading"),
    ("node_vx", "m/s", "assigned node velocity (world velocity rotated into the robot frame)"),
    ("node_vy", "m/s", "assigned node velocity, robot frame"),
)
# Per-neighbour block, repeated for the K nearest obstacles then the K nearest robots.
NEIGHBOUR = (
    ("mask", "1", "1 if this slot holds a body, 0 for padding (then all its fields are 0)"),
    ("x", "m", "centre position, robot frame"),
    ("y", "m", "centre position, robot frame"),
    ("radius", "m", "body radius"),
    ("vx", "m/s", "velocity (world velocity rotated into the robot frame)"),
    ("vy", "m/s", "velocity, robot frame"),
)
# (low, high) of every HEAD and NEIGHBOUR field: a number, or the scenario limit that sets it
# (`LIMITS`, "-" for its negative); inf only where the world sets none: positions (no edge
# unless an arena is set, and nodes may leave it) and radii (any positive size).
HEAD_BOUNDS = {
    "speed": ("-v_max", "v_max"), "turn_rate": ("-omega_max", "omega_max"), "radius": (0.0, np.inf),
    "progress": (0.0, 1.0), "has_node": (0.0, 1.0), "node_index": (-1.0, "K-1"),
    "node_x": (-np.inf, np.inf), "node_y": (-np.inf, np.inf), "node_cos": (-1.0, 1.0), "node_sin": (-1.0, 1.0),
    # nodes move at <= NODE_SPEED_MARGIN * v_max, checked when a scenario is built
    "node_vx": ("-v_max", "v_max"), "node_vy": ("-v_max", "v_max"),
}
NEIGHBOUR_BOUNDS = {
    "mask": (0.0, 1.0), "x": (-np.inf, np.inf), "y": (-np.inf, np.inf), "radius": (0.0, np.inf),
    "vx": ("-v_body", "v_body"), "vy": ("-v_body", "v_body"),
}
# Sensing fields after the robot blocks (docs/sensing.md), only with their scenario option set,
# so the vector of a scenario without them is what it was before they existed.
LIDAR = ("lidar", "m", "range reading of beam k: distance from the robot centre to the first circle or wall along it, "
         "lidar.range if none is nearer")
WALL = (
    ("wall_distance", "m", "surface gap to the nearest arena wall, floored at 0"),
    ("wall_cos", "1", "direction to the nearest wall (perpendicular to it), robot frame: cos"),
    ("wall_sin", "1", "direction to the nearest wall, robot frame: sin"),
)
SENSING_BOUNDS = {"lidar": (0.0, "lidar_range"), "wall_distance": (0.0, "half_arena"), "wall_cos": (-1.0, 1.0),
                  "wall_sin": (-1.0, 1.0)}
LIMITS = {
    "v_max": "the scenario's v_max (m/s)",
    "omega_max": "the scenario's omega_max (rad/s)",
    "K-1": "the last node index (K node slots)",
    "v_body": "max(v_max, the fastest obstacle's speed) (m/s)",
    "lidar_range": "the scenario's lidar.range (m)",
    "half_arena": "half the arena's shorter side (m)",
}


@dataclass(frozen=True)
class ObservationLayout:
    """Sizes of the per-robot observation: the head, then `obstacles` nearest obstacles and
    `robots` nearest other robots, each nearest-first by surface gap, those with a surface gap
    above `sensing_range` (m) left empty; then `beams` lidar readings (range `lidar_range` m over
    `lidar_fov` rad) and, if `walls`, the nearest wall (docs/sensing.md)."""

    obstacles: int
    robots: int
    sensing_range: float = math.inf
    beams: int = 0
    lidar_range: float = math.inf
    lidar_fov: float = 2.0 * math.pi
    walls: bool = False

    @classmethod
    def of(cls, scenario):
        """The layout of a scenario's observation options."""
        lidar = scenario.lidar
        extra = {} if lidar is None else {"beams": lidar.beams, "lidar_range": lidar.range, "lidar_fov": lidar.fov}
        return cls(scenario.observed_obstacles, scenario.observed_robots, scenario.sensing_range,
                   walls=scenario.observe_walls, **extra)

    @property
    def size(self):
        """Length of one robot's observation vector."""
        return self.wall_slice.stop

    @property
    def obstacle_slice(self):
        """Slice of the obstacle blocks; reshape to (obstacles, 6)."""
        start = len(HEAD)
        return slice(start, start + len(NEIGHBOUR) * self.obstacles)

    @property
    def robot_slice(self):
        """Slice of the robot blocks; reshape to (robots, 6)."""
        start = self.obstacle_slice.stop
        return slice(start, start + len(NEIGHBOUR) * self.robots)

    @property
    def lidar_slice(self):
        """Slice of the `beams` lidar readings (m), beam 0 first (empty without a lidar)."""
        start = self.robot_slice.stop
        return slice(start, start + self.beams)

    @property
    def wall_slice(self):
        """Slice of the WALL fields (empty unless `walls`)."""
        start = self.lidar_slice.stop
        return slice(start, start + len(WALL) * self.walls)

    def beam_angles(self):
        """(beams,) float64 rad: each beam's direction relative to the heading. A full circle
        (fov = 2 pi): 2 pi k / beams; else fov (k / (beams - 1) - 1/2), from -fov/2 to +fov/2
        inclusive (one beam: straight ahead)."""
        k = np.arange(self.beams, dtype=float)
        if self.lidar_fov >= 2.0 * math.pi:
            return 2.0 * math.pi * k / self.beams
        return self.lidar_fov * (k / (self.beams - 1) - 0.5) if self.beams > 1 else np.zeros(self.beams)

    def fields(self):
        """[(index, name, unit, description)] for every entry of the vector."""
        rows = [(name, unit, desc) for name, unit, desc in HEAD]
        for kind, count in (("obstacle", self.obstacles), ("robot", self.robots)):
            for k in range(count):
                rows += [(f"{kind}{k}_{name}", unit, desc) for name, unit, desc in NEIGHBOUR]
        rows += [(f"{LIDAR[0]}{k}", *LIDAR[1:]) for k in range(self.beams)] + list(WALL) * self.walls
        return [(i, *row) for i, row in enumerate(rows)]

    def field_bounds(self):
        """[(low, high)] for every entry of the vector: numbers or `LIMITS` names."""
        return ([HEAD_BOUNDS[name] for name, _, _ in HEAD]
                + [NEIGHBOUR_BOUNDS[name] for name, _, _ in NEIGHBOUR] * (self.obstacles + self.robots)
                + [SENSING_BOUNDS["lidar"]] * self.beams + [SENSING_BOUNDS[name] for name, _, _ in WALL] * self.walls)

    def index(self, name):
        """Position of the head field `name` in the vector."""
        return [n for n, _, _ in HEAD].index(name)

    def slots(self):
        """The `Slots` the observation kernel takes."""
        a = self.beam_angles()
        return Slots(self.obstacles, self.obstacle_slice.start, self.robots, self.robot_slice.start,
                     float(self.sensing_range), self.lidar_slice.start, float(self.lidar_range),
                     np.stack([np.cos(a), np.sin(a)]), self.walls, self.wall_slice.start)


class Slots(NamedTuple):
    """Neighbour slots of each kind (0: that kind is not observed) and where their blocks
    start in the vector; reach (m): the sensing range; where the lidar readings start, their
    range (m) and beam (2, beams) the cos and sin of each beam's angle to the heading; walls
    (the wall fields are observed) and where they start."""

    obstacles: int
    obstacle_start: int
    robots: int
    robot_start: int
    reach: float
    lidar_start: int
    lidar_range: float
    beam: np.ndarray
    walls: bool
    wall_start: int


@inline
def _rank(gap, body, t, count):
    """Place of candidate t among the count candidates of gaps gap and body indices body,
    nearest first, ties to the lower body index (a stable sort's order over all bodies).
    Counted rather than sorted: no data-dependent branch."""
    g, j, rank = gap[t], body[t], 0
    for l in range(count):
        rank += (gap[l] < g) | ((gap[l] == g) & (body[l] < j))
    return rank


@jit
def _block(row, at, valid, x, y, radius, vx, vy, c, s):
    """One neighbour's 6 fields at row[at:]: mask, then body - robot offset (x, y) m, radius m
    and velocity (vx, vy) m/s rotated into the frame of heading (c, s); zeros if not valid."""
    keep = 1.0 if valid else 0.0
    at = np.uint64(at)  # unsigned: no negative-index fix-up on each store
    row[at] = keep
    row[at + np.uint64(1)] = (x * c + y * s) * keep
    row[at + np.uint64(2)] = (y * c - x * s) * keep
    row[at + np.uint64(3)] = radius * keep
    row[at + np.uint64(4)] = (vx * c + vy * s) * keep
    row[at + np.uint64(5)] = (vy * c - vx * s) * keep


@jit
def _head(row, w, nodes, node, progress, b, i, me):
    """The head fields of robot i of world b into row, seen from the pose me (x m, y m, cos,
    sin) it believes it has; node: its node index or -1."""
    keep = 1.0 if node >= 0 else 0.0
    k, c, s = max(node, 0), me[2], me[3]  # node 0 stands in, then zeroed
    dx, dy = nodes.pos[b, k, 0] - me[0], nodes.pos[b, k, 1] - me[1]
    ux, uy, vx, vy = nodes.dir[b, k, 0], nodes.dir[b, k, 1], nodes.vel[b, k, 0], nodes.vel[b, k, 1]
    row[0], row[1], row[2], row[3] = w.velocity[b, i, 0], w.velocity[b, i, 1], w.radius[b, i], progress
    row[4], row[5] = keep, node
    row[6], row[7] = (dx * c + dy * s) * keep, (dy * c - dx * s) * keep
    row[8], row[9] = (ux * c + uy * s) * keep, (uy * c - ux * s) * keep  # node heading - own heading
    row[10], row[11] = (vx * c + vy * s) * keep, (vy * c - vx * s) * keep


@jit
def _obstacles(row, w, slots, found, gap, count, b, i, me, u):
    """The slots.obstacles nearest obstacles of robot i of world b, by surface gap, into row,
    seen from its believed pose me with observation noise (`Uncertainty` u); those beyond
    slots.reach m are left out (padding). found, gap: the count candidates of `grid.nearest`
    (obstacle indices, gaps m)."""
    for t in range(count):  # each body straight into its slot, if it has one
        slot = _rank(gap, found, t, count)
        if slot < slots.obstacles:
            j = found[t]
            ex, ey = jitter(u, b, i, NOISE_HEAD + 2 * slot)
            _block(row, slots.obstacle_start + 6 * slot, True, w.obstacle_pos[b, j, 0] - me[0] + ex,
                   w.obstacle_pos[b, j, 1] - me[1] + ey, w.obstacle_radius[b, j], w.obstacle_vel[b, j, 0],
                   w.obstacle_vel[b, j, 1], me[2], me[3])
    for at in range(slots.obstacle_start + 6 * min(count, slots.obstacles), slots.obstacle_start + 6 * slots.obstacles):
        row[at] = 0.0  # padding


@jit
def _robots(row, w, slots, found, gap, count, trig, b, i, me, u):
    """The slots.robots nearest other active robots of robot i of world b within slots.reach m
    into row (padding past them): their position and velocity, or those i last heard if it does
    not hear them now (`Uncertainty` u), seen from its believed pose me with observation noise;
    trig (2, N): cos and sin of every robot's heading; found, gap: the count candidates of
    `grid.nearest` (robot indices, gaps m)."""
    for t in range(count):
        slot = _rank(gap, found, t, count)
        if slot < slots.robots:
            j = found[t]
            if u.heard.shape[1] and not u.heard[b, i, j]:
                px, py, vx, vy = u.state[b, i, j, 0], u.state[b, i, j, 1], u.state[b, i, j, 2], u.state[b, i, j, 3]
            else:
                v = w.velocity[b, j, 0]
                px, py, vx, vy = w.pose[b, j, 0], w.pose[b, j, 1], v * trig[0, j], v * trig[1, j]
            ex, ey = jitter(u, b, i, NOISE_HEAD + 2 * (slots.obstacles + slot))
            _block(row, slots.robot_start + 6 * slot, True, px - me[0] + ex, py - me[1] + ey,
                   w.radius[b, j], vx, vy, me[2], me[3])
    for at in range(slots.robot_start + 6 * min(count, slots.robots), slots.robot_start + 6 * slots.robots):
        row[at] = 0.0  # padding


@jit
def _ray_circle(x, y, ux, uy, cx, cy, r):
    """Distance (m) from (x, y) along the unit direction (ux, uy) to the circle of centre
    (cx, cy) and radius r: 0 from inside it, inf if the ray misses it (a tangent ray hits)."""
    fx, fy = cx - x, cy - y
    f2, r2 = fx * fx + fy * fy, r * r
    if f2 <= r2:
        return 0.0
    along, across = fx * ux + fy * uy, fx * uy - fy * ux
    if along <= 0.0 or across * across > r2:
        return np.inf
    # the nearer root of t^2 - 2 along t + f2 - r2, in the form that does not cancel
    return (f2 - r2) / (along + math.sqrt(r2 - across * across))


@jit
def _ray_box(x, y, ux, uy, arena):
    """Distance (m) from (x, y) inside arena (x_min, x_max, y_min, y_max) along the unit
    direction (ux, uy) to its boundary: the first side the ray crosses."""
    t = np.inf
    if ux != 0.0:
        t = ((arena[1] if ux > 0.0 else arena[0]) - x) / ux
    if uy != 0.0:
        t = min(t, ((arena[3] if uy > 0.0 else arena[2]) - y) / uy)
    return max(t, 0.0)


@jit
def _lidar(row, w, slots, found, no, nr, b, i, c, s, u):
    """The lidar readings (m) of robot i of world b, heading (c, s), into row: per beam of
    slots.beam the distance from its centre to the nearest obstacle, other active robot or
    wall along it, at most slots.lidar_range, with its range noise (`range_noise`). The
    lidar is on the robot: its true pose, not the believed one. found: the candidates of
    `grid.gather`, no obstacles then nr robots."""
    first = NOISE_HEAD + 2 * (slots.obstacles + slots.robots)
    x, y = w.pose[b, i, 0], w.pose[b, i, 1]
    for k in range(slots.beam.shape[1]):
        ux, uy = c * slots.beam[0, k] - s * slots.beam[1, k], s * slots.beam[0, k] + c * slots.beam[1, k]
        t = _ray_box(x, y, ux, uy, w.arena[b]) if w.walls else np.inf
        for q in range(no):
            j = found[q]
            t = min(t, _ray_circle(x, y, ux, uy, w.obstacle_pos[b, j, 0], w.obstacle_pos[b, j, 1],
                                   w.obstacle_radius[b, j]))
        for q in range(no, no + nr):
            j = found[q]
            if j != i:
                t = min(t, _ray_circle(x, y, ux, uy, w.pose[b, j, 0], w.pose[b, j, 1], w.radius[b, j]))
        row[slots.lidar_start + k] = range_noise(u, b, i, first + k, min(t, slots.lidar_range), slots.lidar_range)


@jit
def _walls(row, w, slots, b, i, me):
    """The WALL fields of robot i of world b into row: the surface gap (m) to the nearest wall,
    floored at 0, and the direction to it, from the pose me (x m, y m, cos, sin) it believes it
    has (the arena is a map it knows)."""
    gap, nx, ny = nearest_wall(w, b, i, me[0], me[1])
    at, c, s = slots.wall_start, me[2], me[3]
    row[at], row[at + 1], row[at + 2] = max(gap, 0.0), nx * c + ny * s, ny * c - nx * s


@jit
def observe_worlds(out, w, nodes, assigned, progress, slots, observed, first, stop, grid, u):
    """Observations of worlds first..stop-1 into out (B, N, size) float32 (any contents): per
    robot the head, its nearest obstacles and robots (`Slots`), then its lidar readings and
    nearest wall if the slots have them, all in its own frame (as it believes it is, with the
    noise and last heard values of `Uncertainty` u); zero
    rows where observed (B, N) is False. w: `WorldState`; nodes: `Nodes`; assigned (B, N) node
    or -1; progress (B,) in [0, 1]; grid: the neighbour `grid.Grid` (`World.kernel_grid`). Values are
    computed in float64, rounded once into out."""
    n, m = w.active.shape[1], w.obstacle_radius.shape[1]
    ko, kr = min(slots.obstacles, m), (min(slots.robots, n) if n > 1 else 0)
    # per robot: cos, sin of its heading, then with pose noise the pose it believes it has (x, y, cos, sin)
    posed = u.noise.shape[2] > 0 and (u.sigma[2] > 0.0 or u.sigma[3] > 0.0)
    scratch, frames = neighbour_scratch(w), np.empty((stop - first, 6 if posed else 2, n))
    found, gap, best = scratch  # unpacked once: a tuple of arrays handed on costs reference counts
    robots, obstacles = neighbours(w, grid)
    for b in range(first, stop):  # the libm calls in a loop of their own: in the main loop they make it spill
        f = frames[b - first]
        for i in range(n):
            f[0, i], f[1, i] = math.cos(w.pose[b, i, 2]), math.sin(w.pose[b, i, 2])
            if posed:
                f[2, i], f[3, i], theta = believed(w, u, b, i)
                f[4, i], f[5, i] = math.cos(theta), math.sin(theta)
    refresh(robots, first, stop)
    refresh(obstacles, first, stop)
    for b in range(first, stop):
        trig = frames[b - first]
        for i in range(n):
            row = out[b, i]
            if not observed[b, i]:
                row[:] = 0.0
                continue
            if ko < slots.obstacles:  # padding past the bodies there are
                row[slots.obstacle_start + 6 * ko: slots.obstacle_start + 6 * slots.obstacles] = 0.0
            if kr < slots.robots:
                row[slots.robot_start + 6 * kr: slots.robot_start + 6 * slots.robots] = 0.0
            me = (trig[2, i], trig[3, i], trig[4, i], trig[5, i]) if posed else (w.pose[b, i, 0], w.pose[b, i, 1],
                                                                                 trig[0, i], trig[1, i])
            _head(row, w, nodes, assigned[b, i], progress[b], b, i, me)
            x, y, r = w.pose[b, i, 0], w.pose[b, i, 1], w.radius[b, i]
            if ko:
                near = every_within(obstacles, b, x, y, r, -1, slots.reach, found, gap) if one_cell(
                    obstacles, b) else nearest(obstacles, b, x, y, r, -1, slots.obstacles, slots.reach, found, gap, best)
                _obstacles(row, w, slots, found, gap, near, b, i, me, u)
            if kr:
                near = every_within(robots, b, x, y, r, i, slots.reach, found, gap) if one_cell(robots, b) else nearest(
                    robots, b, x, y, r, i, slots.robots, slots.reach, found, gap, best)
                _robots(row, w, slots, found, gap, near, trig, b, i, me, u)
            if slots.beam.shape[1]:
                reach = slots.lidar_range + reach_of(obstacles, b)
                no = every(obstacles, b, found) if one_cell(obstacles, b) else gather(obstacles, b, x, y, reach, found)
                rest, reach = found[no:], slots.lidar_range + reach_of(robots, b)
                nr = every(robots, b, rest) if one_cell(robots, b) else gather(robots, b, x, y, reach, rest)
                _lidar(row, w, slots, found, no, nr, b, i, trig[0, i], trig[1, i], u)
            if slots.walls:
                _walls(row, w, slots, b, i, me)


def observation_bounds(layout, scenario):
    """(low, high), float32 (layout.size,), of a robot's observation in `scenario`: the
    `field_bounds` with the scenario's limits put in."""
    # explicit scenarios list their obstacles; the random scenario's stand still
    fastest = max((math.hypot(o.vx, o.vy) for o in getattr(scenario, "obstacles", ())), default=0.0)
    arena = scenario.arena or (-np.inf, np.inf, -np.inf, np.inf)
    limits = {"v_max": scenario.v_max, "omega_max": scenario.omega_max, "K-1": scenario.dims()[2] - 1,
              "v_body": max(scenario.v_max, fastest), "lidar_range": layout.lidar_range,
              "half_arena": 0.5 * min(arena[1] - arena[0], arena[3] - arena[2])}

    def value(bound):
        if not isinstance(bound, str):
            return bound
        return -limits[bound[1:]] if bound.startswith("-") else limits[bound]

    rows = layout.field_bounds()
    return tuple(np.array([value(row[k]) for row in rows], np.float32) for k in (0, 1))


def state_vector(sim, pad=None):
    """Global state (B, S) float32 for centralized critics, world frame: per robot slot
    (present, x, y, cos theta, sin theta, v, omega), per node (exists, x, y, vx, vy), main target
    (x, y, cos theta, sin theta, v, omega), per obstacle (exists, x, y, radius, vx, vy), progress.
    `pad` (N, M, K) >= the scenario's: zero slots appended to each block, so that worlds of several
    scenarios share one layout (S = `state_size(pad)`)."""
    wd = sim.world
    b = wd.active.shape[0]
    th = wd.pose[..., 2]
    robots = np.stack([sim.present, wd.pose[..., 0], wd.pose[..., 1], np.cos(th), np.sin(th),
                       wd.velocity[..., 0], wd.velocity[..., 1]], -1) * sim.present[..., None]
    nodes = np.concatenate([sim.node_mask[..., None], sim.node_pos, sim.node_vel], -1) * sim.node_mask[..., None]
    t = sim.target
    target = np.stack([t[:, 0], t[:, 1], np.cos(t[:, 2]), np.sin(t[:, 2]), t[:, 3], t[:, 4]], -1)
    obst = np.concatenate([wd.obstacle_mask[..., None], wd.obstacle_pos, wd.obstacle_radius[..., None],
                           wd.obstacle_vel], -1) * wd.obstacle_mask[..., None]
    if pad is not None:
        n, m, k = pad
        robots, obst, nodes = (np.pad(x, ((0, 0), (0, size - x.shape[1]), (0, 0)))
                               for x, size in ((robots, n), (obst, m), (nodes, k)))
    progress = np.minimum(sim.step_count / sim.max_cycles, 1.0)[:, None]
    parts = [robots.reshape(b, -1), nodes.reshape(b, -1), target, obst.reshape(b, -1), progress]
    return np.concatenate(parts, -1).astype(np.float32)


def state_size(dims):
    """Length of `state_vector` for scenario dims (N, M, K, F, W)."""
    n, m, k = dims[:3]
    return 7 * n + 5 * k + 6 + 6 * m + 1
