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

from .grid import (SINGLE_CELL_BODIES, Grid, every, every_within, gather, index, measure, nearest, obstacle_cells,
                   one_cell, reach_of, refresh, robot_cells, slack_of, unpack)
from .jit import arc, inline, jit, plain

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
    tol (m, overlap allowance), gap (m, contact distance). The neighbour `grid.Grid` travels
    beside it: every array a kernel's argument group holds costs each call that takes it."""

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
    robot-wall, any (B, N) robot touches something; all bool, views of packed flags (`touch_of`)."""

    rr: np.ndarray
    ro: np.ndarray
    rw: np.ndarray
    any: np.ndarray


@jit
def state_of(w):
    """w (a `WorldState` or its `plain` tuple) as a `WorldState`."""
    return WorldState(*w)


@jit
def grid_of(packed):
    """The `grid.Grid` of its packed form (`World.kernel_args`, `grid.unpack`)."""
    return unpack(packed)


@jit
def touch_of(flags):
    """The `Touch` (views) of packed flags (B, N, N + M + 2) bool: rr, ro, rw and any side by
    side on the last axis, one array for a kernel call to take (each array a call takes costs it)."""
    n, m = flags.shape[1], flags.shape[2] - flags.shape[1] - 2
    return Touch(flags[:, :, :n], flags[:, :, n:n + m], flags[:, :, n + m], flags[:, :, n + m + 1])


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


@inline
def neighbours(w, g):
    """(robots, obstacles): the `grid.Cells` of every world of `WorldState` w in `grid.Grid` g,
    made once a kernel call (whole arrays: the queries take the world index)."""
    return (robot_cells(g, w.pose, w.radius, w.active),
            obstacle_cells(g, w.obstacle_pos, w.obstacle_radius, w.obstacle_mask))


@jit
def neighbour_scratch(w):
    """Scratch of the neighbour queries: (found (N + M + 1,) int64 body indices, gap (N + M + 1,)
    m, best (N + M + 1,) m)."""
    size = w.active.shape[1] + w.obstacle_radius.shape[1] + 1
    return np.empty(size, np.int64), np.empty(size), np.empty(size)


_EVERY = np.zeros(0, np.bool_)  # `_touching`'s `only` for every robot


@jit
def _touching(w, robots, obstacles, gap, now, found, hit, over, first, stop, only):
    """OR into now (`Touch`, and its any) the pairs of worlds first..stop-1 whose overlap depth
    r_i + r_j - |z_i - z_j| (or the wall depth) exceeds -gap m: both robots active, i != j; robot
    active and obstacle real; an active robot and the arena. Sets hit[b] (B,) bool: world b has
    such a pair, and over[b]: one of them has a depth > 0. robots, obstacles: `neighbours`,
    indexed this step; found: `neighbour_scratch`'s; only (N,) bool: the robots to look from
    (a pair is found from its lower robot: both must be in it), or empty (`_EVERY`) for all."""
    measure(robots, first, stop)
    for b in range(first, stop):
        hit[b] = over[b] = False
        for i in range(w.active.shape[1]):
            if not w.active[b, i] or (only.shape[0] and not only[i]):
                continue
            x, y, r = w.pose[b, i, 0], w.pose[b, i, 1], w.radius[b, i]
            near = every(robots, b, found) if one_cell(robots, b) else gather(
                robots, b, x, y, r + reach_of(robots, b) + gap, found)
            for t in range(near):
                j = found[t]
                if j > i:
                    dx, dy = x - w.pose[b, j, 0], y - w.pose[b, j, 1]
                    d2, reach = dx * dx + dy * dy, r + w.radius[b, j]
                    if _near(d2, reach + gap) and reach - math.sqrt(d2) > -gap:
                        now.rr[b, i, j] = now.rr[b, j, i] = now.any[b, i] = now.any[b, j] = hit[b] = True
                        over[b] |= reach - math.sqrt(d2) > 0.0
            near = every(obstacles, b, found) if one_cell(obstacles, b) else gather(
                obstacles, b, x, y, r + reach_of(obstacles, b) + gap, found)
            for t in range(near):
                j = found[t]
                dx, dy = x - w.obstacle_pos[b, j, 0], y - w.obstacle_pos[b, j, 1]
                d2, reach = dx * dx + dy * dy, r + w.obstacle_radius[b, j]
                if _near(d2, reach + gap) and reach - math.sqrt(d2) > -gap:
                    now.ro[b, i, j] = now.any[b, i] = hit[b] = True
                    over[b] |= reach - math.sqrt(d2) > 0.0
            if w.walls:
                depth = _wall_depth(w, b, i, x, y)
                if depth > -gap:
                    now.rw[b, i] = now.any[b, i] = hit[b] = True
                    over[b] |= depth > 0.0


@jit
def _clear(now, b):
    """Unset every flag of world b in now (`Touch`)."""
    now.rr[b] = False
    now.ro[b] = False
    now.rw[b] = False
    now.any[b] = False


@jit
def _events(w, robots, obstacles, now, was, counts, found, touched, first, stop):
    """Contact events of worlds first..stop-1 with touched[b] (B,) bool that started now: counts
    (B, N, 3) int64 (zeroed) = (robots, obstacles, wall 0/1) of the flags set in now and not in
    was (`Touch`). The flags were set where the robots are or where they were indexed this step
    (attempted overlaps): the robots' slack widens the search for obstacles."""
    measure(robots, first, stop)
    for b in range(first, stop):
        if not touched[b]:
            continue
        for i in range(w.active.shape[1]):
            if not now.any[b, i]:
                continue
            x, y, r = w.pose[b, i, 0], w.pose[b, i, 1], w.radius[b, i]
            near = every(robots, b, found) if one_cell(robots, b) else gather(
                robots, b, x, y, r + reach_of(robots, b) + w.gap, found)
            for t in range(near):
                counts[b, i, 0] += now.rr[b, i, found[t]] and not was.rr[b, i, found[t]]
            near = every(obstacles, b, found) if one_cell(obstacles, b) else gather(
                obstacles, b, x, y, r + reach_of(obstacles, b) + w.gap + slack_of(robots, b), found)
            for t in range(near):
                counts[b, i, 1] += now.ro[b, i, found[t]] and not was.ro[b, i, found[t]]
            if now.rw[b, i]:
                counts[b, i, 2] = not was.rw[b, i]


