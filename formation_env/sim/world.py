"""Batched kinematic world: unicycle robots, circular obstacles, optional rectangular arena.

Every array is batched as (B worlds, N robot slots, ...) or (B, M obstacle slots, ...); lengths
in m, angles in rad, times in s. A slot that is empty (robot not yet joined, departed, or an
obstacle slot used only as padding) is masked out by ``active`` / ``obstacle_mask``.

Collision rule (docs/architecture.md): after integrating, overlaps are projected out
(obstacles and walls are immovable, two robots share the correction equally) for a few Jacobi
passes; any robot still overlapping something is then put back to where it started the step,
which was overlap-free. Static bodies therefore never interpenetrate. A moving obstacle pushes
robots out of its way, but a robot pinned between a moving obstacle and another body (a wall, a
static obstacle) can be left overlapping it: that overlap is a contact, counted as such. A
*contact* is an attempted overlap or a gap below ``CONTACT_GAP``; a contact *event* is a
contact that was not there the step before. Geometry stays float64: the no-interpenetration
guarantee is checked to 1e-9 m, far below float32 resolution at 1 m.

The stage runs world by world in compiled code (`step_world`); `World` holds the arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .jit import arc, jit, plain

CONTACT_GAP = 1e-6  # m: bodies closer than this are touching
OVERLAP_TOL = 1e-9  # m: rounding allowance when checking that nothing overlaps
PROJECTION_PASSES = 4


def wrap_angle(a):
    """Wrap angles (rad, any shape) to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


class WorldState(NamedTuple):
    """What the world kernels read and write: the `World`'s arrays (shapes there), the wall
    bounds of each robot's centre lo, hi (B, N, 2) m = arena +- radius, the arena (B, 4) m
    itself, and the resolution settings: walls (an arena exists), passes (projection passes),
    tol (m, overlap allowance), gap (m, contact distance)."""

    pose: np.ndarray
    velocity: np.ndarray
    t: np.ndarray
    radius: np.ndarray
    active: np.ndarray
    obstacle_pos: np.ndarray
    obstacle_vel: np.ndarray
    obstacle_radius: np.ndarray
    obstacle_mask: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    arena: np.ndarray
    walls: bool
    passes: int
    tol: float
    gap: float


class Touch(NamedTuple):
    """Who touches whom: rr (B, N, N) robot-robot, ro (B, N, M) robot-obstacle, rw (B, N)
    robot-wall, any (B, N) robot touches something; all bool."""

    rr: np.ndarray
    ro: np.ndarray
    rw: np.ndarray
    any: np.ndarray

    @classmethod
    def zeros(cls, b, n, m):
        """Nobody touches anybody in b worlds of n robots and m obstacles."""
        return cls(*_untouched(b, n, m))


def _untouched(b, n, m):
    """The arrays of `Touch.zeros` as a plain tuple (what a step hands its kernel)."""
    return np.zeros((b, n, n), bool), np.zeros((b, n, m), bool), np.zeros((b, n), bool), np.zeros((b, n), bool)


@jit
def state_of(w):
    """w (a `WorldState` or its `plain` tuple) as a `WorldState`."""
    return WorldState(*w)


@jit
def touch_of(t):
    """t (a `Touch` or its `plain` tuple) as a `Touch`."""
    return Touch(*t)


@jit
def _integrate(w, controls, dt, b):
    """The active robots of world b move along the exact unicycle arc of controls (B, N, 2) =
    (v m/s, omega rad/s) over dt s; their velocity takes the controls."""
    for i in range(w.active.shape[1]):
        if w.active[b, i]:
            v, omega = controls[b, i, 0], controls[b, i, 1]
            w.pose[b, i, 0], w.pose[b, i, 1], w.pose[b, i, 2] = arc(w.pose[b, i, 0], w.pose[b, i, 1], w.pose[b, i, 2],
                                                                    v, omega, dt)
            w.velocity[b, i, 0], w.velocity[b, i, 1] = v, omega


@jit
def _near(d2, reach):
    """False only if bodies whose centres are sqrt(d2) m apart surely do not come within
    reach >= 0 m: the square root can then be skipped. The 1e-6 margin dwarfs any rounding."""
    return d2 <= reach * reach * 1.000001


