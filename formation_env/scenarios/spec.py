"""Scenario dataclasses, validated once on construction (errors name the field and its value).
A `Scenario` is a family of episodes (start regions are uniform ranges); each `sample(rng)`
draws one concrete `Layout`. Lengths in m, angles in rad, times in s."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..sim.assignment import METHODS
from ..sim.structure import SHAPES, TRAJECTORIES, shape_nodes
from .layout import Layout

KHEPERA_RADIUS = 0.065  # m, Khepera III body (13 cm diameter)
NODE_SPEED_MARGIN = 0.8  # kappa: nodes must stay below kappa * v_max (paper_spec section 3)
PLACEMENT_TRIES = 1000


class ScenarioError(ValueError):
    """A scenario field has an invalid value; the message names the field path and value."""


def _require(ok, path, message, value):
    if not ok:
        raise ScenarioError(f"{path} {message}, got {value!r}")


def _as_range(value, path):
    """A scalar v becomes (v, v); a pair stays a (low, high) range."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (float(value), float(value))
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ScenarioError(f"{path} must be a number or a [low, high] pair, got {value!r}") from None
    _require(low <= high, path, "must have low <= high", value)
    return (low, high)


@dataclass(frozen=True)
class RobotSpec:
    """One robot slot: start (or join) pose x, y (m), heading (rad), each a number or a (low, high)
    range drawn uniformly; priority: Algorithm 1 rank (1 = highest; default: slot order);
    joins_at / leaves_at (s): when the robot appears and breaks down; radius (m)."""

    x: tuple[float, float] | float
    y: tuple[float, float] | float
    heading: tuple[float, float] | float = (-math.pi, math.pi)
    priority: int | None = None
    joins_at: float = 0.0
    leaves_at: float = math.inf
    radius: float = KHEPERA_RADIUS

    def __post_init__(self):
        for name in ("x", "y", "heading"):
            object.__setattr__(self, name, _as_range(getattr(self, name), name))

    @property
    def fixed(self):
        """True when the start position is a single point."""
        return self.x[0] == self.x[1] and self.y[0] == self.y[1]


@dataclass(frozen=True)
class ObstacleSpec:
    """A circular obstacle: centre (x, y) m at t = 0, radius m, constant velocity (vx, vy) m/s."""

    x: float
    y: float
    radius: float
    vx: float = 0.0
    vy: float = 0.0


@dataclass(frozen=True)
class FormationSpec:
    """A formation: a named shape scaled by `spacing` (m), or custom `nodes` as (D m, Phi rad)."""

    shape: str = "triangle"
    spacing: float = 0.25
    num_nodes: int | None = None
    nodes: tuple[tuple[float, float], ...] | None = None

    def node_arrays(self):
        """(D, Phi) arrays (K,) of this formation."""
        if self.nodes is not None:
            arr = np.asarray(self.nodes, dtype=float).reshape(-1, 2)
            return arr[:, 0].copy(), arr[:, 1].copy()
        return shape_nodes(self.shape, self.num_nodes or 0, self.spacing)


@dataclass(frozen=True)
class Reshape:
    """At `time` (s) the structure takes `formation`."""

    time: float
    formation: FormationSpec


@dataclass(frozen=True)
class TrajectorySpec:
    """Main-target motion: kind in TRAJECTORIES, speed v_T (m/s), turn_rate omega_T (rad/s) for
    arcs, waypoints ((x, y) m, ...) followed with |omega_T| <= max_turn_rate (rad/s)."""

    kind: str = "line"
    speed: float = 0.042
    turn_rate: float = 0.0
    waypoints: tuple[tuple[float, float], ...] = ()
    max_turn_rate: float = 0.1

    def fill(self, lay, start):
        """Write the main target's state at t = 0, (x, y, theta, v, omega) from the start pose
        (x, y, theta), and the waypoints (padded with the last one) into Layout `lay`."""
        lay.target[:] = (*start, 0.0 if self.kind == "stationary" else self.speed,
                         self.turn_rate if self.kind == "arc" else 0.0)
        lay.is_waypoints = self.kind == "waypoints"
        lay.max_turn_rate = self.max_turn_rate
        if lay.is_waypoints:
            wp = np.asarray(self.waypoints, float)
            lay.waypoints[:] = wp[-1]
            lay.waypoints[: len(wp)] = wp


