"""Kernels of World.step (world.py): unicycle arcs, contact flags and events, overlap resolution."""

from __future__ import annotations

import numpy as np

from ._numba import jit, threaded


@jit
def _wrap(a):
    """world.wrap_angle of one angle (rad): Python's float % rounds as np.mod does. The
    remainder is exact, so for the angles a step produces (pi - a within (-2 pi, 4 pi)) it is
    taken by one subtraction or addition, as np.mod's fmod and sign fix-up give it (Sterbenz:
    b - period is exact for b in [period, 2 period]); libm's fmod costs ~8 ns."""
    b, period = np.pi - a, 2.0 * np.pi
    if 0.0 < b < period:
        return np.pi - b
    if period <= b < 2.0 * period:
        return np.pi - (b - period)
    if -period < b < 0.0:
        return np.pi - (b + period)
    return np.pi - b % period


@jit
def _arc(x, y, theta, v, omega, dt):
    """The pose (x m, y m, theta rad) after the exact unicycle arc of (v m/s, omega rad/s) over
    dt s, operation for operation as world.integrate_unicycle; scalars in and out."""
    half = 0.5 * omega * dt
    zero = 1.0 if half == 0.0 else 0.0
    chord = v * dt * (np.sin(half) / (half + zero) + zero)
    return x + chord * np.cos(theta + half), y + chord * np.sin(theta + half), _wrap(theta + 2.0 * half)


@jit
def _integrate(pose, velocity, controls, active, dt, b):
    """In place, as World.step's numpy path: the active robots of world b of pose (B, N, 3) move
    along the exact unicycle arc of controls (B, N, 2) = (v m/s, omega rad/s) over dt s, and
    velocity (B, N, 2) takes their controls."""
    for i in range(active.shape[1]):
        if active[b, i]:
            v, omega = controls[b, i, 0], controls[b, i, 1]
            pose[b, i, 0], pose[b, i, 1], pose[b, i, 2] = _arc(pose[b, i, 0], pose[b, i, 1], pose[b, i, 2], v, omega, dt)
            velocity[b, i, 0], velocity[b, i, 1] = controls[b, i, 0], controls[b, i, 1]


@jit
def _near(d2, reach):
    """False only if bodies whose centres are sqrt(d2) m apart surely do not come within
    reach >= 0 m (their radius sum plus the gap): then r - sqrt(d2) > -gap is false too and
    the square root can be skipped. The 1e-6 margin dwarfs every rounding on both sides."""
    return d2 <= reach * reach * 1.000001


@jit
def _clear(rr, ro, rw, b):
    """Unset every contact flag of world b in rr (N, N, B), ro (N, M, B), rw (N, B)."""
    n, m = ro.shape[:2]
    for i in range(n):
        for j in range(n):
            rr[i, j, b] = False
        for j in range(m):
            ro[i, j, b] = False
        rw[i, b] = False


@jit
def _touching(pose, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls, gap,
              rr, ro, rw, b):
    """Pairwise contact flags of world b at pose (B, N, 3), OR-ed into rr (N, N, B), ro (N, M, B),
    rw (N, B) bool: a pair counts as World's masked sums say (both robots active, i != j; robot
    active and obstacle real; an active robot and the arena) and touches when its overlap depth
    r_i + r_j - |z_i - z_j| (or the wall depth from the bounds lo, hi (B, N, 2)) exceeds -gap m.
    With gap = 0 this flags the attempted overlaps of World.step. Returns whether it set any,
    and whether any depth exceeds 0 (an overlap: with gap = 0 the same)."""
    n = active.shape[1]
    m = obstacle_radius.shape[1]
    hit = over = False
    for i in range(n):
        if not active[b, i]:
            continue
        x, y, r = pose[b, i, 0], pose[b, i, 1], radius[b, i]
        for j in range(i + 1, n):
            if active[b, j]:
                dx, dy = x - pose[b, j, 0], y - pose[b, j, 1]
                d2, reach = dx * dx + dy * dy, r + radius[b, j]
                if _near(d2, reach + gap):
                    depth = reach - np.sqrt(d2)
                    if depth > -gap:
                        rr[i, j, b] = rr[j, i, b] = hit = True
                        over |= depth > 0.0
        for j in range(m):
            if obstacle_mask[b, j]:
                dx, dy = x - obstacle_pos[b, j, 0], y - obstacle_pos[b, j, 1]
                d2, reach = dx * dx + dy * dy, r + obstacle_radius[b, j]
                if _near(d2, reach + gap):
                    depth = reach - np.sqrt(d2)
                    if depth > -gap:
                        ro[i, j, b] = hit = True
                        over |= depth > 0.0
        if walls:
            depth = max(max(lo[b, i, 0] - x, x - hi[b, i, 0]), max(lo[b, i, 1] - y, y - hi[b, i, 1]))
            if depth > -gap:
                rw[i, b] = hit = True
                over |= depth > 0.0
    return hit, over


