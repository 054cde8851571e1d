"""The `random` scenario: every episode a new layout, every draw from the env's generator."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..sim.structure import TRAJECTORIES, advance_target
from .layout import Layout
from .spec import (KHEPERA_RADIUS, FormationSpec, RobotSpec, Scenario, ScenarioBase, ScenarioError, StructureSpec,
                   TrajectorySpec, _require, place_robot)

LAYOUT_TRIES = 200
_FIXED_SIZE = {"triangle": 3, "diamond": 4, "square": 4}
START_X, START_Y = (-1.0, -0.1), (-0.7, 0.7)  # m: where robots start, behind the structure
# The fixed start box above placed at most 29 robots 0.2 m apart (every one of 10 seeds; 30: half of
# them, after ~100 redraws): up to N d^2 = 1.18 m^2 (d = the least centre distance) it stays as it
# was, so those layouts stay seed for seed; beyond, it keeps its right edge and aspect and grows to
# START_AREA d^2 per robot, a density at which placing takes a few draws per robot at any N.
START_CAPACITY = 1.18  # m^2
START_AREA = 2.5  # d^2 per robot
ANY_KINDS = ("line", "arc", "waypoints")  # what trajectory = "any" draws from


@dataclass(frozen=True, kw_only=True)
class RandomScenario(ScenarioBase):
    """Procedural scenario: `num_robots` robots behind a structure of `shape`, `num_obstacles`
    obstacles within `corridor` (m) of the main target's path, at least `min_gap` (m) apart so
    robots can pass, and `final_clearance` (m) clear of the formation's nodes over the episode's
    last 10 % (the window of the final error; fields: docs/scenarios.md). Impossible layouts are redrawn; after
    LAYOUT_TRIES failures the error says why."""

    name: str = "random"
    num_robots: int = 4
    num_obstacles: int = 4
    shape: str = "polygon"
    spacing: float = 0.25
    trajectory: str = "line"
    speed: float = 0.042
    turn_rate: float = 0.05
    obstacle_radius: tuple[float, float] = (0.04, 0.1)
    corridor: float = 0.5
    min_gap: float = 0.2
    final_clearance: float = 0.0
    robot_radius: float = KHEPERA_RADIUS
    min_separation: float = 0.2

    def __post_init__(self):
        self._validate_common()
        p = "scenario"
        _require(isinstance(self.num_robots, int) and self.num_robots >= 1, f"{p}.num_robots", "must be an int >= 1", self.num_robots)
        _require(isinstance(self.num_obstacles, int) and self.num_obstacles >= 0, f"{p}.num_obstacles", "must be an int >= 0", self.num_obstacles)
        _require(self.trajectory in (*TRAJECTORIES, "any"), f"{p}.trajectory", f"must be one of {(*TRAJECTORIES, 'any')}", self.trajectory)
        fixed = _FIXED_SIZE.get(self.shape)
        _require(fixed in (None, self.num_robots), f"{p}.shape", f"has {fixed} nodes but num_robots = {self.num_robots}", self.shape)
        _require(self.final_clearance >= 0, f"{p}.final_clearance", "must be >= 0 m", self.final_clearance)
        lo, hi = self.obstacle_radius
        _require(0 < lo <= hi, f"{p}.obstacle_radius", "must be a range 0 < low <= high (m)", self.obstacle_radius)
        # Surface shape/speed/feasibility errors, and layouts that can never be placed (obstacles
        # around a stationary target, say), on construction rather than at the first reset.
        for kind in ANY_KINDS if self.trajectory == "any" else (self.trajectory,):
            self._check_kind(kind)
        self.sample(np.random.default_rng(0))

    def dims(self):
        """Array sizes (N, M, K, F, W): fixed for every draw, so spaces never change."""
        return self.num_robots, self.num_obstacles, self.num_robots, 1, 4

    def _trajectory(self, kind, rng):
        if kind == "arc":
            return TrajectorySpec(kind="arc", speed=self.speed, turn_rate=float(rng.choice([-1, 1])) * self.turn_rate)
        if kind == "waypoints":
            heading = np.cumsum(rng.uniform(-np.pi / 3, np.pi / 3, 4))  # 4 legs, each turning up to 60 degrees
            leg = max(self.speed * self.duration / 4, 0.3)
            pts = np.cumsum(leg * np.stack([np.cos(heading), np.sin(heading)], -1), axis=0)
            return TrajectorySpec(kind="waypoints", speed=self.speed, waypoints=tuple(map(tuple, pts.tolist())),
                                  max_turn_rate=self.turn_rate)
        return TrajectorySpec(kind=kind, speed=self.speed)

    def sample(self, rng, dims=None):
        """Draw one `Layout` from rng: a trajectory, obstacles near its path, then the robots. The
        checks of the draw's explicit `Scenario` do not depend on the drawn values: they run once
        per trajectory kind (`_check_kind`) instead of building that dataclass every episode."""
        last = None
        for _ in range(LAYOUT_TRIES):
            kind = self.trajectory if self.trajectory != "any" else str(rng.choice(list(ANY_KINDS)))
            trajectory = self._trajectory(kind, rng)
            try:
                centres, radii = self._obstacle_arrays(trajectory, rng)
                self._check_kind(kind)
                pose = self._place_robots(centres, radii, rng)
            except ScenarioError as err:  # a draw that cannot be placed: draw again
                last = err
                continue
            return self._layout(trajectory, centres, radii, pose, dims or self.dims())
        raise ScenarioError(f"scenario {self.name!r}: no valid layout in {LAYOUT_TRIES} draws; last error: {last}")

    @cached_property
    def _kind_errors(self):
        """{trajectory kind: the ScenarioError its explicit scenario raises, or None} (a memo)."""
        return {}

    @cached_property
    def _paths(self):
        """{trajectory: main-target path} (a memo; waypoint trajectories are drawn anew)."""
        return {}

    @cached_property
    def _formation(self):
        """The FormationSpec of every draw."""
        return FormationSpec(shape=self.shape, spacing=self.spacing,
                             num_nodes=None if self.shape in _FIXED_SIZE else self.num_robots)

    def _check_kind(self, kind):
        """Raise the ScenarioError an explicit scenario with this trajectory kind raises, if any."""
        if kind not in self._kind_errors:
            try:
                self._explicit_with(self._trajectory(kind, np.random.default_rng(0)))
                self._kind_errors[kind] = None
            except ScenarioError as err:
                self._kind_errors[kind] = err
        if self._kind_errors[kind] is not None:
            raise self._kind_errors[kind]

    def _explicit_with(self, trajectory):
        """The explicit `Scenario` of a draw with this trajectory and no obstacles."""
        structure = StructureSpec(start=(0.0, 0.0, 0.0), trajectory=trajectory, formation=self._formation)
        x, y, _ = self._start
        robots = [RobotSpec(x=x, y=y, radius=self.robot_radius) for _ in range(self.num_robots)]
        common = {f: getattr(self, f) for f in ScenarioBase.__dataclass_fields__ if f not in ("name", "min_separation")}
        return Scenario(name=self.name, robots=robots, structure=structure, min_separation=self.min_separation,
                        **common)

    def _cached_path(self, trajectory):
        """Main-target poses (T, 3) of `_path`; memoized unless the trajectory is random."""
        if trajectory.kind == "waypoints":
            return _path(trajectory, self.duration)
        if trajectory not in self._paths:
            self._paths[trajectory] = _path(trajectory, self.duration)
        return self._paths[trajectory]

    def _obstacle_arrays(self, trajectory, rng):
        """Obstacles near the main target's path, clear of the start region and of each other:
        centres (M, 2) m and radii (M,) m. They lie along the first 75 % of the path, so the
        last part of an episode measures holding the formation, not avoiding."""
        path = self._cached_path(trajectory)
        final = np.concatenate([self._nodes_at(pose) for pose in path[-max(len(path) // 10, 1):]])
        centres, radii = np.zeros((self.num_obstacles, 2)), np.zeros(self.num_obstacles)
        for j in range(self.num_obstacles):
            for _ in range(LAYOUT_TRIES):
                i = rng.integers(len(path) // 8, max(len(path) * 3 // 4, len(path) // 8 + 1))
                px, py, th = path[i]
                off = rng.uniform(-self.corridor, self.corridor)
                r = rng.uniform(*self.obstacle_radius)
                c = np.array([px - off * math.sin(th), py + off * math.cos(th)])
                near = np.hypot(c[0] - centres[:j, 0], c[1] - centres[:j, 1]) < r + radii[:j] + self.min_gap
                reach = r + self.robot_radius + self.final_clearance
                blocks = self.final_clearance > 0 and (np.hypot(*(final - c).T) < reach).any()
                if not (c[0] < 0.2 + r and abs(c[1]) < self._start[2] + r) and not near.any() and not blocks:  # start kept free
                    centres[j], radii[j] = c, r
                    break
            else:
                raise ScenarioError(f"scenario {self.name!r}: cannot place {self.num_obstacles} obstacles with min_gap {self.min_gap} m")
        return centres, radii

    def _nodes_at(self, pose):
        """Node positions (K, 2) m of the formation around the main target's pose (x, y, theta)."""
        d, phi = self._nodes
        return pose[:2] + d[:, None] * np.stack([np.cos(pose[2] + phi), np.sin(pose[2] + phi)], -1)

    def _place_robots(self, centres, radii, rng):
        """Start poses (N, 3) drawn as `Scenario.sample` draws them for the random robot slots."""
        pose = np.zeros((self.num_robots, 3))
        r, (x, y, _) = self.robot_radius, self._start
        for i in range(self.num_robots):
            pose[i] = place_robot(rng, i, x, y, (-math.pi, math.pi), r, centres, radii,
                                  pose[:i, :2], np.full(i, r), self.min_separation, self.arena)
        return pose

    def _layout(self, trajectory, centres, radii, pose, dims):
        """The `Layout` that `Scenario.sample` fills for these draws, padded to dims."""
        lay = Layout.empty(*dims)
        no = len(radii)
        lay.obstacle_pos[:no] = centres
        lay.obstacle_radius[:no] = radii
        lay.obstacle_mask[:no] = True
        nr = self.num_robots  # priorities 1..N and no departures: the empty layout's defaults
        lay.robot_pose[:nr] = pose
        lay.robot_radius[:nr] = self.robot_radius
        lay.join_time[:nr] = 0.0
        trajectory.fill(lay, (0.0, 0.0, 0.0))
        d, phi = self._nodes
        lay.formation_time[0] = 0.0
        lay.formation_distance[0, : len(d)] = d
        lay.formation_angle[0, : len(d)] = phi
        lay.formation_mask[0, : len(d)] = True
        lay.arena[:] = self.arena if self.arena is not None else (-np.inf, np.inf, -np.inf, np.inf)
        return lay

    @cached_property
    def _start(self):
        """(x range, y range, h): where robots start, in m (`START_CAPACITY`); obstacles keep out
        of x < 0.2 m, |y| < h (their radius added)."""
        d = max(self.min_separation, 2 * self.robot_radius)
        if self.num_robots * d * d <= START_CAPACITY:
            return START_X, START_Y, 0.9
        grow = math.sqrt(START_AREA * self.num_robots * d * d / ((START_X[1] - START_X[0]) * (START_Y[1] - START_Y[0])))
        return ((START_X[1] - grow * (START_X[1] - START_X[0]), START_X[1]), (grow * START_Y[0], grow * START_Y[1]),
                0.9 * grow)

    @cached_property
    def _nodes(self):
        """(D, Phi) of the formation (the same for every draw)."""
        return self._formation.node_arrays()


def _path(trajectory, duration):
    """Main-target poses (T, 3) over the episode from (0, 0, 0), sampled every 0.5 s."""
    t = trajectory
    target = np.array([[0.0, 0.0, 0.0, 0.0 if t.kind == "stationary" else t.speed,
                        t.turn_rate if t.kind == "arc" else 0.0]])
    wp = np.asarray(t.waypoints or [(0.0, 0.0)], float)[None]
    idx = np.zeros(1, np.int64)
    is_wp = np.array([t.kind == "waypoints"])
    out = [target[0, :3].copy()]
    for _ in range(int(duration / 0.5)):  # coarse steps: exact for lines and arcs
        advance_target(target, wp, idx, is_wp, t.max_turn_rate, 0.5)
        out.append(target[0, :3].copy())
    return np.array(out)
