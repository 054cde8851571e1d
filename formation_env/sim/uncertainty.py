"""What a robot does not know exactly (docs/sensing.md, issue 24 items 4-5): Gaussian noise on its
belief of its own pose, on the positions it observes, on its lidar readings and on its controls;
an observation delay; and a communication range beyond which it keeps the last values it heard.

The noise of a step is drawn in Python, each world from its own generator (the env's seeded
ones, so a seed gives the same episode bit for bit and world 0 of a vector env the episode of
`parallel_env`), as standard normals into one (B, N, D) array the compiled stages scale by their
standard deviations. Each robot's row holds, in order: actuation (v, omega), pose (x, y, theta),
(x, y) of each obstacle slot then of each robot slot, one per lidar beam. Everything off, the
arrays have no entries and the stages do what they did before these options existed.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .jit import jit

NOISE_HEAD = 5  # per robot: actuation (v, omega), then pose (x, y, theta); the slots' and beams' after
SIGMA = ("v", "omega", "position", "heading", "observation", "lidar")  # the order of Uncertainty.sigma


class Uncertainty(NamedTuple):
    """The uncertainty group the step's kernels take: sigma (6,) the standard deviations in
    `SIGMA` order (m/s, rad/s, m, rad, m, m); comm_range m; noise (B, N, D) float64 standard
    normals of the step (D = 0: no noise); heard (B, N, N) bool, robot i hears robot j this step;
    node (B, N, N) int64, the node robot i last heard robot j choose (-1: none); state (B, N, N, 4)
    float64, robot j's (x m, y m, vx m/s, vy m/s), world frame, as robot i last heard it (the
    last three (B, 0, 0, ...): unlimited communication)."""

    sigma: np.ndarray
    comm_range: float
    noise: np.ndarray
    heard: np.ndarray
    node: np.ndarray
    state: np.ndarray


@jit
def uncertainty_of(u):
    """u (`Uncertainty` or its `jit.plain` tuple) as `Uncertainty`."""
    return Uncertainty(u[0], u[1], u[2], u[3], u[4], u[5])


def exact(b):
    """The `Uncertainty` of b worlds with every option off."""
    return Uncertainty(np.zeros(len(SIGMA)), math.inf, np.zeros((b, 0, 0)), np.zeros((b, 0, 0), bool),
                       np.zeros((b, 0, 0), np.int64), np.zeros((b, 0, 0, 4)))


def sigmas(scenario):
    """(6,) float64: the scenario's standard deviations in `SIGMA` order, 0 for options not set."""
    pose, act, lidar = scenario.pose_noise, scenario.actuation_noise, scenario.lidar
    return np.array([act.v if act else 0.0, act.omega if act else 0.0, pose.position if pose else 0.0,
                     pose.heading if pose else 0.0, scenario.observation_noise, lidar.noise if lidar else 0.0], float)


@jit
def jitter(u, b, i, k):
    """The observation noise (ex, ey) m of robot i of world b for the slot whose entries start
    at k of its noise row; (0, 0) without noise."""
    if u.noise.shape[2] == 0:
        return 0.0, 0.0
    return u.sigma[4] * u.noise[b, i, k], u.sigma[4] * u.noise[b, i, k + 1]


@jit
def believed(w, u, b, i):
    """(x m, y m, theta rad): the pose robot i of world b believes it has, its pose plus its
    localization error (u.noise must have entries)."""
    x, y, theta = w.pose[b, i, 0], w.pose[b, i, 1], w.pose[b, i, 2]
    return x + u.sigma[2] * u.noise[b, i, 2], y + u.sigma[2] * u.noise[b, i, 3], theta + u.sigma[3] * u.noise[b, i, 4]


@jit
def range_noise(u, b, i, k, t, top):
    """Lidar reading t (m) of robot i of world b with its noise (entry k of its noise row) if it
    meets something (t < top), clipped to [0, top] m; t itself otherwise or without noise."""
    if u.noise.shape[2] == 0 or u.sigma[5] == 0.0 or t >= top:
        return t
    return min(max(t + u.sigma[5] * u.noise[b, i, k], 0.0), top)


@jit
def actuate(controls, present, u, s, first, stop):
    """The controls (B, N, 2) (v m/s, omega rad/s) physics applies in worlds first..stop-1: the
    commanded ones plus actuation noise, within what the motors can do (v in [0, v_max], or
    [-v_max, v_max] with allow_reverse; |omega| <= omega_max: the step's `Settings` s); zero for
    absent robots."""
    out = np.zeros_like(controls)
    v_max, omega_max = s.v_max, s.omega_max
    low = -v_max if s.allow_reverse else 0.0
    for b in range(first, stop):
        for i in range(controls.shape[1]):
            if present[b, i]:
                v = controls[b, i, 0] + u.sigma[0] * u.noise[b, i, 0]
                omega = controls[b, i, 1] + u.sigma[1] * u.noise[b, i, 1]
                out[b, i, 0], out[b, i, 1] = min(max(v, low), v_max), min(max(omega, -omega_max), omega_max)
    return out