@jit
def _contact_events(rr, ro, rw, prev_rr, prev_ro, prev_rw, counts, any_touch, b):
    """Contact events of world b that started now, as World._contact_events: counts (B, N, 3)
    int64 (zeroed) = (robot, obstacle, wall) count the pairs of rr (N, N, B), ro (N, M, B),
    rw (N, B) set now and not in the prev_* flags; any_touch (B, N) bool is set where robot i
    touches anything."""
    n, m = ro.shape[:2]
    for i in range(n):
        for j in range(n):
            if rr[i, j, b]:
                any_touch[b, i] = True
                counts[b, i, 0] += not prev_rr[i, j, b]
        for j in range(m):
            if ro[i, j, b]:
                any_touch[b, i] = True
                counts[b, i, 1] += not prev_ro[i, j, b]
        if rw[i, b]:
            any_touch[b, i] = True
            counts[b, i, 2] = not prev_rw[i, b]


@jit
def _overlaps(zx, zy, b, i, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls, tol):
    """Whether robot i of world b, centres (zx, zy) (N,) m, overlaps a robot, an obstacle or a
    wall by more than tol m (world._overlapping for one robot)."""
    n, m = len(zx), obstacle_radius.shape[1]
    for j in range(n):
        if j != i and active[b, i] and active[b, j]:
            dx, dy = zx[i] - zx[j], zy[i] - zy[j]
            if (radius[b, i] + radius[b, j]) - np.sqrt(dx * dx + dy * dy) > tol:
                return True
    for j in range(m):
        if active[b, i] and obstacle_mask[b, j]:
            dx, dy = zx[i] - obstacle_pos[b, j, 0], zy[i] - obstacle_pos[b, j, 1]
            if (radius[b, i] + obstacle_radius[b, j]) - np.sqrt(dx * dx + dy * dy) > tol:
                return True
    if walls and active[b, i]:
        x, y = zx[i], zy[i]
        if max(max(lo[b, i, 0] - x, x - hi[b, i, 0]), max(lo[b, i, 1] - y, y - hi[b, i, 1])) > tol:
            return True
    return False


@jit
def _push(ox, oy, reach):
    """Push (px, py) m out of the overlap of a robot with a body at offset (ox, oy) m (robot -
    body) and radius sum `reach` m: the depth along the offset, +x when the centres coincide
    (world._pushes); (0, 0) if they do not overlap. Also returns whether they overlap. Adding a
    zero push changes nothing: the sums it goes into start at +0.0 and so never hold -0.0."""
    d = np.sqrt(ox * ox + oy * oy)
    depth = reach - d
    if not depth > 0.0:
        return False, 0.0, 0.0
    if d > 0.0:
        f = depth / d
        return True, ox * f, oy * f
    return True, depth, 0.0