@jit
def nearest_wall(w, b, i, x, y):
    """(gap m, nx, ny): surface gap of robot i of world b centred at (x, y) to the nearest arena
    wall (< 0: past it; +inf without an arena) and the unit normal (nx, ny) pointing to that wall,
    world frame. Ties go to the first of x_min, x_max, y_min, y_max."""
    gap, nx, ny = x - w.lo[b, i, 0], -1.0, 0.0
    if w.hi[b, i, 0] - x < gap:
        gap, nx, ny = w.hi[b, i, 0] - x, 1.0, 0.0
    if y - w.lo[b, i, 1] < gap:
        gap, nx, ny = y - w.lo[b, i, 1], 0.0, -1.0
    if w.hi[b, i, 1] - y < gap:
        gap, nx, ny = w.hi[b, i, 1] - y, 0.0, 1.0
    return gap, nx, ny


@jit
def _wall_depth(w, b, i, x, y):
    """How deep (m) robot i of world b centred at (x, y) reaches past the arena (< 0: inside)."""
    return -nearest_wall(w, b, i, x, y)[0]  # exact: a - b is -(b - a) in IEEE arithmetic


@jit
def _touching(w, gap, now, b):
    """OR into now (`Touch`) the pairs of world b whose overlap depth r_i + r_j - |z_i - z_j|
    (or the wall depth) exceeds -gap m: both robots active, i != j; robot active and obstacle
    real; an active robot and the arena. Returns (whether it set any, whether a depth > 0)."""
    n, m = w.active.shape[1], w.obstacle_radius.shape[1]
    hit = over = False
    for i in range(n):
        if not w.active[b, i]:
            continue
        x, y, r = w.pose[b, i, 0], w.pose[b, i, 1], w.radius[b, i]
        for j in range(i + 1, n):
            if w.active[b, j]:
                dx, dy = x - w.pose[b, j, 0], y - w.pose[b, j, 1]
                d2, reach = dx * dx + dy * dy, r + w.radius[b, j]
                if _near(d2, reach + gap) and reach - math.sqrt(d2) > -gap:
                    now.rr[b, i, j] = now.rr[b, j, i] = hit = True
                    over |= reach - math.sqrt(d2) > 0.0
        for j in range(m):
            if w.obstacle_mask[b, j]:
                dx, dy = x - w.obstacle_pos[b, j, 0], y - w.obstacle_pos[b, j, 1]
                d2, reach = dx * dx + dy * dy, r + w.obstacle_radius[b, j]
                if _near(d2, reach + gap) and reach - math.sqrt(d2) > -gap:
                    now.ro[b, i, j] = hit = True
                    over |= reach - math.sqrt(d2) > 0.0
        if w.walls:
            depth = _wall_depth(w, b, i, x, y)
            if depth > -gap:
                now.rw[b, i] = hit = True
                over |= depth > 0.0
    return hit, over


@jit
def _clear(now, b):
    """Unset every flag of world b in now (`Touch`)."""
    now.rr[b] = False
    now.ro[b] = False
    now.rw[b] = False
    now.any[b] = False


@jit
def _events(now, was, counts, b):
    """Contact events of world b that started now: counts (B, N, 3) int64 (zeroed) = (robots,
    obstacles, wall 0/1) of the flags set in now and not in was (`Touch`); sets now.any."""
    n, m = now.ro.shape[1:]
    for i in range(n):
        for j in range(n):
            if now.rr[b, i, j]:
                now.any[b, i] = True
                counts[b, i, 0] += not was.rr[b, i, j]
        for j in range(m):
            if now.ro[b, i, j]:
                now.any[b, i] = True
                counts[b, i, 1] += not was.ro[b, i, j]
        if now.rw[b, i]:
            now.any[b, i] = True
            counts[b, i, 2] = not was.rw[b, i]


