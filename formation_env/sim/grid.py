"""Neighbour queries in O(1) a body: a uniform grid (cell list) over the robots and obstacles of
each world (issue 23), shared by the contacts, the overlap projection, the gaps and the
observations, so that a step costs O(N) rather than O(N^2).

The grid of a world is rebuilt by `build` (a counting sort of the bodies by cell, O(N + M +
cells)): once a step, after the robots have moved along their arcs, and again only when a query
finds it stale (`stale`: a body joined or moved too far since). The cells cover the bounding box
of the bodies of that moment, so a world without walls needs no bounds; cells are squares of side
twice the largest robot radius (a robot's contacts then lie in the 3 x 3 cells around it), doubled
until there are at most `CELLS_PER_BODY` cells a body. A world of at most `SINGLE_CELL_BODIES`
robots and obstacles gets one cell: every query is then the all-pairs search, through the same code.

Queries are exact: they return a superset of the bodies that can matter (`gather`, `nearest`),
which the caller tests as the all-pairs code did, in the same arithmetic. Bodies may have moved
since the build by up to `Cells.slack` m (each axis), which every query widens by. Lengths in m.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .jit import jit

SINGLE_CELL_BODIES = 24  # robots + obstacles of a world up to which it gets one cell (all-pairs)
CELLS_PER_BODY = 4  # at most this many cells a body: a far-flung body cannot blow up the grid
STALE = 0.25  # a grid is rebuilt before a query once a body has moved this many cells since its build
MARGIN = 1e-6  # relative widening of every cell bound: rounding in the cell arithmetic never drops a body


class Grid(NamedTuple):
    """The grids of B worlds: frame (B, 4) = (x0, y0, cell side h, 1 / h) m, m, m, 1/m (nan: never
    built); shape (B, 2) int64 cells along x, y; reach (B, 2) m the largest radius of the robots,
    obstacles indexed; per kind (robots of N slots, obstacles of M): start (B, C + 2) int64 where
    each cell's bodies begin in items (B, J) int64 (cell by cell, by index within a cell), and at
    (B, J, 2) m where each body was indexed (nan: not indexed)."""

    frame: np.ndarray
    shape: np.ndarray
    reach: np.ndarray
    robot_start: np.ndarray
    robot_items: np.ndarray
    robot_at: np.ndarray
    obstacle_start: np.ndarray
    obstacle_items: np.ndarray
    obstacle_at: np.ndarray

    @classmethod
    def empty(cls, b, n, m):
        """Unbuilt grids for b worlds of n robot and m obstacle slots."""
        cells = CELLS_PER_BODY * (n + m) + 2
        return cls(np.full((b, 4), np.nan), np.ones((b, 2), np.int64), np.zeros((b, 2)),
                   np.zeros((b, cells), np.int64), np.zeros((b, n), np.int64), np.full((b, n, 2), np.nan),
                   np.zeros((b, cells), np.int64), np.zeros((b, m), np.int64), np.full((b, m, 2), np.nan))


class Cells(NamedTuple):
    """One kind of body of one world as the queries read it: the frame (x0, y0, h, inv = 1 / h,
    nx, ny), that kind's start and items, its bodies' current centres pos (J, >= 2) m, radius (J,)
    m and valid (J,) bool, reach: its largest indexed radius (m), slack: how far (m, per axis) any
    valid body is from where it was indexed."""

    x0: float
    y0: float
    h: float
    inv: float
    nx: int
    ny: int
    start: np.ndarray
    items: np.ndarray
    pos: np.ndarray
    radius: np.ndarray
    valid: np.ndarray
    reach: float
    slack: float


@jit
def _axis(v, origin, inv, n):
    """The cell (0..n-1) along one axis of coordinate v m, clamped to the grid (nan: 0)."""
    c = math.floor((v - origin) * inv)
    if not c >= 0.0:
        return 0
    return int(min(c, n - 1.0))


@jit
def _bounds(pos, radius, valid, box):
    """Widen box (x_lo, y_lo, x_hi, y_hi) m to the finite centres of the valid bodies; returns
    (how many, their largest radius m)."""
    count, reach = 0, 0.0
    for j in range(len(valid)):
        if valid[j] and math.isfinite(pos[j, 0]) and math.isfinite(pos[j, 1]):
            count += 1
            reach = max(reach, radius[j])
            box[0], box[1] = min(box[0], pos[j, 0]), min(box[1], pos[j, 1])
            box[2], box[3] = max(box[2], pos[j, 0]), max(box[3], pos[j, 1])
    return count, reach


@jit
def _fill(start, items, at, pos, valid, frame, nx, ny):
    """Counting sort of the valid finite bodies by cell into start, items (`Grid`); where each was
    indexed into at (nan for the others)."""
    x0, y0, inv = frame[0], frame[1], frame[3]
    start[:nx * ny + 2] = 0
    for j in range(len(valid)):
        at[j, 0] = at[j, 1] = np.nan
        if valid[j] and math.isfinite(pos[j, 0]) and math.isfinite(pos[j, 1]):
            at[j, 0], at[j, 1] = pos[j, 0], pos[j, 1]
            start[_axis(pos[j, 1], y0, inv, ny) * nx + _axis(pos[j, 0], x0, inv, nx) + 2] += 1
    for c in range(2, nx * ny + 2):
        start[c] += start[c - 1]
    for j in range(len(valid)):  # in index order: each cell lists its bodies by index
        if not math.isnan(at[j, 0]):
            c = _axis(at[j, 1], y0, inv, ny) * nx + _axis(at[j, 0], x0, inv, nx) + 1
            items[start[c]] = j
            start[c] += 1


@jit
def build(g, b, pose, radius, active, obstacle_pos, obstacle_radius, obstacle_mask):
    """Index world b of `Grid` g: the active robots at pose (N, >= 2) m, radius (N,) m, and the
    real obstacles at obstacle_pos (M, 2) m, obstacle_radius (M,) m (module docstring)."""
    box = np.array([np.inf, np.inf, -np.inf, -np.inf])
    n, g.reach[b, 0] = _bounds(pose, radius, active, box)
    m, g.reach[b, 1] = _bounds(obstacle_pos, obstacle_radius, obstacle_mask, box)
    if n + m == 0:
        box[:] = 0.0
    h = 2.0 * g.reach[b, 0] if g.reach[b, 0] > 0.0 else 1.0
    ex, ey = box[2] - box[0], box[3] - box[1]
    if n + m <= SINGLE_CELL_BODIES:
        h = max(h, ex, ey)
    while (math.floor(ex / h) + 1.0) * (math.floor(ey / h) + 1.0) > max(CELLS_PER_BODY * (n + m), 1):
        h *= 2.0
    nx, ny = int(math.floor(ex / h)) + 1, int(math.floor(ey / h)) + 1
    g.frame[b, 0], g.frame[b, 1], g.frame[b, 2], g.frame[b, 3] = box[0], box[1], h, 1.0 / h
    g.shape[b, 0], g.shape[b, 1] = nx, ny
    _fill(g.robot_start[b], g.robot_items[b], g.robot_at[b], pose, active, g.frame[b], nx, ny)
    _fill(g.obstacle_start[b], g.obstacle_items[b], g.obstacle_at[b], obstacle_pos, obstacle_mask, g.frame[b], nx, ny)


@jit
def _slack(at, pos, valid):
    """How far (m, per axis) the valid finite bodies at pos are from where they were indexed at;
    inf if one was not indexed."""
    slack = 0.0
    for j in range(len(valid)):
        if valid[j] and math.isfinite(pos[j, 0]) and math.isfinite(pos[j, 1]):
            if math.isnan(at[j, 0]):
                return np.inf
            slack = max(slack, abs(pos[j, 0] - at[j, 0]), abs(pos[j, 1] - at[j, 1]))
    return slack


@jit
def robot_cells(g, b, pos, radius, active):
    """The robots of world b as `Cells`, at centres pos (N, >= 2) m."""
    f = g.frame[b]
    return Cells(f[0], f[1], f[2], f[3], g.shape[b, 0], g.shape[b, 1], g.robot_start[b], g.robot_items[b], pos, radius,
                 active, g.reach[b, 0], _slack(g.robot_at[b], pos, active))


@jit
def obstacle_cells(g, b, pos, radius, mask):
    """The obstacles of world b as `Cells`, at centres pos (M, 2) m."""
    f = g.frame[b]
    return Cells(f[0], f[1], f[2], f[3], g.shape[b, 0], g.shape[b, 1], g.obstacle_start[b], g.obstacle_items[b], pos,
                 radius, mask, g.reach[b, 1], _slack(g.obstacle_at[b], pos, mask))


@jit
def stale(robots, obstacles):
    """Whether the grid of robots and obstacles (`Cells`) should be rebuilt before queries: never
    built, a body not indexed, or one moved more than `STALE` cells since."""
    return not max(robots.slack, obstacles.slack) <= STALE * robots.h


@jit
def _box(c, x_lo, x_hi, y_lo, y_hi, out, count):
    """Append to out from count the valid bodies of `Cells` c in the cells x_lo..x_hi, y_lo..y_hi
    that exist; returns the new count."""
    for cy in range(max(y_lo, 0), min(y_hi, c.ny - 1) + 1):
        row = cy * c.nx
        for cx in range(max(x_lo, 0), min(x_hi, c.nx - 1) + 1):
            for t in range(c.start[row + cx], c.start[row + cx + 1]):
                j = c.items[t]
                if c.valid[j]:
                    out[count] = j
                    count += 1
    return count


@jit
def gather(c, x, y, reach, out):
    """Every valid body of `Cells` c whose centre may be within reach m of (x, y) (and some
    farther), into out; returns how many."""
    pad = (reach + c.slack) * (1.0 + MARGIN) + MARGIN * c.h
    return _box(c, _axis(x - pad, c.x0, c.inv, c.nx), _axis(x + pad, c.x0, c.inv, c.nx),
                _axis(y - pad, c.y0, c.inv, c.ny), _axis(y + pad, c.y0, c.inv, c.ny), out, 0)


@jit
def _ring(c, cx, cy, s, out, count):
    """Append the bodies of the cells at Chebyshev distance s from cell (cx, cy) (`_box`)."""
    if s == 0:
        return _box(c, cx, cx, cy, cy, out, count)
    count = _box(c, cx - s, cx + s, cy - s, cy - s, out, count)
    count = _box(c, cx - s, cx + s, cy + s, cy + s, out, count)
    count = _box(c, cx - s, cx - s, cy - s + 1, cy + s - 1, out, count)
    return _box(c, cx + s, cx + s, cy - s + 1, cy + s - 1, out, count)


@jit
def _keep(best, k, g):
    """Insert g into best[:k], sorted ascending, dropping its largest."""
    if not g < best[k - 1]:
        return
    t = k - 1
    while t > 0 and best[t - 1] > g:
        best[t] = best[t - 1]
        t -= 1
    best[t] = g


@jit
def nearest(c, x, y, r, skip, k, limit, out, gap, best):
    """The candidates for the k >= 1 nearest valid bodies of `Cells` c (body `skip` left out) to
    the circle of centre (x, y) m and radius r m by surface gap |centre - (x, y)| - (r + radius) m,
    those above limit m left out: their indices into out and gaps into gap; returns how many.
    Every body with a gap <= limit that is among the k nearest (ties to the lower index) is
    there. best: scratch (>= k,). Searches ring by ring of cells until no farther cell can hold a
    body nearer than the k-th found."""
    cx, cy = _axis(x, c.x0, c.inv, c.nx), _axis(y, c.y0, c.inv, c.ny)
    k = min(k, len(best))  # more than there are bodies: all of them
    best[:k] = np.inf
    count = 0
    for s in range(max(cx, c.nx - 1 - cx, cy, c.ny - 1 - cy) + 1):
        kept = count
        for t in range(count, _ring(c, cx, cy, s, out, count)):
            j = out[t]
            ox, oy = x - c.pos[j, 0], y - c.pos[j, 1]
            g = math.sqrt(ox * ox + oy * oy) - (r + c.radius[j])
            if j != skip and g <= limit:
                out[kept], gap[kept] = j, g
                kept += 1
                _keep(best, k, g)
        count = kept
        # bodies of the rings past s lie more than s cells away along an axis (less the slack)
        if s * c.h * (1.0 - MARGIN) - c.slack - r - c.reach > min(best[k - 1], limit):
            break
    return count
