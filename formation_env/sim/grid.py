"""Neighbour queries in O(1) a body: a uniform grid (cell list) over the robots and obstacles of
each world (issue 23), shared by the contacts, the overlap projection, the gaps and the
observations, so that a step costs O(N) rather than O(N^2).

The grids of a world (one for its robots, one for its obstacles) are rebuilt by `build` (a
counting sort of the bodies by cell, O(N + M + cells)): once a step, after the robots have moved
along their arcs, and again only when a query finds them stale (`stale`: a body joined or moved
too far since). Each grid covers the bounding box of its bodies of that moment, so a world without
walls needs no bounds; its cells are squares of side twice its largest radius (a robot's contacts
with robots then lie in the 3 x 3 cells around it), doubled until there are at most
`CELLS_PER_BODY` cells a body. A kind with at most `SINGLE_CELL_BODIES` bodies in a world gets one
cell: its queries are then the all-pairs search, through the same code (a world of 4 robots pays
no more than that; tests compare the fine grid with the one-cell one).

Queries are exact: they return a superset of the bodies that can matter (`gather`, `nearest`),
which the caller tests as the all-pairs code did, in the same arithmetic. Bodies may have moved
since the build by up to `Cells.slack` m (each axis), which every query widens by. Lengths in m.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .jit import inline

SINGLE_CELL_BODIES = 24  # robots + obstacles of a world up to which it gets one cell (all-pairs)
CELLS_PER_BODY = 4  # at most this many cells a body: a far-flung body cannot blow up the grid
STALE = 0.25  # a grid is rebuilt before a query once a body has moved this many cells since its build
MARGIN = 1e-6  # relative widening of every cell bound: rounding in the cell arithmetic never drops a body


class Grid(NamedTuple):
    """The grids of B worlds, per kind (0: robots of N slots, 1: obstacles of M): frame (B, 2, 4)
    = (x0, y0, cell side h, 1 / h) m, m, m, 1/m (nan: never built); shape (B, 2, 2) int64 cells
    along x, y; reach (B, 2) m the largest radius indexed; count (B, 2) int64 bodies indexed;
    single (1,) int64 the most bodies of a kind that get one cell (`SINGLE_CELL_BODIES`); start
    (B, C + 2) int64 where each cell's bodies begin in items (B, J) int64 (cell by cell, by index
    within a cell), and at (B, J, 2) m where each body was indexed (nan: not indexed)."""

    frame: np.ndarray
    shape: np.ndarray
    reach: np.ndarray
    count: np.ndarray
    single: np.ndarray
    robot_start: np.ndarray
    robot_items: np.ndarray
    robot_at: np.ndarray
    obstacle_start: np.ndarray
    obstacle_items: np.ndarray
    obstacle_at: np.ndarray

    @classmethod
    def empty(cls, b, n, m, single=SINGLE_CELL_BODIES):
        """Unbuilt grids for b worlds of n robot and m obstacle slots; single: the most bodies of
        a kind that get one cell (0: always the fine grid; > n + m: always one cell)."""
        return cls(np.full((b, 2, 4), np.nan), np.ones((b, 2, 2), np.int64), np.zeros((b, 2)),
                   np.zeros((b, 2), np.int64), np.array([single], np.int64),
                   np.zeros((b, CELLS_PER_BODY * n + 2), np.int64), np.zeros((b, n), np.int64),
                   np.full((b, n, 2), np.nan), np.zeros((b, CELLS_PER_BODY * m + 2), np.int64),
                   np.zeros((b, m), np.int64), np.full((b, m, 2), np.nan))


class Cells(NamedTuple):
    """One kind of body of one world as the queries read it: the frame (x0, y0, h, inv = 1 / h,
    nx, ny), that kind's start and items, its bodies' current centres pos (J, >= 2) m, radius (J,)
    m and valid (J,) bool, reach: its largest indexed radius (m), count: how many are indexed, slack:
    how far (m, per axis) any valid body is from where it was indexed."""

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
    count: int
    slack: float


@inline
def _axis(v, origin, inv, n):
    """The cell (0..n-1) along one axis of coordinate v m, clamped to the grid (nan: 0)."""
    c = math.floor((v - origin) * inv)
    if not c >= 0.0:
        return 0
    return int(min(c, n - 1.0))


@inline
def _bounds(pos, radius, valid):
    """(how many, largest radius m, x_lo, y_lo, x_hi, y_hi m) of the valid bodies with finite
    centres: their number, radius and bounding box (0 without any)."""
    count, reach, x_lo, y_lo, x_hi, y_hi = 0, 0.0, np.inf, np.inf, -np.inf, -np.inf
    for j in range(len(valid)):
        if valid[j] and math.isfinite(pos[j, 0]) and math.isfinite(pos[j, 1]):
            count += 1
            reach = max(reach, radius[j])
            x_lo, y_lo, x_hi, y_hi = min(x_lo, pos[j, 0]), min(y_lo, pos[j, 1]), max(x_hi, pos[j, 0]), max(y_hi, pos[j, 1])
    if count == 0:
        return 0, 0.0, 0.0, 0.0, 0.0, 0.0
    return count, reach, x_lo, y_lo, x_hi, y_hi


@inline
def _fill(start, items, at, pos, valid, frame, nx, ny):
    """Counting sort of the valid finite bodies by cell into start, items (`Grid`); where each was
    indexed into at (nan for the others)."""
    x0, y0, inv = frame[0], frame[1], frame[3]
    for c in range(nx * ny + 2):
        start[c] = 0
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


@inline
def _index(g, b, kind, pos, radius, valid, start, items, at):
    """Index the bodies of one kind (0 robots, 1 obstacles) of world b of `Grid` g: centres pos
    (J, >= 2) m, radius (J,) m, valid (J,) bool; start, items, at: that kind's arrays of world b."""
    if len(valid) <= g.single[0]:  # one cell of every slot, which `_cells` stands for unbuilt
        return
    count, reach, x_lo, y_lo, x_hi, y_hi = _bounds(pos, radius, valid)
    h = 2.0 * reach if reach > 0.0 else 1.0
    ex, ey = x_hi - x_lo, y_hi - y_lo
    if count <= g.single[0]:  # one cell, the bodies on its far sides clamped into it
        h, nx, ny = max(h, ex, ey), 1, 1
    else:
        while (math.floor(ex / h) + 1.0) * (math.floor(ey / h) + 1.0) > CELLS_PER_BODY * count:
            h *= 2.0
        nx, ny = int(math.floor(ex / h)) + 1, int(math.floor(ey / h)) + 1
    f = g.frame[b, kind]
    f[0], f[1], f[2], f[3] = x_lo, y_lo, h, 1.0 / h
    g.shape[b, kind, 0], g.shape[b, kind, 1], g.reach[b, kind], g.count[b, kind] = nx, ny, reach, count
    _fill(start, items, at, pos, valid, f, nx, ny)