@jit
def _overlaps(w, zx, zy, b, i):
    """Whether robot i of world b, with robot centres (zx, zy) (N,) m, overlaps a robot, an
    obstacle or a wall by more than w.tol m."""
    if not w.active[b, i]:
        return False
    for j in range(len(zx)):
        if j != i and w.active[b, j]:
            dx, dy = zx[i] - zx[j], zy[i] - zy[j]
            if (w.radius[b, i] + w.radius[b, j]) - math.sqrt(dx * dx + dy * dy) > w.tol:
                return True
    for j in range(w.obstacle_radius.shape[1]):
        if w.obstacle_mask[b, j]:
            dx, dy = zx[i] - w.obstacle_pos[b, j, 0], zy[i] - w.obstacle_pos[b, j, 1]
            if (w.radius[b, i] + w.obstacle_radius[b, j]) - math.sqrt(dx * dx + dy * dy) > w.tol:
                return True
    return w.walls and _wall_depth(w, b, i, zx[i], zy[i]) > w.tol


@jit
def _push(ox, oy, reach):
    """(overlaps, px, py): the push (m) out of the overlap of a robot with a body at offset
    (ox, oy) m (robot - body) and radius sum `reach` m, the depth along the offset, +x when the
    centres coincide; (False, 0, 0) if they do not overlap."""
    d = math.sqrt(ox * ox + oy * oy)
    depth = reach - d
    if not depth > 0.0:
        return False, 0.0, 0.0
    if d > 0.0:
        return True, ox * (depth / d), oy * (depth / d)
    return True, depth, 0.0


@jit
def _project(w, z, move, b):
    """One Jacobi pass of world b on centres z (2, N) m, in place, with scratch move (2, N):
    obstacles push robots out (the robot takes the whole correction), then robots push each
    other apart (half each; coincident centres: +x for the lower index), then walls clip.
    Returns whether anything moved."""
    n, m = z.shape[1], w.obstacle_radius.shape[1]
    busy = False
    for i in range(n):
        if w.active[b, i]:
            for j in range(m):
                if w.obstacle_mask[b, j]:
                    hit, px, py = _push(z[0, i] - w.obstacle_pos[b, j, 0], z[1, i] - w.obstacle_pos[b, j, 1],
                                        w.radius[b, i] + w.obstacle_radius[b, j])
                    busy |= hit
                    move[0, i] += px
                    move[1, i] += py
            z[0, i] += move[0, i]
            z[1, i] += move[1, i]
    move[:] = 0.0
    for i in range(n):
        for j in range(i + 1, n):  # each pair once: from j's side the push is exactly the negation
            if w.active[b, i] and w.active[b, j]:
                hit, px, py = _push(z[0, i] - z[0, j], z[1, i] - z[1, j], w.radius[b, i] + w.radius[b, j])
                busy |= hit
                move[0, i] += px
                move[1, i] += py
                move[0, j] -= px
                move[1, j] -= py
    for i in range(n):
        z[0, i] += 0.5 * move[0, i]
        z[1, i] += 0.5 * move[1, i]
        if w.walls:
            cx, cy = min(max(z[0, i], w.lo[b, i, 0]), w.hi[b, i, 0]), min(max(z[1, i], w.lo[b, i, 1]), w.hi[b, i, 1])
            busy |= cx != z[0, i] or cy != z[1, i]
            z[0, i], z[1, i] = cx, cy
    move[:] = 0.0
    return busy


@jit
def _resolve(w, start, z, move, b):
    """Resolve the overlaps of world b in place on its poses: Jacobi projection passes until one
    moves nothing, then robots still overlapping by more than w.tol go back to their start
    (2, N) m, round after round until none does (each round puts back at least one more robot).
    z, move: scratch (2, N)."""
    n = z.shape[1]
    for i in range(n):
        z[0, i], z[1, i] = w.pose[b, i, 0], w.pose[b, i, 1]
    move[:] = 0.0
    busy = True
    for _ in range(w.passes):
        busy = _project(w, z, move, b)
        if not busy:
            break
    while busy:
        busy = False
        for i in range(n):
            away = z[0, i] != start[0, i] or z[1, i] != start[1, i]
            if away and _overlaps(w, z[0], z[1], b, i):
                move[0, i] = 1.0  # put back after this round's tests
                busy = True
        for i in range(n):
            if move[0, i]:
                z[0, i], z[1, i] = start[0, i], start[1, i]
                move[0, i] = 0.0
    for i in range(n):
        w.pose[b, i, 0], w.pose[b, i, 1] = z[0, i], z[1, i]