@jit
def _resolve(pose, start, b, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls,
             passes, tol, zx, zy, mx, my, stuck):
    """World._resolve for world b, in place on pose (B, N, 3): Jacobi projection passes, then
    robots still overlapping by more than tol m go back to their start (2, N) = (x, y) m. zx, zy,
    mx, my, stuck: scratch of length N.

    Every operation as in numpy, down to the signs of zeros: centres enter as as_complex builds
    them (x + re(1j y)), every robot of a world takes its (possibly zero) move each pass, and a
    world stops at the first pass that changes nothing."""
    n, m = radius.shape[1], obstacle_radius.shape[1]
    for i in range(n):
        zx[i] = pose[b, i, 0] + (0.0 * pose[b, i, 1] - 0.0)
        zy[i] = pose[b, i, 1]
    busy = True
    for _ in range(passes):
        busy = False
        if m:  # obstacles are immovable: the robot takes the whole correction
            for i in range(n):
                sx = sy = 0.0
                if active[b, i]:
                    for j in range(m):
                        if obstacle_mask[b, j]:
                            hit, px, py = _push(zx[i] - obstacle_pos[b, j, 0], zy[i] - obstacle_pos[b, j, 1],
                                                   radius[b, i] + obstacle_radius[b, j])
                            busy |= hit
                            sx += px
                            sy += py
                zx[i] = zx[i] + sx
                zy[i] = zy[i] + sy
        for i in range(n):
            mx[i] = my[i] = 0.0
        for i in range(n):  # two robots share it equally
            if not active[b, i]:
                continue
            # Each pair once: from j's side the offset is exactly -(ox, oy), so its push is the
            # exact negation (for coincident centres too: -x for the higher index); mx[i] still
            # sums its pushes in numpy's order of j (those of rows < i came first).
            sx, sy = mx[i], my[i]
            for j in range(i + 1, n):
                if active[b, j]:
                    hit, px, py = _push(zx[i] - zx[j], zy[i] - zy[j], radius[b, i] + radius[b, j])
                    busy |= hit
                    sx += px
                    sy += py
                    mx[j] -= px
                    my[j] -= py
            mx[i], my[i] = sx, sy
        for i in range(n):
            zx[i] = zx[i] + 0.5 * mx[i]
            zy[i] = zy[i] + 0.5 * my[i]
        if walls:
            for i in range(n):
                cx = min(max(zx[i], lo[b, i, 0]), hi[b, i, 0])
                cy = min(max(zy[i], lo[b, i, 1]), hi[b, i, 1])
                cx, cy = cx + (0.0 * cy - 0.0), cy + 0.0  # clip(x) + 1j * clip(y), as numpy adds it
                busy |= cx != zx[i] or cy != zy[i]
                zx[i], zy[i] = cx, cy
        if not busy:
            break
    if busy:
        for i in range(n):
            stuck[i] = _overlaps(zx, zy, b, i, radius, active, obstacle_pos, obstacle_radius, obstacle_mask,
                                 lo, hi, walls, tol)
        while stuck.any():
            for i in range(n):
                if stuck[i]:
                    zx[i], zy[i] = start[0, i], start[1, i]
            for i in range(n):
                away = zx[i] != start[0, i] or zy[i] != start[1, i]
                stuck[i] = away and _overlaps(zx, zy, b, i, radius, active, obstacle_pos, obstacle_radius,
                                              obstacle_mask, lo, hi, walls, tol)
    for i in range(n):
        pose[b, i, 0], pose[b, i, 1] = zx[i], zy[i]


@threaded
def step_world(prev_rr, prev_ro, prev_rw, rr, ro, rw, any_touch, counts, controls, dt, pose, velocity, t, radius, active,
               obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls, passes, tol, gap, first, stop):
    """World.step after the obstacles moved, for worlds first..stop-1, each on its own:
    integrate, flag the attempted overlaps, resolve them if any, flag the contacts (depth >
    -gap m) and count the new ones against the previous flags prev_rr (N, N, B), prev_ro
    (N, M, B), prev_rw (N, B). Into zeroed outputs: the new flags rr, ro, rw (same shapes),
    any_touch (B, N) bool and the contact event counts (B, N, 3) int64 (robot, obstacle, wall); pose,
    velocity and the time t (B,) s are updated in place. The arguments from pose on are
    `World.kernel_state()`, the same objects from step to step."""
    n = active.shape[1]
    scratch, stuck = np.empty((6, n)), np.empty(n, np.bool_)  # one allocation per call: they cost the most at small B
    start, zx, zy, mx, my = scratch[:2], scratch[2], scratch[3], scratch[4], scratch[5]
    for b in range(first, stop):
        t[b] += dt
        for i in range(n):
            start[0, i], start[1, i] = pose[b, i, 0], pose[b, i, 1]
        _integrate(pose, velocity, controls, active, dt, b)
        # The contacts first: without an attempted overlap nothing moves again and they are final.
        touch, clash = _touching(pose, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls,
                                 gap, rr, ro, rw, b)
        if clash:  # the attempted overlaps alone, resolved, then the contacts where the robots end up
            _clear(rr, ro, rw, b)
            _touching(pose, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls, 0.0, rr, ro,
                      rw, b)
            _resolve(pose, start, b, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls,
                     passes, tol, zx, zy, mx, my, stuck)
            _touching(pose, radius, active, obstacle_pos, obstacle_radius, obstacle_mask, lo, hi, walls, gap, rr, ro,
                      rw, b)
        if touch:  # else no flag is set: no events, nobody touches (the outputs come zeroed)
            _contact_events(rr, ro, rw, prev_rr, prev_ro, prev_rw, counts, any_touch, b)
