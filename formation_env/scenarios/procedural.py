"""The `random` scenario: every episode a new layout, every draw from the env's generator."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..sim.structure import TRAJECTORIES, advance_target
from .layout import Layout
from .spec import (
    KHEPERA_RADIUS,
    FormationSpec,
    ObstacleSpec,
    RobotSpec,
    Scenario,
    ScenarioBase,
    ScenarioError,
    StructureSpec,
    TrajectorySpec,
    _require,
    place_robot,
)

LAYOUT_TRIES = 200
_FIXED_SIZE = {"triangle": 3, "diamond": 4, "square": 4}
START_X, START_Y = (-1.0, -0.1), (-0.7, 0.7)  # m: where robots start, behind the structure


@dataclass(frozen=True, kw_only=True)
class RandomScenario(ScenarioBase):
    """Procedural scenario: `num_robots` robots behind a structure of `shape` (as many nodes as
    robots), `num_obstacles` obstacles of radius in `obstacle_radius` (m) scattered within
    `corridor` (m) of the main target's path, which follows `trajectory` (a kind in
    TRAJECTORIES, or "any" to draw one per episode) at `speed` (m/s). Obstacles keep a gap of
    at least `min_gap` (m) between each other so robots can pass. Impossible layouts are
    redrawn; after LAYOUT_TRIES failures the error says why."""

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
        lo, hi = self.obstacle_radius
        _require(0 < lo <= hi, f"{p}.obstacle_radius", "must be a range 0 < low <= high (m)", self.obstacle_radius)
        # Surface shape/speed/feasibility errors, and layouts that can never be placed (obstacles
        # around a stationary target, say), on construction rather than at the first reset.
        for kind in (("line", "arc", "waypoints") if self.trajectory == "any" else (self.trajectory,)):
            error = self._kind_error(kind)
            if error is not None:
                raise error
        self.sample(np.random.default_rng(0))

    def dims(self):
        """Array sizes (N, M, K, F, W): fixed for every draw, so spaces never change."""
        return self.num_robots, self.num_obstacles, self.num_robots, 1, 4

    def _trajectory(self, kind, rng):
        if kind == "arc":
            return TrajectorySpec(kind="arc", speed=self.speed, turn_rate=float(rng.choice([-1, 1])) * self.turn_rate)
        if kind == "waypoints":
            heading = 0.0
            pts, p = [], np.zeros(2)
            leg = max(self.speed * self.duration / 4, 0.3)
            for _ in range(4):
                heading += rng.uniform(-np.pi / 3, np.pi / 3)
                p = p + leg * np.array([np.cos(heading), np.sin(heading)])
                pts.append((float(p[0]), float(p[1])))
            return TrajectorySpec(kind="waypoints", speed=self.speed, waypoints=tuple(pts), max_turn_rate=self.turn_rate)
        return TrajectorySpec(kind=kind, speed=self.speed)

    def sample(self, rng, dims=None):
        """Draw one `Layout` from rng: a trajectory, obstacles near its path, then the robots.

        The checks are those of an explicit `Scenario` (`_explicit_with`) with these draws; this
        path skips building and re-validating that dataclass for every episode. Whether a
        trajectory kind passes the scenario checks does not depend on the draw, so it is found
        once per kind (`_kind_error`); the main target's path is cached for every kind but
        waypoints (`_cached_path`). An impossible draw is redrawn as before.
        """
        n, m, k, f, w = dims or self.dims()
        last = None
        for _ in range(LAYOUT_TRIES):
            kind = self.trajectory if self.trajectory != "any" else str(rng.choice(["line", "arc", "waypoints"]))
            trajectory = self._trajectory(kind, rng)
            try:
                centres, radii = self._obstacle_arrays(trajectory, rng)
                error = self._kind_error(kind)
                if error is not None:
                    raise error
                pose = self._place_robots(centres, radii, rng)
            except ScenarioError as err:  # a draw that cannot be placed: draw again
                last = err
                continue
            return self._layout(trajectory, centres, radii, pose, (n, m, k, f, w))
        raise ScenarioError(f"scenario {self.name!r}: no valid layout in {LAYOUT_TRIES} draws; last error: {last}")

    # --- the fast sampling path ----------------------------------------------------------
    def _cache(self):
        """Per-instance memo (the dataclass is frozen, so it lives in __dict__ directly)."""
        memo = self.__dict__.get("_memo")
        if memo is None:
            memo = {"kind_error": {}}
            object.__setattr__(self, "_memo", memo)
        return memo

    def _kind_error(self, kind):
        """The ScenarioError an explicit scenario with this trajectory kind raises, or None."""
        errors = self._cache()["kind_error"]
        if kind not in errors:
            rng = np.random.default_rng(0)  # the check does not depend on the drawn values
            try:
                trajectory = self._trajectory(kind, rng)
                self._explicit_with(trajectory, obstacles=())
                errors[kind] = None
            except ScenarioError as err:
                errors[kind] = err
        return errors[kind]

    def _explicit_with(self, trajectory, obstacles):
        """The explicit `Scenario` of a draw, for a given trajectory and obstacles."""
        formation = FormationSpec(shape=self.shape, spacing=self.spacing,
                                  num_nodes=None if self.shape in _FIXED_SIZE else self.num_robots)
        structure = StructureSpec(start=(0.0, 0.0, 0.0), trajectory=trajectory, formation=formation)
        robots = [RobotSpec(x=START_X, y=START_Y, radius=self.robot_radius) for _ in range(self.num_robots)]
        common = {f: getattr(self, f) for f in ScenarioBase.__dataclass_fields__ if f not in ("name", "min_separation")}
        return Scenario(name=self.name, robots=robots, obstacles=obstacles, structure=structure,
                        min_separation=self.min_separation, **common)

    def _cached_path(self, trajectory):
        """Main-target poses (T, 3) of `_path`; memoized unless the trajectory is random."""
        structure = StructureSpec(start=(0.0, 0.0, 0.0), trajectory=trajectory)
        if trajectory.kind == "waypoints":
            return _path(structure, self.duration)
        paths = self._cache().setdefault("paths", {})
        if trajectory not in paths:
            paths[trajectory] = _path(structure, self.duration)
        return paths[trajectory]

    def _obstacle_arrays(self, trajectory, rng):
        """Obstacles near the main target's path, clear of the start region and of each other:
        centres (M, 2) m and radii (M,) m. They lie along the first 75 % of the path, so the
        last part of an episode measures holding the formation, not avoiding."""
        path = self._cached_path(trajectory)
        centres, radii = np.zeros((self.num_obstacles, 2)), np.zeros(self.num_obstacles)
        for j in range(self.num_obstacles):
            for _ in range(LAYOUT_TRIES):
                i = rng.integers(len(path) // 8, max(len(path) * 3 // 4, len(path) // 8 + 1))
                px, py, th = path[i]
                off = rng.uniform(-self.corridor, self.corridor)
                r = rng.uniform(*self.obstacle_radius)
                c = np.array([px - off * math.sin(th), py + off * math.cos(th)])
                if c[0] < 0.2 + r and abs(c[1]) < 0.9 + r:  # keep the start region free
                    continue
                d = np.hypot(c[0] - centres[:j, 0], c[1] - centres[:j, 1])
                if (d < r + radii[:j] + self.min_gap).any():
                    continue
                centres[j], radii[j] = c, r
                break
            else:
                raise ScenarioError(f"scenario {self.name!r}: cannot place {self.num_obstacles} obstacles with min_gap {self.min_gap} m")
        return centres, radii

    def _place_robots(self, centres, radii, rng):
        """Start poses (N, 3) drawn as `Scenario._place` draws them for the random robot slots."""
        pose = np.zeros((self.num_robots, 3))
        r = self.robot_radius
        for i in range(self.num_robots):
            pose[i] = place_robot(rng, i, START_X, START_Y, (-math.pi, math.pi), r, centres, radii,
                                  pose[:i, :2], np.full(i, r), self.min_separation, self.arena)
        return pose

    def _layout(self, trajectory, centres, radii, pose, dims):
        """The `Layout` that `Scenario.sample` fills for these draws, padded to dims."""
        n, m, k, f, w = dims
        lay = Layout.empty(n, m, k, f, w)
        no = len(radii)
        lay.obstacle_pos[:no] = centres
        lay.obstacle_radius[:no] = radii
        lay.obstacle_mask[:no] = True
        nr = self.num_robots
        lay.robot_pose[:nr] = pose
        lay.robot_radius[:nr] = self.robot_radius
        lay.join_time[:nr] = 0.0
        lay.leave_time[:nr] = math.inf
        lay.priority[:nr] = np.arange(1, nr + 1)
        trajectory.fill(lay, (0.0, 0.0, 0.0))
        d, phi = self._nodes()
        lay.formation_time[0] = 0.0
        lay.formation_distance[0, : len(d)] = d
        lay.formation_angle[0, : len(d)] = phi
        lay.formation_mask[0, : len(d)] = True
        lay.arena[:] = self.arena if self.arena is not None else (-np.inf, np.inf, -np.inf, np.inf)
        return lay

    def _nodes(self):
        """(D, Phi) of the formation (the same for every draw)."""
        memo = self._cache()
        if "nodes" not in memo:
            formation = FormationSpec(shape=self.shape, spacing=self.spacing,
                                      num_nodes=None if self.shape in _FIXED_SIZE else self.num_robots)
            memo["nodes"] = formation.node_arrays()
        return memo["nodes"]


def _path(structure, duration):
    """Main-target poses (T, 3) over the episode, sampled every 0.5 s."""
    t = structure.trajectory
    target = np.array([[*structure.start, 0.0 if t.kind == "stationary" else t.speed,
                        t.turn_rate if t.kind == "arc" else 0.0]])
    wp = np.asarray(t.waypoints or [(0.0, 0.0)], float)[None]
    idx = np.zeros(1, np.int64)
    is_wp = np.array([t.kind == "waypoints"])
    out = [target[0, :3].copy()]
    for _ in range(int(duration / 0.5)):  # coarse steps: exact for lines and arcs
        advance_target(target, wp, idx, is_wp, t.max_turn_rate, 0.5)
        out.append(target[0, :3].copy())
    return np.array(out)