@jit
def advance(w, controls, dt, was, now, counts, first, stop):
    """Worlds first..stop-1 of `WorldState` w one dt s on: integrate controls (B, N, 2) = (v m/s,
    omega rad/s), resolve the attempted overlaps, flag the contacts (depth > -w.gap) into now
    (`Touch`, zeroed) and count into counts (B, N, 3) int64 (zeroed) those not in was. Attempted
    overlaps count as contacts even when resolved away. Obstacles have moved before this."""
    n = w.active.shape[1]
    scratch = np.empty((3, 2, n))
    start, z, move = scratch[0], scratch[1], scratch[2]
    for b in range(first, stop):
        w.t[b] += dt
        for i in range(n):
            start[0, i], start[1, i] = w.pose[b, i, 0], w.pose[b, i, 1]
        _integrate(w, controls, dt, b)
        touch, clash = _touching(w, w.gap, now, b)
        if clash:  # the attempted overlaps alone, then the contacts where the robots end up
            _clear(now, b)
            _touching(w, 0.0, now, b)
            _resolve(w, start, z, move, b)
            _touching(w, w.gap, now, b)
        if touch:
            _events(now, was, counts, b)


@jit
def step_world(w, controls, dt, was, now, counts, first, stop):
    """`advance`, called from Python: w, was and now as `plain` tuples (or named)."""
    advance(state_of(w), controls, dt, touch_of(was), touch_of(now), counts, first, stop)


@jit
def touch_now(w, now):
    """Who touches whom (`Touch` now, zeroed) in every world of w, without counting events."""
    w, now = state_of(w), touch_of(now)
    for b in range(w.active.shape[0]):
        _touching(w, w.gap, now, b)
        for i in range(w.active.shape[1]):
            now.any[b, i] = now.rw[b, i] or now.rr[b, i].any() or now.ro[b, i].any()


@jit
def gaps(w, b, i):
    """Smallest surface gaps (m) of robot i of world b to another active robot, an obstacle and
    a wall (+inf where there is none)."""
    x, y, r = w.pose[b, i, 0], w.pose[b, i, 1], w.radius[b, i]
    robot = obstacle = np.inf
    for j in range(w.active.shape[1]):
        if j != i and w.active[b, j]:
            dx, dy = x - w.pose[b, j, 0], y - w.pose[b, j, 1]
            robot = min(robot, math.sqrt(dx * dx + dy * dy) - (r + w.radius[b, j]))
    for j in range(w.obstacle_radius.shape[1]):
        if w.obstacle_mask[b, j]:
            dx, dy = x - w.obstacle_pos[b, j, 0], y - w.obstacle_pos[b, j, 1]
            obstacle = min(obstacle, math.sqrt(dx * dx + dy * dy) - (r + w.obstacle_radius[b, j]))
    return robot, obstacle, (-_wall_depth(w, b, i, x, y) if w.walls else np.inf)


@jit
def _all_gaps(w, out):
    """gaps of every active robot into out (3, B, N) m (+inf for inactive slots)."""
    w = state_of(w)
    out[:] = np.inf
    for b in range(w.active.shape[0]):
        for i in range(w.active.shape[1]):
            if w.active[b, i]:
                out[0, b, i], out[1, b, i], out[2, b, i] = gaps(w, b, i)


@jit
def _all_overlaps(w, out):
    """out (B, N) bool: robot overlaps a robot, an obstacle or a wall beyond w.tol."""
    w = state_of(w)
    for b in range(w.active.shape[0]):
        zx, zy = w.pose[b, :, 0].copy(), w.pose[b, :, 1].copy()
        for i in range(w.active.shape[1]):
            out[b, i] = _overlaps(w, zx, zy, b, i)