@dataclass(frozen=True)
class StructureSpec:
    """The virtual structure: main target start pose (x m, y m, theta rad), trajectory, formation, reshapes."""

    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    trajectory: TrajectorySpec = field(default_factory=TrajectorySpec)
    formation: FormationSpec = field(default_factory=FormationSpec)
    reshapes: tuple[Reshape, ...] = ()

    def formations(self):
        """(time s, FormationSpec) pairs in time order, starting at t = 0."""
        return [(0.0, self.formation)] + sorted(((r.time, r.formation) for r in self.reshapes), key=lambda p: p[0])


@dataclass(frozen=True)
class RewardWeights:
    """Per-robot reward weights (docs/rewards.md): r = -distance * e - collision * events
    - contact * [touching] - turning * |omega| / omega_max + precision * exp(-e / precision_scale)
    - proximity * max(0, 1 - gap / proximity_margin) + approach * exp(-e / 0.1 m), then times dt
    if `per_second`. gap (m) is the robot's smallest surface gap to another robot, an obstacle or
    a wall; 0.1 m is the score's mean-error scale (docs/scoring.md). `SCORE_ALIGNED` is a preset."""

    distance: float = 1.0
    collision: float = 5.0
    contact: float = 0.5
    turning: float = 0.0
    precision: float = 0.0
    precision_scale: float = 0.02
    proximity: float = 0.0
    proximity_margin: float = 0.05
    per_second: bool = False
    approach: float = 0.0


# A reward aligned with the score (docs/rewards.md, "Score-aligned weights"): the two bonuses mirror
# the score's mean-error (0.1 m) and final-error (0.02 m) terms with equal weight, as the score
# averages them; one contact event (500 per robot with dt = 0.05 s) costs more than the bonuses and
# the proximity penalty can change a return by in any episode of up to 3333 steps (166 s at
# dt = 0.05 s), so no collision pays, as none does in the score. No distance term: the score has
# none, and it would make that bound depend on how far a robot can stray.
SCORE_ALIGNED = RewardWeights(distance=0.0, collision=10_000.0, contact=10.0, precision=1.0, precision_scale=0.02,
                              approach=1.0, proximity=1.0, proximity_margin=0.05, per_second=True)


@dataclass(frozen=True)
class LidarSpec:
    """A planar lidar on every robot (docs/sensing.md): `beams` rays over `fov` (rad, in
    (0, 2 pi]) centred on the heading, cast from the robot centre, each reading the distance (m)
    to the first circle or wall it meets, `range` (m) when nothing is nearer; `noise` (m): the
    standard deviation of the Gaussian error on each reading that meets something (0: exact)."""

    beams: int
    range: float
    fov: float = 2.0 * math.pi
    noise: float = 0.0


@dataclass(frozen=True)
class PoseNoiseSpec:
    """Gaussian localization error of every robot's belief of its own pose (docs/sensing.md):
    standard deviations `position` (m, each axis) and `heading` (rad), drawn anew each step."""

    position: float = 0.0
    heading: float = 0.0


@dataclass(frozen=True)
class ActuationNoiseSpec:
    """Gaussian error added to the commanded controls before physics (docs/sensing.md):
    standard deviations `v` (m/s) and `omega` (rad/s), drawn anew each step."""

    v: float = 0.0
    omega: float = 0.0


def _table_of(value, cls, path, shorthand=None):
    """`value` as a `cls` (a frozen dataclass of numbers): one already, a dict of its fields or,
    with `shorthand` (a field name), a number for that field alone; None stays None."""
    if value is None or isinstance(value, cls):
        return value
    if shorthand and isinstance(value, (int, float)) and not isinstance(value, bool):
        return cls(**{shorthand: float(value)})
    names = sorted(f.name for f in fields(cls))
    if not isinstance(value, dict):
        raise ScenarioError(f"{path} must be a table {{{', '.join(names)}}}" + (" or a number" if shorthand else "")
                            + f", got {value!r}")
    unknown = sorted(set(value) - set(names))
    _require(not unknown, path, f"has unknown field(s) {unknown}; valid: {names}", value)
    return cls(**value)


