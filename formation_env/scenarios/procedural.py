"""The `random` scenario: every episode a new layout, every draw from the env's generator."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..structure import TRAJECTORIES, advance_target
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
)

LAYOUT_TRIES = 200
_FIXED_SIZE = {"triangle": 3, "diamond": 4, "square": 4}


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
        # Build one explicit scenario now so shape/speed/feasibility errors surface on construction.
        self._explicit(np.random.default_rng(0), validate_only=True)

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

    def _explicit(self, rng, validate_only=False):
        """One explicit `Scenario` drawn from rng."""
        kind = self.trajectory if self.trajectory != "any" else str(rng.choice(["line", "arc", "waypoints"]))
        shape = self.shape
        formation = FormationSpec(shape=shape, spacing=self.spacing,
                                  num_nodes=None if shape in _FIXED_SIZE else self.num_robots)
        structure = StructureSpec(start=(0.0, 0.0, 0.0), trajectory=self._trajectory(kind, rng), formation=formation)
        robots = [RobotSpec(x=(-1.0, -0.1), y=(-0.7, 0.7), radius=self.robot_radius) for _ in range(self.num_robots)]
        common = {f: getattr(self, f) for f in ScenarioBase.__dataclass_fields__ if f not in ("name", "min_separation")}
        if validate_only:
            return Scenario(name=self.name, robots=robots, structure=structure, min_separation=self.min_separation, **common)
        obstacles = self._obstacles(structure, rng)
        return Scenario(name=self.name, robots=robots, obstacles=obstacles, structure=structure,
                        min_separation=self.min_separation, **common)

    def _obstacles(self, structure, rng):
        """Obstacles near the main target's path, clear of the start region and of each other."""
        path = _path(structure, self.duration)
        chosen = []
        for _ in range(self.num_obstacles):
            for _ in range(LAYOUT_TRIES):
                i = rng.integers(len(path) // 8, len(path))
                px, py, th = path[i]
                off = rng.uniform(-self.corridor, self.corridor)
                r = rng.uniform(*self.obstacle_radius)
                c = np.array([px - off * math.sin(th), py + off * math.cos(th)])
                if c[0] < 0.2 + r and abs(c[1]) < 0.9 + r:  # keep the start region free
                    continue
                if any(np.hypot(*(c - q)) < r + qr + self.min_gap for q, qr in chosen):
                    continue
                chosen.append((c, r))
                break
            else:
                raise ScenarioError(f"scenario {self.name!r}: cannot place {self.num_obstacles} obstacles with min_gap {self.min_gap} m")
        return [ObstacleSpec(x=float(c[0]), y=float(c[1]), radius=float(r)) for c, r in chosen]

    def sample(self, rng, dims=None):
        """Draw an explicit scenario, then its `Layout`, both from rng."""
        last = None
        for _ in range(LAYOUT_TRIES):
            try:
                return self._explicit(rng).sample(rng, dims or self.dims())
            except ScenarioError as err:  # a draw that cannot be placed: draw again
                last = err
        raise ScenarioError(f"scenario {self.name!r}: no valid layout in {LAYOUT_TRIES} draws; last error: {last}")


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