@dataclass
class World:
    """The physical state of B worlds (arrays written in place by `step`, never replaced:
    give new ones to a new World).

    pose (B, N, 3) m, m, rad; velocity (B, N, 2) commanded (v m/s, omega rad/s); radius (B, N) m;
    active (B, N) bool; obstacle_pos/vel (B, M, 2) m, m/s; obstacle_radius (B, M) m;
    obstacle_mask (B, M) bool; arena (B, 4) = (x_min, x_max, y_min, y_max) m, +-inf if unbounded;
    t (B,) s. touching (`Touch`): who touches whom now.

    Code that writes radius, obstacle_radius, obstacle_mask, obstacle_vel or arena outside
    `step` calls `invalidate()` (Simulation does on reset): the wall bounds are kept.
    """

    pose: np.ndarray
    velocity: np.ndarray
    radius: np.ndarray
    active: np.ndarray
    obstacle_pos: np.ndarray
    obstacle_vel: np.ndarray
    obstacle_radius: np.ndarray
    obstacle_mask: np.ndarray
    arena: np.ndarray
    t: np.ndarray

    def __post_init__(self):
        self.touch = Touch.zeros(*self.shape)
        self.invalidate()

    @property
    def shape(self):
        """(B, N, M): worlds, robot slots, obstacle slots."""
        return (*self.active.shape, self.obstacle_mask.shape[1])

    def invalidate(self):
        """Forget the kept wall bounds and kernel state (after writing radii, obstacles, arena)."""
        self._state = self._plain = None

    def kernel_state(self):
        """The `WorldState` of this world (the same object until `invalidate`)."""
        if self._state is None:
            lo = np.ascontiguousarray(self.arena[:, None, [0, 2]] + self.radius[..., None])
            hi = np.ascontiguousarray(self.arena[:, None, [1, 3]] - self.radius[..., None])
            self._moving = bool(self.obstacle_vel.any())
            self._state = WorldState(self.pose, self.velocity, self.t, self.radius, self.active, self.obstacle_pos,
                                     self.obstacle_vel, self.obstacle_radius, self.obstacle_mask, lo, hi,
                                     np.ascontiguousarray(self.arena, float), bool(np.isfinite(self.arena).any()), PROJECTION_PASSES, OVERLAP_TOL, CONTACT_GAP)
        return self._state

    def kernel_args(self):
        """`kernel_state()` as the `plain` tuple kernels called from Python take."""
        if self._state is None or self._plain is None:
            self._plain = plain(self.kernel_state())
        return self._plain

    @property
    def touching(self):
        """(B, N) bool: robot touches a robot, an obstacle or a wall now."""
        return self.touch.any

    def move_obstacles(self, dt):
        """Move the obstacles dt s along their velocities (the first part of a step)."""
        state = self.kernel_state()
        if self._moving:  # adding 0 * dt would change nothing
            self.obstacle_pos += self.obstacle_vel * dt
        return state

    def new_contacts(self):
        """Zeroed outputs of a step's contacts: (a `Touch`'s arrays as a plain tuple, event
        counts (B, N, 3) int64)."""
        (b, n), m = self.active.shape, self.obstacle_mask.shape[1]
        return _untouched(b, n, m), np.zeros((b, n, 3), np.int64)

    def step(self, controls, dt):
        """Advance every world by dt (s) under controls (B, N, 2) = (v m/s, omega rad/s).

        Inactive slots do not move. Returns the contact events that started this step, per
        robot: counts (B, N, 3) int64 of (other robots, obstacles, wall 0/1).
        """
        self.move_obstacles(dt)
        now, counts = self.new_contacts()
        step_world(self.kernel_args(), np.ascontiguousarray(controls, float), dt, tuple(self.touch), now, counts, 0,
                   self.shape[0])
        self.touch = Touch(*now)
        return counts

    def refresh_contacts(self):
        """Re-read who touches whom (after robots appear or vanish) without counting events."""
        self.touch = Touch.zeros(*self.shape)
        touch_now(self.kernel_args(), plain(self.touch))

    def overlaps(self):
        """Per-robot flag (B, N): overlaps a robot, an obstacle or a wall beyond rounding."""
        out = np.empty(self.active.shape, bool)
        _all_overlaps(self.kernel_args(), out)
        return out

    def min_gaps(self):
        """Smallest surface gaps (B, N) m of each active robot to another robot and to an obstacle
        (+inf where there is none, and for inactive slots)."""
        g = np.empty((3, *self.active.shape))
        _all_gaps(self.kernel_args(), g)
        return g[0], g[1]