@jit
def commanded(w, controls, first, stop):
    """Give the active robots of worlds first..stop-1 back their commanded controls (B, N, 2) as
    velocity, after physics moved them under noisy ones: the velocity a robot reports (own head
    fields, the others' slots) is the one it commanded."""
    for b in range(first, stop):
        for i in range(controls.shape[1]):
            if w.active[b, i]:
                w.velocity[b, i, 0], w.velocity[b, i, 1] = controls[b, i, 0], controls[b, i, 1]


@jit
def hear(w, u, b):
    """Communication in world b: robot i hears robot j when both are active and their centres
    are at most u.comm_range m apart; then it learns j's position and velocity (u.state)."""
    n = w.active.shape[1]
    for i in range(n):
        for j in range(n):
            dx, dy = w.pose[b, j, 0] - w.pose[b, i, 0], w.pose[b, j, 1] - w.pose[b, i, 1]
            on = w.active[b, i] and w.active[b, j] and math.sqrt(dx * dx + dy * dy) <= u.comm_range
            u.heard[b, i, j] = on
            if on:
                v, theta = w.velocity[b, j, 0], w.pose[b, j, 2]
                u.state[b, i, j, 0], u.state[b, i, j, 1] = w.pose[b, j, 0], w.pose[b, j, 1]
                u.state[b, i, j, 2], u.state[b, i, j, 3] = v * math.cos(theta), v * math.sin(theta)


class Channels:
    """The Python side of `Uncertainty` for a `Simulation` of B worlds, N robot slots and
    observations of `size` entries laid out as `layout`: the generators and draws, what robots
    heard, and the observation delay's ring of the last `delay` + 1 observations."""

    def __init__(self, scenario, layout, b, n):
        self.sigma = sigmas(scenario)
        self.noisy = bool(self.sigma.any())
        self.width = NOISE_HEAD + 2 * (layout.obstacles + layout.robots) + layout.beams if self.noisy else 0
        self.comm = math.isfinite(scenario.comm_range)
        self.delay = scenario.observation_delay
        m = n if self.comm else 0
        self.state = Uncertainty(self.sigma, float(scenario.comm_range), np.zeros((b, n, self.width)),
                                 np.zeros((b, m, m), bool), np.full((b, m, m), -1, np.int64), np.zeros((b, m, m, 4)))
        self.generators = [None] * b
        self._ring = np.zeros((self.delay + 1, b, n, layout.size), np.float32) if self.delay else None
        self._seen, self._tick = np.zeros((b, n), bool), 0

    def start(self, worlds, generators):
        """New episodes in `worlds` (indices), drawn from `generators` (one numpy Generator each,
        or None when nothing is random): their noise for the first observation."""
        if generators is not None:
            for w, g in zip(worlds, generators):
                self.generators[w] = g
        if self.noisy:
            if any(self.generators[w] is None for w in worlds):
                raise ValueError("a Simulation with noise needs the episode's generators: reset(..., generators=[...])")
            self.draw(worlds)

    def draw(self, worlds):
        """The standard normals of the step of `worlds`, each world from its own generator."""
        for w in worlds:
            self.generators[w].standard_normal(out=self.state.noise[w])

    def announce(self, world, joined):
        """Robots that joined (B, N) bool, or whose episode starts, and the others learn each
        other's state (a join is known to all) and have heard no node choice yet."""
        if not self.comm or not joined.any():
            return
        u, pose, v = self.state, world.pose, world.velocity[..., 0]
        truth = np.stack([pose[..., 0], pose[..., 1], v * np.cos(pose[..., 2]), v * np.sin(pose[..., 2])], -1)
        for b, j in zip(*np.nonzero(joined)):
            u.state[b, :, j], u.state[b, j, :] = truth[b, j], truth[b]
            u.node[b, :, j] = u.node[b, j, :] = -1

    def restarted(self, obs, observed, worlds):
        """The delay's ring after the episodes of `worlds` started: their first observation obs
        (B, N, size) of the robots `observed` (B, N), repeated."""
        self._ring[:, worlds] = obs[worlds]
        self._seen[worlds] = observed[worlds]

    def push(self, obs, observed):
        """Keep a step's observations obs (B, N, size); a robot seen for the first time (it
        joined) has its first one repeated. Returns what the robots see now (`seen`)."""
        self._tick += 1
        self._ring[self._tick % len(self._ring)] = obs
        new = observed & ~self._seen
        if new.any():
            self._ring[:, new] = obs[new]
        self._seen = observed.copy()
        return self.seen(observed)

    def seen(self, observed):
        """(B, N, size) float32, new: the observations of `delay` steps ago of the robots
        observed (B, N) now (the first one repeated while fewer steps have passed), zero rows
        for the others."""
        return np.where(observed[..., None], self._ring[(self._tick - self.delay) % len(self._ring)], np.float32(0.0))
