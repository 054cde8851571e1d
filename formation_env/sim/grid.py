"""Neighbour queries in O(1) a body: a uniform grid (cell list) over the robots and obstacles of
each world (issue 23), shared by the contacts, the overlap projection, the gaps and the
observations, so that a step costs O(N) rather than O(N^2).

The grids of a world (one for its robots, one for its obstacles) are rebuilt by `index` (a
counting sort of the bodies by cell, O(N + M + cells)): once a step, after the robots have moved
along their arcs, and again only when `refresh` finds one stale (a body joined or moved too far
since). Each grid covers the bounding box of its bodies of that moment, so a world without walls
needs no bounds; its cells are squares of side twice its largest radius (a robot's contacts with
robots then lie in the 3 x 3 cells around it), doubled until there are at most `CELLS_PER_BODY`
cells a body. A kind with at most `SINGLE_CELL_BODIES` slots in a world gets one cell: its
queries are then the all-pairs search, through the same code (a world of 4 robots pays no more
than that; tests compare the fine grid with the one-cell one).

Queries are exact: they return a superset of the bodies that can matter (`gather`, `nearest`),
which the caller tests as the all-pairs code did, in the same arithmetic. Bodies may have moved
since the build by up to the grid's slack (m, each axis), which every query widens by.

How the code is shaped, for speed in small worlds (1024 worlds of 4 robots must not pay for
the grid): every array a numba function receives, inlined or not, costs two atomic reference
counts per call unless numba can prune them, which it cannot across a call or a loop. So a
kind's `Cells` holds whole (B, ...) arrays and is made once per kernel call; every query takes
the world index; `index`, `measure` and `refresh` take a range of worlds; and a query site
reads `every(c, b, out) if one_cell(c, b) else gather(c, b, ...)` (or `every_within` /
`nearest`): the one-cell scan inlined, with no call in it, and the grid search a call. Lengths
in m.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .jit import inline, jit

SINGLE_CELL_BODIES = 24  # slots of a kind in a world up to which it gets one cell (all-pairs)
CELLS_PER_BODY = 4  # at most this many cells a body: a far-flung body cannot blow up the grid
STALE = 0.25  # a grid is rebuilt before a query once a body has moved this many cells since its build
MARGIN = 1e-6  # relative widening of every cell bound: rounding in the cell arithmetic never drops a body


class Grid(NamedTuple):
    """The grids of B worlds, per kind (0: robots of N slots, 1: obstacles of M): frame (B, 2, 4)
    = (x0, y0, cell side h, 1 / h) m, m, m, 1/m (nan: never built); shape (B, 2, 2)
    int64 cells along x, y; reach (B, 2) m the largest radius indexed; count (B, 2) int64 bodies
    indexed; slack (B, 2) m how far (per axis) a valid body is from where it was indexed (as
    `refresh` last found it); single (1,) int64 the most slots of a kind that get one cell
    (`SINGLE_CELL_BODIES`); start (B, C + 2) int64 where each cell's bodies begin in items
    (B, J) int64 (cell by cell, by index within a cell), and at (B, J, 2) m where each body was
    indexed (nan: not indexed)."""

    frame: np.ndarray
    shape: np.ndarray
    reach: np.ndarray
    count: np.ndarray
    slack: np.ndarray
    single: np.ndarray
    robot_start: np.ndarray
    robot_items: np.ndarray
    robot_at: np.ndarray
    obstacle_start: np.ndarray
    obstacle_items: np.ndarray
    obstacle_at: np.ndarray

    @classmethod
    def empty(cls, b, n, m, single=SINGLE_CELL_BODIES):
        """(unbuilt grids for b worlds of n robot and m obstacle slots, `packed`: what kernels
        take of them). single: the most slots of a kind that get one cell (0: always the fine
        grid; >= n and m: always one cell)."""
        c_n, c_m = CELLS_PER_BODY * n + 2, CELLS_PER_BODY * m + 2
        floats = np.full(b * (8 + 4 + 2 * n + 2 * m), np.nan)
        ints = np.zeros(1 + b * (4 + 2 + c_n + n + c_m + m), np.int64)
        ints[0] = single
        packed = (floats, ints, b, n, m)
        grid = getattr(unpack, "py_func", unpack)(packed)  # plain Python under NUMBA_DISABLE_JIT
        grid.shape[:] = 1
        grid.reach[:] = grid.slack[:] = 0.0
        return grid, packed


def unpack(packed):
    """The `Grid` of packed = (floats, ints, b, n, m): views into two flat arrays, so that a
    kernel called from Python unboxes two arrays rather than twelve (each costs the call)."""
    floats, ints, b, n, m = packed
    c_n, c_m = CELLS_PER_BODY * n + 2, CELLS_PER_BODY * m + 2
    f = (0, 8 * b, 10 * b, 12 * b, (12 + 2 * n) * b, (12 + 2 * n + 2 * m) * b)
    i = (1, 1 + 4 * b, 1 + 6 * b, 1 + (6 + c_n) * b, 1 + (6 + c_n + n) * b, 1 + (6 + c_n + n + c_m) * b,
         1 + (6 + c_n + n + c_m + m) * b)
    return Grid(floats[f[0]:f[1]].reshape((b, 2, 4)), ints[i[0]:i[1]].reshape((b, 2, 2)),
                floats[f[1]:f[2]].reshape((b, 2)), ints[i[1]:i[2]].reshape((b, 2)), floats[f[2]:f[3]].reshape((b, 2)),
                ints[0:1], ints[i[2]:i[3]].reshape((b, c_n)), ints[i[3]:i[4]].reshape((b, n)),
                floats[f[3]:f[4]].reshape((b, n, 2)), ints[i[4]:i[5]].reshape((b, c_m)), ints[i[5]:i[6]].reshape((b, m)),
                floats[f[4]:f[5]].reshape((b, m, 2)))


unpack = inline(unpack)


class Cells(NamedTuple):
    """One kind of body of every world as the queries read it: `Grid` g's arrays, kind (0 robots,
    1 obstacles) and that kind's start, items and at, with its bodies' centres pos (B, J, >= 2)
    m, radius (B, J) m and valid (B, J) bool; single: `Grid.single`'s number."""

    frame: np.ndarray
    shape: np.ndarray
    reach: np.ndarray
    count: np.ndarray
    slack: np.ndarray
    start: np.ndarray
    items: np.ndarray
    at: np.ndarray
    pos: np.ndarray
    radius: np.ndarray
    valid: np.ndarray
    kind: int
    single: int


