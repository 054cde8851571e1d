"""The kernel of ObservationLayout.build (observations.py)."""

from __future__ import annotations

import numpy as np

from ._numba import jit, threaded


@jit
def _rank(gap, j):
    """Place of gap[j] among gap (J,) nearest first, ties to the lower index: where numpy's
    stable argsort puts j. Counted rather than sorted: a data-dependent insertion sort
    mispredicts branches on every robot (this count made the kernel ~1.3x faster)."""
    g, rank = gap[j], 0
    for l in range(len(gap)):
        rank += (gap[l] < g) | ((gap[l] == g) & (l < j))
    return rank


@jit
def _block(out, b, i, at, valid, x, y, radius, vx, vy, c, s):
    """One neighbour's 6 fields at out[b, i, at:]: mask, then body - robot offset (x, y) m,
    radius m and velocity (vx, vy) m/s rotated into the frame of heading (c, s); times 0 when
    not valid, as numpy multiplies by the mask (times 1 leaves every value's bits as they are)."""
    keep = 1.0 if valid else 0.0
    # An unsigned index: numba then skips the negative-index fix-up on each store (~13 % of
    # the kernel's time, as `at` comes from a count the compiler cannot see is >= 0).
    row, at = out[b, i], np.uint64(at)
    row[at] = keep
    row[at + np.uint64(1)] = (x * c + y * s) * keep
    row[at + np.uint64(2)] = (y * c - x * s) * keep
    row[at + np.uint64(3)] = radius * keep
    row[at + np.uint64(4)] = (vx * c + vy * s) * keep
    row[at + np.uint64(5)] = (vy * c - vx * s) * keep


@threaded
def observe(out, pose, velocity, radius, active, step_count, max_cycles, assigned, node_pos, node_vel, node_dir,
            obstacles, obstacle_start, obstacle_pos, obstacle_vel, obstacle_radius, obstacle_mask, robots,
            robot_start, observed, first, stop):
    """`observe_worlds` as a threaded kernel."""
    observe_worlds(out, pose, velocity, radius, active, step_count, max_cycles, assigned, node_pos, node_vel,
                   node_dir, obstacles, obstacle_start, obstacle_pos, obstacle_vel, obstacle_radius, obstacle_mask,
                   robots, robot_start, observed, first, stop)


@jit
def observe_worlds(out, pose, velocity, radius, active, step_count, max_cycles, assigned, node_pos, node_vel,
                   node_dir, obstacles, obstacle_start, obstacle_pos, obstacle_vel, obstacle_radius, obstacle_mask,
                   robots, robot_start, observed, first, stop):
    """Fill out (B, N, size) float32 (any contents) exactly as ObservationLayout.build's numpy
    path, for worlds first..stop-1.

    World arrays as in World: pose (B, N, 3), velocity (B, N, 2), radius, active (B, N),
    obstacle_pos, obstacle_vel (B, M, 2), obstacle_radius, obstacle_mask (B, M). step_count (B,)
    and max_cycles give the progress min(step_count / max_cycles, 1); assigned (B, N) node or
    -1; node_pos, node_vel, node_dir (B, K, 2) (node_dir: (cos, sin) of its heading); observed
    (B, N).
    obstacles, robots: neighbour slots of each kind (0: that kind is skipped), written from the
    vector indices obstacle_start, robot_start on (the layout's slices).

    Offsets, lengths and radius sums are recomputed here with the operations World uses
    (`world.length`, r_i + r_j), which is cheaper than reading its batch-last geometry.
    """
    n, m = radius.shape[1], obstacle_radius.shape[1]
    ko, kr = min(obstacles, m), min(robots, n)
    gap_o, gap_r = np.empty(m), np.empty(n)
    # The libm calls first, in a loop of their own (a call in the main loop makes it spill its
    # registers): cos and sin of each heading, one sincos.
    trig = np.empty((stop - first, 2, n))
    for b in range(first, stop):
        for i in range(n):
            trig[b - first, 0, i], trig[b - first, 1, i] = np.cos(pose[b, i, 2]), np.sin(pose[b, i, 2])
    # The slots past the bodies there are: zero padding (`out` comes uninitialised), in a loop of
    # its own too (LLVM makes such loops memset calls).
    pad_o, pad_r = obstacle_start + 6 * ko, robot_start + 6 * (kr if n > 1 else 0)
    if pad_o < obstacle_start + 6 * obstacles or pad_r < robot_start + 6 * robots:
        for b in range(first, stop):
            for i in range(n):
                for col in range(pad_o, obstacle_start + 6 * obstacles):
                    out[b, i, col] = 0.0
                for col in range(pad_r, robot_start + 6 * robots):
                    out[b, i, col] = 0.0
    for b in range(first, stop):
        cos_th, sin_th = trig[b - first]
        for i in range(n):
            x, y, r = pose[b, i, 0], pose[b, i, 1], radius[b, i]
            c, s = cos_th[i], sin_th[i]
            a = assigned[b, i]
            has = a >= 0
            node = max(a, 0)  # node 0 stands in, then zeroed, as in numpy
            dx, dy = node_pos[b, node, 0] - x, node_pos[b, node, 1] - y
            vx, vy = node_vel[b, node, 0], node_vel[b, node, 1]
            ux, uy = node_dir[b, node, 0], node_dir[b, node, 1]
            keep = 1.0 if has else 0.0
            out[b, i, 0], out[b, i, 1], out[b, i, 2] = velocity[b, i, 0], velocity[b, i, 1], r
            out[b, i, 3] = min(step_count[b] / max_cycles, 1.0)
            out[b, i, 4], out[b, i, 5] = keep, a
            out[b, i, 6] = (dx * c + dy * s) * keep
            out[b, i, 7] = (dy * c - dx * s) * keep
            out[b, i, 8] = (ux * c + uy * s) * keep  # cos, sin of node heading - own heading
            out[b, i, 9] = (uy * c - ux * s) * keep
            out[b, i, 10] = (vx * c + vy * s) * keep
            out[b, i, 11] = (vy * c - vx * s) * keep
            if ko:
                for j in range(m):
                    ox, oy = x - obstacle_pos[b, j, 0], y - obstacle_pos[b, j, 1]
                    gap_o[j] = np.sqrt(ox * ox + oy * oy) - (r + obstacle_radius[b, j]) if obstacle_mask[b, j] else np.inf
                for j in range(m):  # each body straight into its slot, if it has one
                    slot = _rank(gap_o, j)
                    if slot < ko:
                        _block(out, b, i, obstacle_start + 6 * slot, obstacle_mask[b, j], -(x - obstacle_pos[b, j, 0]),
                               -(y - obstacle_pos[b, j, 1]), obstacle_radius[b, j], obstacle_vel[b, j, 0],
                               obstacle_vel[b, j, 1], c, s)
            if kr and n > 1:
                for j in range(n):
                    ox, oy = x - pose[b, j, 0], y - pose[b, j, 1]
                    seen = j != i and active[b, j]
                    gap_r[j] = np.sqrt(ox * ox + oy * oy) - (r + radius[b, j]) if seen else np.inf
                for j in range(n):
                    slot = _rank(gap_r, j)
                    if slot < kr:
                        v = velocity[b, j, 0]
                        _block(out, b, i, robot_start + 6 * slot, j != i and active[b, j], -(x - pose[b, j, 0]),
                               -(y - pose[b, j, 1]), radius[b, j], v * cos_th[j], v * sin_th[j], c, s)
            if not observed[b, i]:
                for col in range(out.shape[2]):
                    out[b, i, col] *= 0.0