@inline
def _overlaps(w, robots, obstacles, found, b, i):
    """Whether robot i of world b overlaps a robot, an obstacle or a wall by more than w.tol m;
    robots, obstacles: `neighbours`, fit for queries."""
    if not w.active[b, i]:
        return False
    x, y, r = w.pose[b, i, 0], w.pose[b, i, 1], w.radius[b, i]
    near = every(robots, b, found) if one_cell(robots, b) else gather(robots, b, x, y, r + reach_of(robots, b),
                                                                      found)
    for t in range(near):
        j = found[t]
        dx, dy = x - w.pose[b, j, 0], y - w.pose[b, j, 1]
        if j != i and (r + w.radius[b, j]) - math.sqrt(dx * dx + dy * dy) > w.tol:
            return True
    near = every(obstacles, b, found) if one_cell(obstacles, b) else gather(
        obstacles, b, x, y, r + reach_of(obstacles, b), found)
    for t in range(near):
        j = found[t]
        dx, dy = x - w.obstacle_pos[b, j, 0], y - w.obstacle_pos[b, j, 1]
        if (r + w.obstacle_radius[b, j]) - math.sqrt(dx * dx + dy * dy) > w.tol:
            return True
    return w.walls and _wall_depth(w, b, i, x, y) > w.tol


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


@inline
def _pushes(c, b, x, y, r, skip, found):
    """(any, px, py): the sum of the pushes (`_push`) of the bodies of world b of `grid.Cells` c
    (body skip left out) on a robot of radius r m at (x, y) m, in increasing body index; a pair
    of robots is pushed apart along (lower index - higher index), as from the lower's side."""
    hits = 0
    pos, radius = c.pos, c.radius
    near = every(c, b, found) if one_cell(c, b) else gather(c, b, x, y, r + reach_of(c, b), found)
    for t in range(near):
        j = found[t]
        if j != skip and _push(x - pos[b, j, 0], y - pos[b, j, 1], r + radius[b, j])[0]:
            found[hits] = j
            hits += 1
    for t in range(1, hits):  # the all-pairs order: a float sum depends on it
        j, u = found[t], t
        while u > 0 and found[u - 1] > j:
            found[u] = found[u - 1]
            u -= 1
        found[u] = j
    px = py = 0.0
    for t in range(hits):
        j = found[t]
        if j < skip:
            _, dx, dy = _push(pos[b, j, 0] - x, pos[b, j, 1] - y, radius[b, j] + r)
            px, py = px - dx, py - dy
        else:
            _, dx, dy = _push(x - pos[b, j, 0], y - pos[b, j, 1], r + radius[b, j])
            px, py = px + dx, py + dy
    return hits > 0, px, py