@inline
def robot_cells(g, pos, radius, active):
    """The robots of `Grid` g as `Cells`, at centres pos (B, N, >= 2) m."""
    return Cells(g.frame, g.shape, g.reach, g.count, g.slack, g.robot_start, g.robot_items, g.robot_at, pos, radius,
                 active, 0, g.single[0])


@inline
def obstacle_cells(g, pos, radius, mask):
    """The obstacles of `Grid` g as `Cells`, at centres pos (B, M, 2) m."""
    return Cells(g.frame, g.shape, g.reach, g.count, g.slack, g.obstacle_start, g.obstacle_items, g.obstacle_at, pos,
                 radius, mask, 1, g.single[0])


@inline
def _axis(v, origin, inv, n):
    """The cell (0..n-1) along one axis of coordinate v m, clamped to the grid (nan: 0)."""
    c = math.floor((v - origin) * inv)
    if not c >= 0.0:
        return 0
    return int(min(c, n - 1.0))


@inline
def _cell(c, b, x, y):
    """(cx, cy): the cell of world b of `Cells` c that holds (x, y) m, clamped to the grid."""
    k = c.kind
    return (_axis(x, c.frame[b, k, 0], c.frame[b, k, 3], c.shape[b, k, 0]),
            _axis(y, c.frame[b, k, 1], c.frame[b, k, 3], c.shape[b, k, 1]))


@jit
def index(c, first, stop):
    """Rebuild the grids of worlds first..stop-1 of `Cells` c at their bodies' present centres:
    frame, shape, reach and count (`Grid`), then a counting sort of the valid finite bodies by
    cell into start, items, and where each was indexed into at (nan for the others). A kind of
    one cell has nothing to build. (One call for many worlds: a call per world would cost the
    reference counts of c's arrays each time.)"""
    if c.valid.shape[1] <= c.single:
        return
    for b in range(first, stop):
        _index(c, b)