@inline
def build(g, b, pose, radius, active, obstacle_pos, obstacle_radius, obstacle_mask):
    """Index world b of `Grid` g: the active robots at pose (N, >= 2) m, radius (N,) m, and the
    real obstacles at obstacle_pos (M, 2) m, obstacle_radius (M,) m (module docstring)."""
    _index(g, b, 0, pose, radius, active, g.robot_start[b], g.robot_items[b], g.robot_at[b])
    _index(g, b, 1, obstacle_pos, obstacle_radius, obstacle_mask, g.obstacle_start[b], g.obstacle_items[b],
           g.obstacle_at[b])


@inline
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


@inline
def _cells(g, b, kind, pos, radius, valid):
    """One kind (0 robots, 1 obstacles) of world b of `Grid` g as `Cells`, at centres pos (J, >= 2)
    m. At most g.single slots: the one cell of them all, never built (no frame, no sort, nothing
    moved: its queries run over the slots in order, and read none of its arrays, views of which
    cost reference counts)."""
    if len(valid) <= g.single[0]:
        return Cells(0.0, 0.0, np.inf, 0.0, 1, 1, g.single, g.single, pos, radius, valid, 0.0, len(valid), 0.0)
    f, shape = g.frame[b, kind], g.shape[b, kind]
    start, items, at = ((g.robot_start[b], g.robot_items[b], g.robot_at[b]) if kind == 0 else
                        (g.obstacle_start[b], g.obstacle_items[b], g.obstacle_at[b]))
    return Cells(f[0], f[1], f[2], f[3], shape[0], shape[1], start, items, pos, radius, valid, g.reach[b, kind],
                 g.count[b, kind], _slack(at, pos, valid))


@inline
def robot_cells(g, b, pos, radius, active):
    """The robots of world b as `Cells`, at centres pos (N, >= 2) m."""
    return _cells(g, b, 0, pos, radius, active)


@inline
def obstacle_cells(g, b, pos, radius, mask):
    """The obstacles of world b as `Cells`, at centres pos (M, 2) m."""
    return _cells(g, b, 1, pos, radius, mask)


@inline
def stale(robots, obstacles):
    """Whether the grid of robots and obstacles (`Cells`) should be rebuilt before queries: never
    built, a body not indexed, or one moved more than `STALE` cells since."""
    return not (robots.slack <= STALE * robots.h and obstacles.slack <= STALE * obstacles.h)


@inline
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