@jit
def _project(w, robots, obstacles, move, found, b, marks):
    """One Jacobi pass of world b on its robots' centres, in place, with scratch move (N, 2):
    obstacles push robots out (the robot takes the whole correction), then robots push each
    other apart (half each; coincident centres: +x for the lower index), then walls clip.
    Pushes are looked for only from the robots in marks[0] (N,) bool, which must hold every
    robot that overlaps a body (any other gets none); the robots pushed or clipped are set in
    marks[1]. Returns whether anything moved."""
    n = w.active.shape[1]
    busy = False
    for i in range(n):
        if marks[0, i] and w.active[b, i]:
            hit, px, py = _pushes(obstacles, b, w.pose[b, i, 0], w.pose[b, i, 1], w.radius[b, i], -1, found)
            busy |= hit
            marks[1, i] |= hit
            w.pose[b, i, 0] += px
            w.pose[b, i, 1] += py
    measure(robots, b, b + 1)
    if busy:  # robots the obstacles pushed may now overlap robots that did not
        _mark_near(w, robots, marks, found, b)
    for i in range(n):
        if marks[0, i] and w.active[b, i]:
            hit, move[i, 0], move[i, 1] = _pushes(robots, b, w.pose[b, i, 0], w.pose[b, i, 1], w.radius[b, i], i,
                                                  found)
            busy |= hit
            marks[1, i] |= hit
    for i in range(n):
        x, y = w.pose[b, i, 0] + 0.5 * move[i, 0], w.pose[b, i, 1] + 0.5 * move[i, 1]
        if w.walls:
            cx, cy = min(max(x, w.lo[b, i, 0]), w.hi[b, i, 0]), min(max(y, w.lo[b, i, 1]), w.hi[b, i, 1])
            clipped = cx != x or cy != y
            busy |= clipped
            marks[1, i] |= clipped
            x, y = cx, cy
        w.pose[b, i, 0], w.pose[b, i, 1] = x, y
    move[:] = 0.0
    return busy


@jit
def _mark_near(w, robots, marks, found, b):
    """Set in marks[0] the robots of world b in marks[1] (N,) bool (those that moved) and every
    robot they may now touch (robots: fit for queries). After a move only a pair with a robot
    that moved can have come to overlap."""
    for i in range(w.active.shape[1]):
        if marks[1, i]:
            marks[0, i] = True
            x, y, r = w.pose[b, i, 0], w.pose[b, i, 1], w.radius[b, i]
            near = every(robots, b, found) if one_cell(robots, b) else gather(robots, b, x, y, r + reach_of(robots, b),
                                                                              found)
            for t in range(near):
                marks[0, found[t]] = True


@jit
def _spread(w, robots, marks, found, b):
    """marks[0] := the robots of world b in marks[1] and those they may now touch (`_mark_near`):
    all a pass or a round must look from; marks[1] cleared."""
    marks[0, :] = False
    measure(robots, b, b + 1)
    _mark_near(w, robots, marks, found, b)
    marks[1, :] = False


@jit
def _resolve(w, robots, obstacles, start, move, found, b, marks):
    """Resolve the overlaps of world b in place on its poses: Jacobi projection passes until one
    moves nothing, then robots still overlapping by more than w.tol go back to their start
    (N, 2) m, round after round until none does (each round puts back at least one more robot).
    move: scratch (N, 2); marks (2, N) bool: in marks[0] every robot that overlaps a body
    (`_project`), marks[1] clear. Each pass and round looks only from the robots the one before
    moved and their neighbours (`_spread`): the same result as looking from every robot."""
    n = w.active.shape[1]
    move[:] = 0.0
    busy = True
    for p in range(w.passes):
        if p:
            _spread(w, robots, marks, found, b)
        busy = _project(w, robots, obstacles, move, found, b, marks)
        if not busy:
            break
    while busy:
        busy = False
        _spread(w, robots, marks, found, b)
        for i in range(n):
            away = w.pose[b, i, 0] != start[i, 0] or w.pose[b, i, 1] != start[i, 1]
            if marks[0, i] and away and _overlaps(w, robots, obstacles, found, b, i):
                marks[1, i] = True  # put back after this round's tests
                busy = True
        for i in range(n):
            if marks[1, i]:
                w.pose[b, i, 0], w.pose[b, i, 1] = start[i, 0], start[i, 1]