def _std(value, path, unit):
    """A standard deviation: a finite number >= 0 (ScenarioError naming `path` otherwise)."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and 0.0 <= value < math.inf
    _require(ok, path, f"must be a finite number >= 0 {unit}", value)


@dataclass(frozen=True, kw_only=True)
class ScenarioBase:
    """Fields every scenario shares: timing, robot limits, assignment, observation sizes."""

    name: str = "custom"
    description: str = ""
    dt: float = 0.05
    duration: float = 60.0
    max_cycles: int | None = None
    v_max: float = 0.15
    omega_max: float = 4.0
    allow_reverse: bool = False
    arena: tuple[float, float, float, float] | None = None
    assignment: str = "priority"
    hysteresis: float = 0.05
    observed_obstacles: int = 4
    observed_robots: int = 4
    sensing_range: float = math.inf
    lidar: LidarSpec | None = None
    observe_walls: bool = False
    pose_noise: PoseNoiseSpec | float | None = None
    observation_noise: float = 0.0
    actuation_noise: ActuationNoiseSpec | None = None
    observation_delay: int = 0
    comm_range: float = math.inf
    min_separation: float = 0.0
    structure_feedback: float = 0.0
    reward: RewardWeights = field(default_factory=RewardWeights)

    @property
    def cycles(self):
        """Steps until truncation: max_cycles, or duration / dt."""
        return self.max_cycles if self.max_cycles is not None else int(round(self.duration / self.dt))

    def _validate_common(self):
        p = "scenario"
        _require(self.dt > 0, f"{p}.dt", "must be > 0 s", self.dt)
        _require(self.duration > 0, f"{p}.duration", "must be > 0 s", self.duration)
        if self.max_cycles is not None:
            _require(isinstance(self.max_cycles, int) and self.max_cycles > 0, f"{p}.max_cycles", "must be a positive int", self.max_cycles)
        _require(self.v_max > 0, f"{p}.v_max", "must be > 0 m/s", self.v_max)
        _require(self.omega_max > 0, f"{p}.omega_max", "must be > 0 rad/s", self.omega_max)
        _require(self.assignment in METHODS, f"{p}.assignment", f"must be one of {METHODS}", self.assignment)
        _require(self.hysteresis >= 0, f"{p}.hysteresis", "must be >= 0 m", self.hysteresis)
        _require(self.structure_feedback >= 0, f"{p}.structure_feedback", "must be >= 0 (1/m)", self.structure_feedback)
        _require(self.observed_obstacles >= 0, f"{p}.observed_obstacles", "must be >= 0", self.observed_obstacles)
        _require(self.observed_robots >= 0, f"{p}.observed_robots", "must be >= 0", self.observed_robots)
        if self.arena is not None:
            _require(len(self.arena) == 4 and self.arena[0] < self.arena[1] and self.arena[2] < self.arena[3],
                     f"{p}.arena", "must be (x_min, x_max, y_min, y_max) with min < max", self.arena)
        self._validate_sensing()

    def _validate_sensing(self):
        p = "scenario"
        _require(self.sensing_range > 0, f"{p}.sensing_range", "must be > 0 m (or inf)", self.sensing_range)
        _require(not self.observe_walls or self.arena is not None, f"{p}.observe_walls", "needs an arena (walls to observe)",
                 self.observe_walls)
        if self.lidar is not None:
            lid, lp = self.lidar, f"{p}.lidar"
            _require(isinstance(lid, LidarSpec), lp, "must be a table {beams, range, fov}", lid)
            _require(isinstance(lid.beams, int) and not isinstance(lid.beams, bool) and lid.beams >= 1, f"{lp}.beams",
                     "must be an int >= 1", lid.beams)
            _require(0 < lid.range < math.inf, f"{lp}.range", "must be > 0 m and finite", lid.range)
            _require(0 < lid.fov <= 2.0 * math.pi, f"{lp}.fov", "must be in (0, 2 pi] rad", lid.fov)
            _std(lid.noise, f"{lp}.noise", "m")
        self._validate_uncertainty()

    def _validate_uncertainty(self):
        """Noise, delay and communication range (docs/sensing.md); a number or a dict given for
        pose_noise or actuation_noise (as overrides give them) becomes its table."""
        p = "scenario"
        pose = _table_of(self.pose_noise, PoseNoiseSpec, f"{p}.pose_noise", shorthand="position")
        act = _table_of(self.actuation_noise, ActuationNoiseSpec, f"{p}.actuation_noise")
        object.__setattr__(self, "pose_noise", pose)
        object.__setattr__(self, "actuation_noise", act)
        for table, name, units in ((pose, "pose_noise", {"position": "m", "heading": "rad"}),
                                   (act, "actuation_noise", {"v": "m/s", "omega": "rad/s"})):
            for key, unit in units.items():
                if table is not None:
                    _std(getattr(table, key), f"{p}.{name}.{key}", unit)
        _std(self.observation_noise, f"{p}.observation_noise", "m")
        delay = self.observation_delay
        _require(isinstance(delay, int) and not isinstance(delay, bool) and delay >= 0, f"{p}.observation_delay",
                 "must be an int >= 0 (steps)", delay)
        _require(self.comm_range > 0, f"{p}.comm_range", "must be > 0 m (or inf)", self.comm_range)

    def with_overrides(self, **overrides):
        """A copy with top-level fields replaced; an unknown key lists the valid ones."""
        valid = sorted(f.name for f in fields(self))
        unknown = sorted(set(overrides) - set(valid))
        if unknown:
            raise ScenarioError(f"unknown scenario field(s) {unknown} for {type(self).__name__} {self.name!r}; valid: {valid}")
        return replace(self, **overrides)


@dataclass(frozen=True, kw_only=True)
class Scenario(ScenarioBase):
    """An explicit scenario: robots, obstacles and a structure (see docs/scenarios.md)."""

    robots: tuple[RobotSpec, ...]
    obstacles: tuple[ObstacleSpec, ...] = ()
    structure: StructureSpec = field(default_factory=StructureSpec)

    def __post_init__(self):
        object.__setattr__(self, "robots", tuple(self.robots))
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        self._validate_common()
        self._validate_robots()
        self._validate_structure()

    def _validate_robots(self):
        _require(len(self.robots) > 0, "scenario.robots", "must list at least one robot", self.robots)
        for i, o in enumerate(self.obstacles):
            p = f"scenario.obstacles[{i}]"
            _require(o.radius > 0, f"{p}.radius", "must be > 0 m", o.radius)
            for name in ("x", "y", "vx", "vy"):
                _require(math.isfinite(getattr(o, name)), f"{p}.{name}", "must be finite", getattr(o, name))
        prios = []
        for i, r in enumerate(self.robots):
            p = f"scenario.robots[{i}]"
            _require(r.radius > 0, f"{p}.radius", "must be > 0 m", r.radius)
            _require(r.joins_at >= 0, f"{p}.joins_at", "must be >= 0 s", r.joins_at)
            _require(r.leaves_at > r.joins_at, f"{p}.leaves_at", f"must be after joins_at = {r.joins_at} s", r.leaves_at)
            prios.append(i + 1 if r.priority is None else r.priority)
            if r.fixed:
                for k, o in enumerate(self.obstacles):
                    ox, oy = o.x + o.vx * r.joins_at, o.y + o.vy * r.joins_at
                    gap = math.hypot(r.x[0] - ox, r.y[0] - oy) - r.radius - o.radius
                    _require(gap >= 0, f"{p}", f"starts inside scenario.obstacles[{k}] (overlap {-gap:.4f} m)", (r.x[0], r.y[0]))
                for j, q in enumerate(self.robots[:i]):
                    if q.fixed and q.joins_at == r.joins_at == 0.0:
                        gap = math.hypot(r.x[0] - q.x[0], r.y[0] - q.y[0]) - r.radius - q.radius
                        _require(gap >= 0, f"{p}", f"overlaps scenario.robots[{j}] at the start (overlap {-gap:.4f} m)", (r.x[0], r.y[0]))
        _require(len(set(prios)) == len(prios), "scenario.robots[*].priority", "must be distinct", prios)

    def _validate_structure(self):
        s, t, p = self.structure, self.structure.trajectory, "scenario.structure.trajectory"
        _require(t.kind in TRAJECTORIES, f"{p}.kind", f"must be one of {TRAJECTORIES}", t.kind)
        _require(t.speed >= 0, f"{p}.speed", "must be >= 0 m/s", t.speed)
        if t.kind == "waypoints":
            _require(len(t.waypoints) > 0, f"{p}.waypoints", "must list at least one (x, y) point", t.waypoints)
            _require(t.max_turn_rate > 0, f"{p}.max_turn_rate", "must be > 0 rad/s", t.max_turn_rate)
        r_max = max(r.radius for r in self.robots)
        d_max = 0.0
        for i, (time, f) in enumerate(s.formations()):
            fp = "scenario.structure.formation" if i == 0 else f"scenario.structure.reshapes[{i - 1}]"
            if i:
                _require(time >= 0, f"{fp}.time", "must be >= 0 s", time)
            if f.nodes is None:
                _require(f.shape in SHAPES, f"{fp}.shape", f"must be one of {SHAPES} (or give custom nodes)", f.shape)
                _require(f.spacing > 0, f"{fp}.spacing", "must be > 0 m", f.spacing)
                if f.shape in ("line", "column", "wedge", "polygon", "circle", "grid"):
                    _require(f.num_nodes is not None and f.num_nodes >= 1, f"{fp}.num_nodes", f"must be >= 1 for shape {f.shape!r}", f.num_nodes)
            d, phi = f.node_arrays()
            _require(len(d) > 0, f"{fp}.nodes", "must hold at least one node", f.nodes)
            xy = np.stack([d * np.cos(phi), d * np.sin(phi)], -1)
            gaps = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)) + np.eye(len(d)) * 1e9
            _require(gaps.min() >= 2 * r_max, f"{fp}", f"has nodes {gaps.min():.4f} m apart, closer than two robot radii ({2 * r_max} m)", f.nodes or f.shape)
            d_max = max(d_max, float(d.max()))
        turn = {"arc": abs(t.turn_rate), "waypoints": t.max_turn_rate}.get(t.kind, 0.0)
        node_speed = (0.0 if t.kind == "stationary" else t.speed) + turn * d_max
        _require(node_speed <= NODE_SPEED_MARGIN * self.v_max, p,
                 f"makes a node move at {node_speed:.4f} m/s, above {NODE_SPEED_MARGIN} v_max = {NODE_SPEED_MARGIN * self.v_max:.4f} m/s (robots could never catch it)",
                 (t.kind, t.speed, turn))

    @property
    def num_robots(self):
        """Robot slots N (every robot the scenario can ever have)."""
        return len(self.robots)

    def dims(self):
        """Array sizes (N robots, M obstacles, K nodes, F formations, W waypoints)."""
        forms = self.structure.formations()
        k = max(len(f.node_arrays()[0]) for _, f in forms)
        w = max(1, len(self.structure.trajectory.waypoints))
        return len(self.robots), len(self.obstacles), k, len(forms), w

    def sample(self, rng, dims=None):
        """Draw one concrete `Layout` with `rng` (numpy Generator), padded to `dims`."""
        lay = Layout.empty(*(dims or self.dims()))
        for j, o in enumerate(self.obstacles):
            lay.obstacle_pos[j] = (o.x, o.y)
            lay.obstacle_vel[j] = (o.vx, o.vy)
            lay.obstacle_radius[j] = o.radius
            lay.obstacle_mask[j] = True
        m, at_start = len(self.obstacles), []  # slots of the robots placed at t = 0
        for i, r in enumerate(self.robots):
            # clear of the obstacles where they are when it joins, and at t = 0 of the robots there
            others = at_start if r.joins_at == 0.0 else []
            lay.robot_pose[i] = place_robot(rng, i, r.x, r.y, r.heading, r.radius,
                                            lay.obstacle_pos[:m] + lay.obstacle_vel[:m] * r.joins_at,
                                            lay.obstacle_radius[:m], lay.robot_pose[others, :2],
                                            lay.robot_radius[others], self.min_separation, self.arena)
            lay.robot_radius[i] = r.radius
            lay.join_time[i] = r.joins_at
            lay.leave_time[i] = r.leaves_at
            lay.priority[i] = i + 1 if r.priority is None else r.priority
            if r.joins_at == 0.0:
                at_start.append(i)
        s = self.structure
        s.trajectory.fill(lay, s.start)
        for j, (time, form) in enumerate(s.formations()):
            d, phi = form.node_arrays()
            lay.formation_time[j] = time
            lay.formation_distance[j, : len(d)] = d
            lay.formation_angle[j, : len(d)] = phi
            lay.formation_mask[j, : len(d)] = True
        lay.arena[:] = self.arena if self.arena is not None else (-np.inf, np.inf, -np.inf, np.inf)
        return lay


def place_robot(rng, index, x, y, heading, radius, obstacle_xy, obstacle_r, placed_xy, placed_r,
                min_separation, arena):
    """A start pose (x m, y m, theta rad) drawn from the (low, high) ranges x, y, heading until the
    robot (radius m) is clear of the obstacles (centres (M, 2), radii (M,)), at least
    max(r_i + r_j, min_separation) from the robots placed (placed_xy (P, 2), placed_r (P,)) and
    inside the arena (or None); ScenarioError naming robots[index] after PLACEMENT_TRIES draws."""
    for _ in range(PLACEMENT_TRIES):
        px, py, theta = rng.uniform(*x), rng.uniform(*y), rng.uniform(*heading)
        if (np.hypot(px - obstacle_xy[:, 0], py - obstacle_xy[:, 1]) < radius + obstacle_r).any():
            continue
        if (np.hypot(px - placed_xy[:, 0], py - placed_xy[:, 1]) < np.maximum(radius + placed_r, min_separation)).any():
            continue
        if arena is not None and not (arena[0] + radius <= px <= arena[1] - radius
                                      and arena[2] + radius <= py <= arena[3] - radius):
            continue
        return (px, py, theta)
    raise ScenarioError(f"scenario.robots[{index}] cannot be placed in x={x}, y={y} clear of obstacles, walls and "
                        f"the other robots (min_separation {min_separation} m) after {PLACEMENT_TRIES} draws")