@inline
def _index(c, b):
    """`index` of world b."""
    k, pos, valid = c.kind, c.pos, c.valid
    count, reach, x_lo, y_lo, x_hi, y_hi = 0, 0.0, np.inf, np.inf, -np.inf, -np.inf
    for j in range(valid.shape[1]):
        if valid[b, j] and math.isfinite(pos[b, j, 0]) and math.isfinite(pos[b, j, 1]):
            count += 1
            reach = max(reach, c.radius[b, j])
            x_lo, y_lo = min(x_lo, pos[b, j, 0]), min(y_lo, pos[b, j, 1])
            x_hi, y_hi = max(x_hi, pos[b, j, 0]), max(y_hi, pos[b, j, 1])
    if count == 0:
        x_lo = y_lo = x_hi = y_hi = 0.0
    h = 2.0 * reach if reach > 0.0 else 1.0
    ex, ey = x_hi - x_lo, y_hi - y_lo
    if count <= c.single:  # few valid bodies: one cell, those on its far sides clamped into it
        h, nx, ny = max(h, ex, ey), 1, 1
    else:
        while (math.floor(ex / h) + 1.0) * (math.floor(ey / h) + 1.0) > CELLS_PER_BODY * count:
            h *= 2.0
        nx, ny = int(math.floor(ex / h)) + 1, int(math.floor(ey / h)) + 1
    c.frame[b, k, 0], c.frame[b, k, 1], c.frame[b, k, 2], c.frame[b, k, 3] = x_lo, y_lo, h, 1.0 / h
    c.shape[b, k, 0], c.shape[b, k, 1], c.reach[b, k], c.count[b, k], c.slack[b, k] = nx, ny, reach, count, 0.0
    start, items, at = c.start, c.items, c.at
    for q in range(nx * ny + 2):
        start[b, q] = 0
    for j in range(valid.shape[1]):
        at[b, j, 0] = at[b, j, 1] = np.nan
        if valid[b, j] and math.isfinite(pos[b, j, 0]) and math.isfinite(pos[b, j, 1]):
            at[b, j, 0], at[b, j, 1] = pos[b, j, 0], pos[b, j, 1]
            cx, cy = _cell(c, b, pos[b, j, 0], pos[b, j, 1])
            start[b, cy * nx + cx + 2] += 1
    for q in range(2, nx * ny + 2):
        start[b, q] += start[b, q - 1]
    for j in range(valid.shape[1]):  # in index order: each cell lists its bodies by index
        if not math.isnan(at[b, j, 0]):
            cx, cy = _cell(c, b, at[b, j, 0], at[b, j, 1])
            q = cy * nx + cx + 1
            items[b, start[b, q]] = j
            start[b, q] += 1


@inline
def _measure(c, b):
    """The slack of world b of `Cells` c (`measure`)."""
    pos, valid, at = c.pos, c.valid, c.at
    slack = 0.0
    for j in range(valid.shape[1]):
        if valid[b, j] and math.isfinite(pos[b, j, 0]) and math.isfinite(pos[b, j, 1]):
            if math.isnan(at[b, j, 0]):
                return np.inf
            slack = max(slack, abs(pos[b, j, 0] - at[b, j, 0]), abs(pos[b, j, 1] - at[b, j, 1]))
    return slack


@jit
def measure(c, first, stop):
    """Set the slack of worlds first..stop-1 of `Cells` c: how far (m, per axis) their valid
    finite bodies are from where they were indexed (inf if one was not). A kind of one cell
    never needs it."""
    if c.valid.shape[1] <= c.single:
        return
    for b in range(first, stop):
        c.slack[b, c.kind] = _measure(c, b)


@jit
def refresh(c, first, stop):
    """Make the grids of worlds first..stop-1 of `Cells` c fit for queries at their bodies'
    present centres: the slack measured (`measure`), and a grid rebuilt (`index`) if a valid
    body was not indexed or has moved more than `STALE` cells since."""
    if c.valid.shape[1] <= c.single:
        return
    for b in range(first, stop):
        c.slack[b, c.kind] = _measure(c, b)
        if not c.slack[b, c.kind] <= STALE * c.frame[b, c.kind, 2]:
            _index(c, b)


@inline
def reach_of(c, b):
    """The largest radius (m) indexed in world b of `Cells` c (0 for a kind of one cell)."""
    return c.reach[b, c.kind]


@inline
def slack_of(c, b):
    """The slack (m) of world b of `Cells` c as last measured (`measure`)."""
    return c.slack[b, c.kind]


@inline
def one_cell(c, b):
    """Whether world b of `Cells` c has a single cell: its queries run over the slots in order."""
    return c.shape[b, c.kind, 0] * c.shape[b, c.kind, 1] == 1


@inline
def _box(c, b, x_lo, x_hi, y_lo, y_hi, out, count):
    """Append to out from count the valid bodies of world b of `Cells` c in the cells x_lo..x_hi,
    y_lo..y_hi that exist; returns the new count."""
    k = c.kind
    nx, ny = c.shape[b, k, 0], c.shape[b, k, 1]
    for cy in range(max(y_lo, 0), min(y_hi, ny - 1) + 1):
        for cx in range(max(x_lo, 0), min(x_hi, nx - 1) + 1):
            for t in range(c.start[b, cy * nx + cx], c.start[b, cy * nx + cx + 1]):
                j = c.items[b, t]
                if c.valid[b, j]:
                    out[count] = j
                    count += 1
    return count


@inline
def every(c, b, out):
    """The candidates of a query in world b of `Cells` c when it has one cell (`one_cell`): every
    valid body, in index order as that cell lists them, into out; returns how many."""
    count = 0
    for j in range(c.valid.shape[1]):
        if c.valid[b, j]:
            out[count] = j
            count += 1
    return count