@jit
def advance(w, g, controls, dt, was, now, counts, first, stop):
    """Worlds first..stop-1 of `WorldState` w one dt s on: integrate controls (B, N, 2) = (v m/s,
    omega rad/s), index the neighbours into `grid.Grid` g, resolve the attempted overlaps, flag
    the contacts (depth > -w.gap) into now (`Touch`, zeroed) and count into counts (B, N, 3)
    int64 (zeroed) those not in was. Attempted overlaps count as contacts even when resolved
    away. Obstacles have moved before this."""
    n = w.active.shape[1]
    scratch, flags = np.empty((stop - first + 1, n, 2)), np.empty((2, stop), np.bool_)  # one allocation each
    start, move, touch, clash = scratch[1:], scratch[0], flags[0], flags[1]
    found = neighbour_scratch(w)[0]
    robots, obstacles = neighbours(w, g)
    for b in range(first, stop):
        w.t[b] += dt
        for i in range(n):
            start[b - first, i, 0], start[b - first, i, 1] = w.pose[b, i, 0], w.pose[b, i, 1]
        _integrate(w, controls, dt, b)
    index(robots, first, stop)
    index(obstacles, first, stop)
    _touching(w, robots, obstacles, w.gap, now, found, touch, clash, first, stop, _EVERY)
    for b in range(first, stop):
        if clash[b]:  # the attempted overlaps alone, then the contacts where the robots end up
            marks = np.zeros((2, n), np.bool_)
            marks[0] = now.any[b]  # both robots of a pair that overlaps are in contact
            _clear(now, b)
            _touching(w, robots, obstacles, 0.0, now, found, touch, clash, b, b + 1, marks[0])
            marks[0] = now.any[b]
            _resolve(w, robots, obstacles, start[b - first], move, found, b, marks)
            _touching(w, robots, obstacles, w.gap, now, found, touch, clash, b, b + 1, _EVERY)
            touch[b] = True
    _events(w, robots, obstacles, now, was, counts, found, touch, first, stop)


@jit
def step_world(w, controls, dt, was, now, counts, first, stop):
    """`advance`, called from Python: w (`World.kernel_args`), was and now packed (`touch_of`)."""
    advance(state_of(w[0]), grid_of(w[1]), controls, dt, touch_of(was), touch_of(now), counts, first, stop)


@jit
def touch_now(w, now):
    """Who touches whom (now: packed flags, zeroed) in every world of w, without counting events."""
    w, g, now = state_of(w[0]), grid_of(w[1]), touch_of(now)
    robots, obstacles = neighbours(w, g)
    b = w.active.shape[0]
    index(robots, 0, b)
    index(obstacles, 0, b)
    _touching(w, robots, obstacles, w.gap, now, neighbour_scratch(w)[0], np.empty(b, np.bool_), np.empty(b, np.bool_),
              0, b, _EVERY)


@jit
def gaps(w, robots, obstacles, scratch, out, first, stop):
    """Smallest surface gaps (m) of every active robot of worlds first..stop-1 to another active
    robot, an obstacle and a wall into out (3, B, N) (+inf where there is none, and for inactive
    slots). robots, obstacles: `neighbours` (refreshed here: `grid.refresh`); scratch:
    `neighbour_scratch(w)`."""
    found, gap, best = scratch
    refresh(robots, first, stop)
    refresh(obstacles, first, stop)
    for b in range(first, stop):
        for i in range(w.active.shape[1]):
            out[0, b, i] = out[1, b, i] = out[2, b, i] = np.inf
            if not w.active[b, i]:
                continue
            x, y, r = w.pose[b, i, 0], w.pose[b, i, 1], w.radius[b, i]
            near = every_within(robots, b, x, y, r, i, np.inf, found, gap) if one_cell(robots, b) else nearest(
                robots, b, x, y, r, i, 1, np.inf, found, gap, best)
            for t in range(near):
                out[0, b, i] = min(out[0, b, i], gap[t])
            near = every_within(obstacles, b, x, y, r, -1, np.inf, found, gap) if one_cell(obstacles, b) else nearest(
                obstacles, b, x, y, r, -1, 1, np.inf, found, gap, best)
            for t in range(near):
                out[1, b, i] = min(out[1, b, i], gap[t])
            if w.walls:
                out[2, b, i] = -_wall_depth(w, b, i, x, y)