@inline
def gather(c, x, y, reach, out):
    """Every valid body of `Cells` c whose centre may be within reach m of (x, y) (and some
    farther), into out; returns how many."""
    if c.nx * c.ny == 1:  # one cell: every valid body, in index order as the cell lists them
        count, valid = 0, c.valid
        for j in range(len(valid)):
            if valid[j]:
                out[count] = j
                count += 1
        return count
    pad = (reach + c.slack) * (1.0 + MARGIN) + MARGIN * c.h
    return _box(c, _axis(x - pad, c.x0, c.inv, c.nx), _axis(x + pad, c.x0, c.inv, c.nx),
                _axis(y - pad, c.y0, c.inv, c.ny), _axis(y + pad, c.y0, c.inv, c.ny), out, 0)


@inline
def _ring(c, cx, cy, s, out, count):
    """Append the bodies of the cells at Chebyshev distance s from cell (cx, cy) (`_box`)."""
    if s == 0:
        return _box(c, cx, cx, cy, cy, out, count)
    count = _box(c, cx - s, cx + s, cy - s, cy - s, out, count)
    count = _box(c, cx - s, cx + s, cy + s, cy + s, out, count)
    count = _box(c, cx - s, cx - s, cy - s + 1, cy + s - 1, out, count)
    return _box(c, cx + s, cx + s, cy - s + 1, cy + s - 1, out, count)


@inline
def _keep(best, k, g):
    """Insert g into best[:k], sorted ascending, dropping its largest."""
    if not g < best[k - 1]:
        return
    t = k - 1
    while t > 0 and best[t - 1] > g:
        best[t] = best[t - 1]
        t -= 1
    best[t] = g


@inline
def _edge(c, x, y, cx, cy):
    """How far (m, >= 0) the point (x, y) lies inside its cell (cx, cy) of `Cells` c: the
    distance to the cell's nearest side (0 if it is off the grid)."""
    fx, fy = x - (c.x0 + cx * c.h), y - (c.y0 + cy * c.h)
    return max(min(min(fx, c.h - fx), min(fy, c.h - fy)), 0.0)


@inline
def _gap(c, j, x, y, r):
    """Surface gap (m) of body j of `Cells` c to the circle of centre (x, y) m and radius r m, in
    the all-pairs code's arithmetic."""
    ox, oy = x - c.pos[j, 0], y - c.pos[j, 1]
    return math.sqrt(ox * ox + oy * oy) - (r + c.radius[j])


@inline
def _every(c, x, y, r, skip, limit, out, gap):
    """`nearest` in a grid of one cell: every valid body (not skip) with a gap <= limit m."""
    count, pos, radius, valid = 0, c.pos, c.radius, c.valid  # taken out once: not c's arrays each body
    for j in range(len(valid)):
        if valid[j] and j != skip:
            ox, oy = x - pos[j, 0], y - pos[j, 1]
            g = math.sqrt(ox * ox + oy * oy) - (r + radius[j])  # `_gap`'s arithmetic
            if g <= limit:
                out[count], gap[count] = j, g
                count += 1
    return count


@inline
def nearest(c, x, y, r, skip, k, limit, out, gap, best):
    """The candidates for the k >= 1 nearest valid bodies of `Cells` c (body `skip` left out) to
    the circle of centre (x, y) m and radius r m by surface gap |centre - (x, y)| - (r + radius) m,
    those above limit m left out: their indices into out and gaps into gap; returns how many.
    Every body with a gap <= limit that is among the k nearest (ties to the lower index) is
    there, and (unless the grid has one cell) none with a gap above the k-th nearest's. best:
    scratch (>= k,). Searches ring by
    ring of cells until no farther cell can hold a body as near as the k-th found, or every
    indexed body has been seen."""
    if c.nx * c.ny == 1:  # one cell: all its bodies are candidates, as the ranking after takes them
        return _every(c, x, y, r, skip, limit, out, gap)
    cx, cy = _axis(x, c.x0, c.inv, c.nx), _axis(y, c.y0, c.inv, c.ny)
    edge = _edge(c, x, y, cx, cy)
    k = min(k, len(best))  # more than there are bodies: all of them
    for t in range(k):  # a loop, not a slice: a view costs reference counts
        best[t] = np.inf
    count = seen = 0
    for s in range(max(cx, c.nx - 1 - cx, cy, c.ny - 1 - cy) + 1):
        kept, ring = count, _ring(c, cx, cy, s, out, count)
        seen += ring - count
        for t in range(count, ring):
            j = out[t]
            g = _gap(c, j, x, y, r)
            if j != skip and g <= limit and g <= best[k - 1]:
                out[kept], gap[kept] = j, g
                kept += 1
                _keep(best, k, g)
        count = kept
        # the bodies of the rings past s lie more than s cells and the edge away along an axis
        if seen >= c.count or (s * c.h + edge) * (1.0 - MARGIN) - MARGIN * c.h - c.slack - r - c.reach > min(
                best[k - 1], limit):
            break
    kept = 0
    for t in range(count):  # those found before the k-th nearest was
        if gap[t] <= best[k - 1]:
            out[kept], gap[kept] = out[t], gap[t]
            kept += 1
    return kept