@jit
def gather(c, b, x, y, reach, out):
    """Every valid body of world b of `Cells` c whose centre may be within reach m of (x, y) (and
    some farther), into out; returns how many. In a world of one cell, callers take `every`
    instead (module docstring)."""
    if one_cell(c, b):
        return every(c, b, out)
    k = c.kind
    h = c.frame[b, k, 2]
    pad = (reach + c.slack[b, k]) * (1.0 + MARGIN) + MARGIN * h
    x_lo, y_lo = _cell(c, b, x - pad, y - pad)
    x_hi, y_hi = _cell(c, b, x + pad, y + pad)
    return _box(c, b, x_lo, x_hi, y_lo, y_hi, out, 0)


@inline
def _ring(c, b, cx, cy, s, out, count):
    """Append the bodies of the cells at Chebyshev distance s from cell (cx, cy) (`_box`)."""
    if s == 0:
        return _box(c, b, cx, cx, cy, cy, out, count)
    count = _box(c, b, cx - s, cx + s, cy - s, cy - s, out, count)
    count = _box(c, b, cx - s, cx + s, cy + s, cy + s, out, count)
    count = _box(c, b, cx - s, cx - s, cy - s + 1, cy + s - 1, out, count)
    return _box(c, b, cx + s, cx + s, cy - s + 1, cy + s - 1, out, count)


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
def _gap(c, b, j, x, y, r):
    """Surface gap (m) of body j of world b of `Cells` c to the circle of centre (x, y) m and
    radius r m, in the all-pairs code's arithmetic."""
    ox, oy = x - c.pos[b, j, 0], y - c.pos[b, j, 1]
    return math.sqrt(ox * ox + oy * oy) - (r + c.radius[b, j])


@inline
def every_within(c, b, x, y, r, skip, limit, out, gap):
    """`nearest`'s candidates in world b of `Cells` c when it has one cell (`one_cell`): every
    valid body (not skip) whose surface gap to the circle of centre (x, y) m and radius r m is
    <= limit m, indices into out and gaps (m) into gap, in index order; returns how many."""
    count = 0
    for j in range(c.valid.shape[1]):
        if c.valid[b, j] and j != skip:
            g = _gap(c, b, j, x, y, r)
            if g <= limit:
                out[count], gap[count] = j, g
                count += 1
    return count


@jit
def nearest(c, b, x, y, r, skip, k, limit, out, gap, best):
    """The candidates for the k >= 1 nearest valid bodies of world b of `Cells` c (body `skip`
    left out) to the circle of centre (x, y) m and radius r m by surface gap |centre - (x, y)| -
    (r + radius) m, those above limit m left out: their indices into out and gaps into gap;
    returns how many. Every body with a gap <= limit that is among the k nearest (ties to the
    lower index) is there, and (unless the grid has one cell) none with a gap above the k-th
    nearest's. best: scratch (>= k,). Searches ring by ring of cells until no farther cell can
    hold a body as near as the k-th found, or every indexed body has been seen."""
    if one_cell(c, b):
        return every_within(c, b, x, y, r, skip, limit, out, gap)
    kind = c.kind
    nx, ny, h = c.shape[b, kind, 0], c.shape[b, kind, 1], c.frame[b, kind, 2]
    cx, cy = _cell(c, b, x, y)
    fx, fy = x - (c.frame[b, kind, 0] + cx * h), y - (c.frame[b, kind, 1] + cy * h)
    edge = max(min(min(fx, h - fx), min(fy, h - fy)), 0.0)  # how far (x, y) lies inside its cell
    k = min(k, len(best))  # more than there are bodies: all of them
    for t in range(k):
        best[t] = np.inf
    count = seen = 0
    for s in range(max(cx, nx - 1 - cx, cy, ny - 1 - cy) + 1):
        kept, ring = count, _ring(c, b, cx, cy, s, out, count)
        seen += ring - count
        for t in range(count, ring):
            j = out[t]
            g = _gap(c, b, j, x, y, r)
            if j != skip and g <= limit and g <= best[k - 1]:
                out[kept], gap[kept] = j, g
                kept += 1
                _keep(best, k, g)
        count = kept
        # the bodies of the rings past s lie more than s cells and the edge away along an axis
        if seen >= c.count[b, kind] or (s * h + edge) * (1.0 - MARGIN) - MARGIN * h - c.slack[b, kind] - r - \
                c.reach[b, kind] > min(best[k - 1], limit):
            break
    kept = 0
    for t in range(count):  # those found before the k-th nearest was
        if gap[t] <= best[k - 1]:
            out[kept], gap[kept] = out[t], gap[t]
            kept += 1
    return kept