@jit
def _all_gaps(w, out):
    """gaps of every active robot into out (3, B, N) m (+inf for inactive slots)."""
    w, g = state_of(w[0]), grid_of(w[1])
    robots, obstacles = neighbours(w, g)
    gaps(w, robots, obstacles, neighbour_scratch(w), out, 0, w.active.shape[0])


@jit
def _all_overlaps(w, out):
    """out (B, N) bool: robot overlaps a robot, an obstacle or a wall beyond w.tol."""
    w, g = state_of(w[0]), grid_of(w[1])
    found = neighbour_scratch(w)[0]
    robots, obstacles = neighbours(w, g)
    refresh(robots, 0, w.active.shape[0])
    refresh(obstacles, 0, w.active.shape[0])
    for b in range(w.active.shape[0]):
        for i in range(w.active.shape[1]):
            out[b, i] = _overlaps(w, robots, obstacles, found, b, i)


@dataclass
class World:
    """The physical state of B worlds (arrays written in place by `step`, never replaced:
    give new ones to a new World).

    pose (B, N, 3) m, m, rad; velocity (B, N, 2) commanded (v m/s, omega rad/s); radius (B, N) m;
    active (B, N) bool; obstacle_pos/vel (B, M, 2) m, m/s; obstacle_radius (B, M) m;
    obstacle_mask (B, M) bool; arena (B, 4) = (x_min, x_max, y_min, y_max) m, +-inf if unbounded;
    t (B,) s. contact_flags (B, N, N + M + 2) bool (`touch_of`): who touches whom now.

    Code that writes radius, obstacle_radius, obstacle_mask, obstacle_vel or arena outside
    `step` calls `invalidate()` (Simulation does on reset): the wall bounds are kept.
    single_cell: the most robots (or obstacles) a world indexes in one cell (`grid.Grid.empty`):
    0 always indexes the fine grid, a huge number always one cell (the all-pairs search), which
    is how the tests compare the two.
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
    single_cell = SINGLE_CELL_BODIES  # a setting of the class, not a field: tests switch it for all worlds

    def __post_init__(self):
        b, n, m = self.shape
        self._fresh = (b, n, n + m + 2), (b, n, 3)  # the shapes of `new_contacts`: fixed, as the arrays are
        self.contact_flags = np.zeros(self._fresh[0], bool)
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
            self._grid, self._packed = Grid.empty(*self.shape, self.single_cell)
        return self._state

    def kernel_grid(self):
        """The neighbour `grid.Grid` of this world (the same object until `invalidate`)."""
        self.kernel_state()
        return self._grid

    def kernel_args(self):
        """(`kernel_state()` as a `plain` tuple, the packed `kernel_grid()` (`grid.unpack`)): what kernels called from Python take."""
        if self._state is None or self._plain is None:
            self._plain = plain(self.kernel_state()), self._packed
        return self._plain

    @property
    def touch(self):
        """The `Touch` of `contact_flags` (views): who touches whom now."""
        return touch_of(self.contact_flags)

    @property
    def touching(self):
        """(B, N) bool: robot touches a robot, an obstacle or a wall now."""
        return self.contact_flags[:, :, -1]

    def move_obstacles(self, dt):
        """Move the obstacles dt s along their velocities (a step's first part); returns `kernel_args()`."""
        args = self.kernel_args()  # and `_moving` with it
        if self._moving:  # adding 0 * dt would change nothing
            self.obstacle_pos += self.obstacle_vel * dt
        return args

    def new_contacts(self):
        """Zeroed outputs of a step's contacts: (packed flags (`touch_of`), event counts (B, N, 3)
        int64)."""
        flags, counts = self._fresh
        return np.zeros(flags, bool), np.zeros(counts, np.int64)

    def step(self, controls, dt):
        """Advance every world by dt (s) under controls (B, N, 2) = (v m/s, omega rad/s).

        Inactive slots do not move. Returns the contact events that started this step, per
        robot: counts (B, N, 3) int64 of (other robots, obstacles, wall 0/1).
        """
        args = self.move_obstacles(dt)
        now, counts = self.new_contacts()
        step_world(args, np.ascontiguousarray(controls, float), dt, self.contact_flags, now, counts, 0,
                   self.shape[0])
        self.contact_flags = now
        return counts

    def refresh_contacts(self):
        """Re-read who touches whom (after robots appear or vanish) without counting events."""
        self.contact_flags = np.zeros(self._fresh[0], bool)
        touch_now(self.kernel_args(), self.contact_flags)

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
